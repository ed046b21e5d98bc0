"""Bounded readers of the files and lines people give roboeye: JSON, YAML and TOML.

A file is read only if it is a regular file (a FIFO would block, a directory or a device is
a mistake) of at most `max_bytes`, as strict UTF-8. The parsed document is then checked as a
whole: nesting at most `MAX_DEPTH` deep, every float finite, every integer within 64 bits,
no YAML aliases (a "billion laughs" document stays small on disk but not in memory). Every
failure is one line naming the file (and the field) and what was expected.
"""

from __future__ import annotations

import json
import math
import os
import stat
import tomllib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import yaml

from roboeye.errors import UserError

#: Default size limit of a document (camera files and profiles are a few kB).
MAX_BYTES = 4 * 1024 * 1024
MAX_DEPTH = 32
MAX_INT = 2**63
MAX_INT_DIGITS = 19
#: Longest JSON line (`roboeye track` input): a detection line with 100 markers is ~40 kB.
MAX_LINE_CHARS = 1024 * 1024

ErrorType = type[UserError]


def read_bytes(
    path: str | os.PathLike[str], what: str, *, max_bytes: int = MAX_BYTES,
    error: ErrorType = UserError,
) -> bytes:
    """The bytes of a regular file of at most `max_bytes`; `what` names it in messages."""
    file = Path(path)
    try:
        with open(file, "rb", opener=_nonblocking_opener) as handle:
            mode = os.fstat(handle.fileno()).st_mode
            if stat.S_ISDIR(mode):
                raise error(f"{file}: is a directory, expected a {what}")
            if not stat.S_ISREG(mode):
                raise error(f"{file}: not a regular file (a FIFO, socket or device), "
                            f"expected a {what}")
            data = handle.read(max_bytes + 1)
    except FileNotFoundError:
        raise error(f"{file}: {what} not found") from None
    except IsADirectoryError:
        raise error(f"{file}: is a directory, expected a {what}") from None
    except OSError as failure:
        raise error(f"{file}: cannot read the {what} ({failure.strerror or failure})") from None
    if len(data) > max_bytes:
        raise error(f"{file}: larger than {max_bytes} bytes, too big for a {what}")
    return data


def _nonblocking_opener(name: str | os.PathLike[str], flags: int) -> int:
    # O_NONBLOCK: opening a FIFO with no writer returns at once (then fstat refuses it).
    fd = os.open(name, flags | os.O_NONBLOCK)
    os.set_blocking(fd, True)
    return fd


def read_text(
    path: str | os.PathLike[str], what: str, *, max_bytes: int = MAX_BYTES,
    error: ErrorType = UserError,
) -> str:
    data = read_bytes(path, what, max_bytes=max_bytes, error=error)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as failure:
        raise error(f"{path}: not UTF-8 text (byte {failure.start}), expected a {what}") from None


def check_tree(
    doc: Any, where: str, *, error: ErrorType = UserError, finite: bool = True
) -> Any:
    """`doc` itself, once every float in it is finite (unless `finite` is False: the caller
    checks each field), every int within 64 bits and the nesting at most MAX_DEPTH deep
    (iterative: a deep document cannot exhaust the stack)."""
    stack: list[tuple[Any, str, int]] = [(doc, "", 0)]
    while stack:
        node, key, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise error(f"{where}: nested more than {MAX_DEPTH} levels deep at '{key}'")
        if isinstance(node, dict):
            stack += [(v, f"{key}.{k}" if key else str(k), depth + 1) for k, v in node.items()]
        elif isinstance(node, list | tuple):
            stack += [(v, f"{key}[{i}]", depth + 1) for i, v in enumerate(node)]
        elif finite and isinstance(node, float) and not math.isfinite(node):
            raise error(f"{where}: field '{key}': expected a finite number, got {node}")
        elif isinstance(node, int) and not isinstance(node, bool) and abs(node) >= MAX_INT:
            raise error(f"{where}: field '{key}': integer too large (more than 64 bits)")
    return doc


def _json_int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise ValueError(f"integer of {len(text)} digits")
    return int(text)


def _json_constant(text: str) -> float:
    raise ValueError(f"{text} is not a number JSON allows")


def parse_json(
    text: str, where: str, *, error: ErrorType = UserError, finite: bool = True
) -> Any:
    """JSON text (one line or a file) checked by `check_tree`. With `finite` False, NaN and
    Infinity (which Python's json writes) are read, for a caller that checks each field."""
    constant = _json_constant if finite else None
    try:
        doc = json.loads(text, parse_int=_json_int, parse_constant=constant)
    except json.JSONDecodeError as failure:
        raise error(f"{where}: not valid JSON ({failure.msg} at line {failure.lineno} "
                    f"column {failure.colno})") from None
    except ValueError as failure:  # from _json_int / _json_constant
        raise error(f"{where}: not valid JSON ({failure})") from None
    except RecursionError:
        raise error(f"{where}: nested more than {MAX_DEPTH} levels deep") from None
    return check_tree(doc, where, error=error, finite=finite)


class _NoAliasLoader(yaml.SafeLoader):
    """PyYAML's safe loader without aliases (`*name`), which can expand exponentially."""

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None, None, "aliases (*name) are not accepted", event.start_mark
            )
        return super().compose_node(parent, index)


def parse_yaml(text: str, where: str, *, error: ErrorType = UserError) -> Any:
    try:
        doc = yaml.load(text, Loader=_NoAliasLoader)  # a SafeLoader subclass
    except yaml.YAMLError as failure:
        mark = getattr(failure, "problem_mark", None)
        line = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(failure, "problem", None)
        detail = f": {problem}" if problem else " (truncated or corrupted?)"
        raise error(f"{where}: not valid YAML{line}{detail}") from None
    except RecursionError:
        raise error(f"{where}: nested more than {MAX_DEPTH} levels deep") from None
    except ValueError as failure:  # PyYAML's int resolver on a huge integer
        raise error(f"{where}: not valid YAML ({failure})") from None
    return check_tree(doc, where, error=error)


def parse_toml(text: str, where: str, *, error: ErrorType = UserError) -> dict[str, Any]:
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as failure:
        raise error(f"{where}: not valid TOML: {failure}") from None
    except RecursionError:
        raise error(f"{where}: nested more than {MAX_DEPTH} levels deep") from None
    except ValueError as failure:  # a huge integer
        raise error(f"{where}: not valid TOML ({failure})") from None
    return check_tree(doc, where, error=error)


def load_document(
    path: str | os.PathLike[str], what: str, parse: Callable[..., Any], *,
    max_bytes: int = MAX_BYTES, error: ErrorType = UserError,
) -> Any:
    """A file read by `read_text` and parsed by `parse_json`, `parse_yaml` or `parse_toml`."""
    return parse(read_text(path, what, max_bytes=max_bytes, error=error), str(path), error=error)


def bounded_lines(
    stream: IO[str], max_chars: int = MAX_LINE_CHARS
) -> Iterator[tuple[int, str | None]]:
    """(line number, line) of a text stream; a line longer than `max_chars` is skipped
    without being held in memory and given as None."""
    number = 0
    while True:
        line = stream.readline(max_chars + 1)
        if not line:
            return
        number += 1
        if len(line) > max_chars and not line.endswith("\n"):
            while (rest := stream.readline(max_chars)) and not rest.endswith("\n"):
                pass
            yield number, None
        else:
            yield number, line
