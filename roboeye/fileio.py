"""Atomic file writes: a crash, a full disk or Ctrl-C never leaves a half-written file behind.

Every output of every command goes through here, so the rules hold everywhere:
- an output path that exists and is not a regular file (a FIFO, a socket, a device, a
  directory) is refused, never replaced; a symlink to a regular file is written through;
- an existing file keeps its mode; a new file gets the umask's mode (0666 & ~umask);
- `OutputSet` writes several files as one step: each is staged beside its target as it is
  produced, and all are renamed into place only when everything has been computed; an error
  or an interrupt before that removes the staged files and leaves the old outputs alone;
- two outputs of one command are never one file (the same path, or paths that a symlink or
  a hard link make one file): `check_distinct` refuses them before any work, and `OutputSet`
  refuses a second file for a target it already holds, so nothing is written over itself;
- every failure (read-only folder, a parent that is a file, a full disk) is a UserError that
  names the path.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
import weakref
from collections.abc import Iterable
from pathlib import Path

from roboeye.errors import UserError


class OutputError(UserError):
    """An output path cannot be written (its message names the path and why)."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _describe_os_error(path: str | os.PathLike[str], error: OSError) -> str:
    """One line naming `path` and the reason, without Python's exception syntax."""
    reason = error.strerror or str(error)
    return f"{os.fspath(path)}: {reason}"


def _output_target(path: str | os.PathLike[str]) -> Path:
    """Where a write to `path` lands: the path itself, or the regular file a symlink names.
    Refuses what exists and is not a regular file (FIFO, socket, device, directory)."""
    given = Path(path)
    target = Path(os.path.realpath(given)) if given.is_symlink() else given
    try:
        mode = target.stat().st_mode
    except FileNotFoundError:
        return target
    except OSError as error:
        raise OutputError(_describe_os_error(given, error)) from None
    if stat.S_ISDIR(mode):
        raise OutputError(f"{given}: is a directory, expected a file path")
    if not stat.S_ISREG(mode):
        raise OutputError(
            f"{given}: exists and is not a regular file (a FIFO, socket or device): refused"
        )
    return target


def _identity(path: Path) -> tuple[object, ...]:
    """What makes two paths one file: the device and inode of an existing file (a hard or
    symbolic link shares them), else the path with every symlink resolved."""
    real = os.path.realpath(path)
    try:
        info = os.stat(real)
    except OSError:
        return ("path", real)
    return ("inode", info.st_dev, info.st_ino)


def check_distinct(
    outputs: dict[str, str | os.PathLike[str]],
    inputs: Iterable[str | os.PathLike[str]] = (),
) -> None:
    """Refuse, before anything is computed or written, two outputs that are one file, or an
    output that is one of the command's `inputs`; `outputs` maps what names each output for
    people (an option) to its path."""
    seen = {_identity(Path(path)): (f"the input {path}", Path(path)) for path in inputs}
    for what, path in outputs.items():
        given = Path(path)
        key = _identity(given)
        if key in seen:
            other, other_path = seen[key]
            same = "" if other_path == given else f" (as {other_path})"
            raise OutputError(f"{given}: {what} would be written over {other}{same}: "
                              "give it another path (nothing written)")
        seen[key] = (what, given)


class OutputSet:
    """Files written all or nothing: `add` stages, `commit` renames every staged file.

    As a context manager, leaving it normally commits and an exception (or an interrupt)
    discards what was staged. Without one, a set that is dropped uncommitted (its command
    failed or was interrupted) discards itself when collected, or at exit. `remove` names
    stale files deleted at commit time (a used output folder's old images do not survive as
    if they were new)."""

    def __init__(self) -> None:
        self._staged: list[tuple[Path, Path, int]] = []  # (temp file, target, mode)
        self._remove: list[Path] = []
        self._created: list[Path] = []  # folders made for the outputs, removed on discard
        self._umask = _umask()
        weakref.finalize(self, _discard, self._staged, self._created)

    def add(self, path: str | os.PathLike[str], data: bytes) -> None:
        given = Path(path)
        target = _output_target(given)
        key = _identity(target)
        if any(_identity(staged) == key for _, staged, _ in self._staged):
            raise OutputError(f"{given}: two outputs of this command would be this one file, "
                              "the second over the first: refused (nothing written)")
        try:
            mode = stat.S_IMODE(target.stat().st_mode)
        except FileNotFoundError:
            mode = 0o666 & ~self._umask
        except OSError as error:
            raise OutputError(_describe_os_error(given, error)) from None
        try:
            self._make_folders(target.parent)
        except OSError as error:
            raise OutputError(_describe_os_error(error.filename or target.parent, error)) from None
        try:
            fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", dir=target.parent)
        except OSError as error:
            raise OutputError(f"{given}: cannot write in {target.parent} "
                              f"({error.strerror or error})") from None
        temp = Path(tmp_name)
        self._staged.append((temp, target, mode))
        try:
            with os.fdopen(fd, "wb") as handle:
                handle.write(data)
                handle.flush()
                os.fsync(handle.fileno())
            os.chmod(temp, mode)
        except OSError as error:
            raise OutputError(_describe_os_error(given, error)) from None

    def _make_folders(self, folder: Path) -> None:
        missing = []
        while not folder.exists() and folder != folder.parent:
            missing.append(folder)
            folder = folder.parent
        for path in reversed(missing):
            path.mkdir()
            self._created.append(path)

    def remove(self, paths: Iterable[str | os.PathLike[str]]) -> None:
        self._remove += [Path(p) for p in paths]

    def discard(self) -> None:
        _discard(self._staged, self._created)
        self._remove.clear()

    def commit(self) -> None:
        targets = {target for _, target, _ in self._staged}
        try:
            for stale in self._remove:
                if stale not in targets:
                    stale.unlink(missing_ok=True)
            for temp, target, _ in self._staged:
                os.replace(temp, target)
        except OSError as error:
            self.discard()
            raise OutputError(_describe_os_error(error.filename or "output", error)) from None
        for directory in {target.parent for target in targets}:
            _fsync_dir(directory)
        self._staged.clear()
        self._remove.clear()
        self._created.clear()

    def __enter__(self) -> OutputSet:
        return self

    def __exit__(self, kind: object, *rest: object) -> None:
        if kind is None:
            self.commit()
        else:
            self.discard()


def _discard(staged: list[tuple[Path, Path, int]], created: list[Path]) -> None:
    for temp, _, _ in staged:
        temp.unlink(missing_ok=True)
    for folder in reversed(created):
        with contextlib.suppress(OSError):  # not empty: something else is in it now
            folder.rmdir()
    staged.clear()
    created.clear()


def _fsync_dir(directory: Path) -> None:
    with contextlib.suppress(OSError):  # some file systems cannot fsync a directory
        dir_fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write one file: a temp file beside the target, fsynced, renamed over it."""
    with OutputSet() as outputs:
        outputs.add(path, data)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))
