"""argparse `type=` functions: a command-line number is finite and in range when parsed.

argparse turns the ArgumentTypeError into its one-line usage error (exit status 2), naming
the option: `roboeye: error: argument --dpi: '1e308': expected a number in 10..2400`.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

from roboeye.errors import UserError
from roboeye.validation.numbers import check_integer, check_number

#: Longest numeric argument accepted: more digits are a mistake, not a value.
MAX_NUMBER_CHARS = 40


def _parse(text: str, convert: Callable[[str], float], kind: str) -> float:
    if len(text) > MAX_NUMBER_CHARS:
        raise argparse.ArgumentTypeError(f"'{text[:20]}...': expected {kind}")
    try:
        return convert(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}': expected {kind}") from None


def _checked(text: str, check: Callable[[], object]) -> object:
    try:
        return check()
    except UserError as error:
        expected = str(error).partition(": ")[2].rpartition(", got")[0]
        raise argparse.ArgumentTypeError(f"'{text}': {expected}") from None


def float_in(
    lo: float = -math.inf, hi: float = math.inf, *, positive: bool = False
) -> Callable[[str], float]:
    """A finite float within lo..hi (and > 0 if `positive`)."""

    def parse(text: str) -> float:
        value = _parse(text, float, "a number")
        return _checked(text, lambda: check_number(value, "", lo, hi, positive=positive))  # type: ignore[return-value]

    parse.__name__ = "number"
    return parse


def int_in(lo: int, hi: int) -> Callable[[str], int]:
    """An integer within lo..hi."""

    def parse(text: str) -> int:
        value = int(_parse(text, int, "an integer"))
        return _checked(text, lambda: check_integer(value, "", lo, hi))  # type: ignore[return-value]

    parse.__name__ = "integer"
    return parse


#: Any finite float (coordinates, angles whose range the command checks itself).
finite_float = float_in()


def floats_in(
    count: int, lo: float = -math.inf, hi: float = math.inf
) -> Callable[[str], tuple[float, ...]]:
    """`count` comma-separated finite floats within lo..hi, e.g. X,Y,Z."""
    one = float_in(lo, hi)

    def parse(text: str) -> tuple[float, ...]:
        parts = text.split(",")
        if len(parts) != count:
            raise argparse.ArgumentTypeError(f"'{text}': expected {count} comma-separated numbers")
        return tuple(one(part.strip()) for part in parts)

    parse.__name__ = "numbers"
    return parse


def port_url(text: str) -> str:
    """A device or pty path, or socket://host:port / rfc2217://host:port (port 1..65535)."""
    scheme, sep, rest = text.partition("://")
    if not sep:
        if not text or "\0" in text:
            raise argparse.ArgumentTypeError(f"{text!r}: expected a device or pty path")
        return text
    if scheme not in ("socket", "rfc2217"):
        hint = " (pyserial's loop:// does not work with asyncio; use a pty)"
        hint = hint if scheme == "loop" else ""
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected a device or pty path, or socket://host:port{hint}"
        )
    host, colon, port = rest.partition("/")[0].rpartition(":")
    if not colon or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r}: expected {scheme}://host:port, port 1..65535")
    return text
