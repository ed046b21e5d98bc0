"""The console's link to the daemon: the daemon's own `ApiClient`, with what a console that
stays open all day needs on top: a timeout on every request, and a fresh connection after any
failure. A lost or refused connection raises `DaemonUnreachable`; the app shows its banner and
calls `request` again later, which reconnects."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

from roboeye.daemon.client import ApiClient, ApiRequestError
from roboeye.errors import UserError


class DaemonUnreachable(Exception):
    """The daemon's socket is absent, refused the connection, or closed it mid-request."""


class RequestFailed(Exception):
    """The daemon answered with an error reply; `code` is its error code (docs/API.md)."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code


class ConsoleLink:
    def __init__(self, socket_path: Path, timeout_s: float = 5.0) -> None:
        self.socket_path = Path(socket_path)
        self.timeout_s = timeout_s
        self._client: ApiClient | None = None

    async def close(self) -> None:
        client, self._client = self._client, None
        if client is not None:
            await client.close()

    async def request(self, op: str, **fields: Any) -> Any:
        """One request's result; RequestFailed on an error reply, DaemonUnreachable otherwise."""
        try:
            if self._client is None:
                self._client = await asyncio.wait_for(
                    ApiClient(self.socket_path).connect(), self.timeout_s)
            return await asyncio.wait_for(self._client.request(op, **fields), self.timeout_s)
        except ApiRequestError as error:
            raise RequestFailed(error.code, str(error)) from error
        except (UserError, OSError, TimeoutError, ValueError) as error:
            await self.close()
            raise DaemonUnreachable(f"{self.socket_path}: {error or type(error).__name__}"
                                    ) from error
