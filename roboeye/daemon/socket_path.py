"""The API socket's path and the descriptors behind it: a path is taken only when it is free
or a stale socket, never a live daemon's socket, another kind of file or a symbolic link; and
the soft limit of open descriptors is raised so a connection storm meets the connection cap,
not the descriptor limit.
"""

from __future__ import annotations

import contextlib
import errno
import os
import resource
import socket
import stat
from pathlib import Path

from roboeye.errors import UserError

#: Descriptors a raised soft limit gets when the hard limit is unlimited.
UNLIMITED_FDS = 1 << 16


def raise_fd_limit() -> int:
    """Raise the soft limit of open descriptors to the hard one (systemd's default soft limit
    is 1024); returns the soft limit in force. The connection cap keeps the daemon far below
    it either way."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    target = hard if hard != resource.RLIM_INFINITY else max(soft, UNLIMITED_FDS)
    if soft != resource.RLIM_INFINITY and soft < target:
        with contextlib.suppress(ValueError, OSError):
            resource.setrlimit(resource.RLIMIT_NOFILE, (target, hard))
    return resource.getrlimit(resource.RLIMIT_NOFILE)[0]


def bind_socket(path: Path) -> socket.socket:
    """A Unix socket bound at `path` (mode 0660 from birth). The path is taken only when free
    or a stale socket (nobody listening: ECONNREFUSED); a live socket, a file of another
    kind or a symbolic link (never followed) raise UserError and are left as they are."""
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        try:
            _bind(sock, path)
        except OSError as error:
            if error.errno != errno.EADDRINUSE:
                raise
            _remove_stale_socket(path)
            _bind(sock, path)  # bind never replaces a file: one made meanwhile is refused
    except OSError as error:
        sock.close()
        raise UserError(f"socket {path}: cannot listen there ({error.strerror or error})"
                        ) from None
    except BaseException:
        sock.close()
        raise
    return sock


def _bind(sock: socket.socket, path: Path) -> None:
    old = os.umask(0o117)  # the socket is born 0660: no window with wider access
    try:
        sock.bind(str(path))
    finally:
        os.umask(old)


def _remove_stale_socket(path: Path) -> None:
    """Remove `path` if it is a socket nobody listens on; otherwise raise UserError."""
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return
    if stat.S_ISLNK(mode):
        raise UserError(f"{path} is a symbolic link (not followed: give the socket's own "
                        "path)")
    if not stat.S_ISSOCK(mode):
        raise UserError(f"{path} exists and is not a socket (not removed: give another path)")
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as probe:
        probe.setblocking(False)  # a full backlog must not block us: it is a live daemon too
        code = probe.connect_ex(str(path))
    if code == errno.ENOENT:  # gone meanwhile
        return
    if code == errno.ECONNREFUSED:  # stale: nobody listens
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)
        return
    if code in (0, errno.EAGAIN, errno.EINPROGRESS):
        raise UserError(f"another daemon is listening at {path} (stop it first, or give "
                        "another path)")
    raise UserError(f"socket {path}: cannot check who listens there ({os.strerror(code)})")
