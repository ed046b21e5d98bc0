"""The console's connection to the daemon: JSON-lines requests over its Unix socket.

One request is in flight at a time on one connection (replies are matched by id anyway), so
the console never interleaves a jog with a status poll. A lost or refused connection raises
`DaemonUnreachable`; the app shows its banner and calls `request` again later, which reconnects.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import json
from pathlib import Path
from typing import Any

#: A reply line may carry a camera frame (base64 JPEG): allow a few MiB per line.
LINE_LIMIT_BYTES = 8 * 1024 * 1024


class DaemonUnreachable(Exception):
    """The daemon's socket is absent, refused the connection, or closed it mid-request."""


class RequestFailed(Exception):
    """The daemon answered with an error reply; `code` is its error code (docs/API.md)."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code


class ApiClient:
    def __init__(self, socket_path: Path, timeout_s: float = 5.0) -> None:
        self.socket_path = Path(socket_path)
        self.timeout_s = timeout_s
        self._ids = itertools.count(1)
        self._lock = asyncio.Lock()
        self._reader: asyncio.StreamReader | None = None
        self._writer: asyncio.StreamWriter | None = None

    @property
    def connected(self) -> bool:
        return self._writer is not None and not self._writer.is_closing()

    async def _connect(self) -> None:
        try:
            self._reader, self._writer = await asyncio.wait_for(
                asyncio.open_unix_connection(str(self.socket_path), limit=LINE_LIMIT_BYTES),
                self.timeout_s)
        except (OSError, TimeoutError) as error:
            raise DaemonUnreachable(f"{self.socket_path}: {error}") from error

    async def close(self) -> None:
        writer, self._reader, self._writer = self._writer, None, None
        if writer is not None:
            writer.close()
            with contextlib.suppress(OSError):
                await writer.wait_closed()

    async def request(self, op: str, **fields: Any) -> Any:
        """Send one request and return its `result`; raise RequestFailed on an error reply."""
        async with self._lock:
            if not self.connected:
                await self._connect()
            request_id = next(self._ids)
            line = json.dumps({"id": request_id, "op": op, **fields}) + "\n"
            try:
                assert self._writer is not None and self._reader is not None
                self._writer.write(line.encode())
                await self._writer.drain()
                reply = await asyncio.wait_for(self._reply(request_id), self.timeout_s)
            except (OSError, TimeoutError, asyncio.IncompleteReadError, ValueError) as error:
                await self.close()
                raise DaemonUnreachable(f"{self.socket_path}: {error or type(error).__name__}"
                                        ) from error
        if not reply.get("ok"):
            error = reply.get("error") or {}
            raise RequestFailed(str(error.get("code", "error")),
                                str(error.get("message", "the daemon refused the request")))
        return reply.get("result")

    async def _reply(self, request_id: int) -> dict[str, Any]:
        """The reply with our id; event lines of a subscription on this connection are skipped."""
        assert self._reader is not None
        while True:
            raw = await self._reader.readline()
            if not raw:
                raise asyncio.IncompleteReadError(b"", None)
            message = json.loads(raw)
            if isinstance(message, dict) and message.get("id") == request_id:
                return message
