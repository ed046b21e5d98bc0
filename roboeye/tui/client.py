"""The console's link to a daemon: a client made by a factory (the daemon's own `ApiClient`
on its Unix socket, or `ZenohApiClient` to a cell), with what a console that stays open all
day needs on top: a timeout on every request, and a fresh client after any failure. A lost or
refused connection raises `DaemonUnreachable`; the app shows its banner and calls `request`
again later, which makes a new client and connects it."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

from roboeye.daemon.client import ApiClient, ApiRequestError
from roboeye.errors import UserError


class DaemonUnreachable(Exception):
    """The daemon's socket is absent, refused the connection, or closed it mid-request."""


class RequestFailed(Exception):
    """The daemon answered with an error reply; `code` is its error code (docs/API.md)."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code


class Client(Protocol):
    """What the console needs of a client: ApiClient's interface (ZenohApiClient has it)."""

    async def connect(self, timeout_s: float = 0.0) -> Any: ...

    async def request(self, op: str, **fields: Any) -> Any: ...

    async def close(self) -> None: ...


class ConsoleLink:
    """`make_client()` makes an unconnected client; `where` names it on the screen, `hint`
    says what to do while it is unreachable, `cell` is the cell's name (None: a socket)."""

    def __init__(self, make_client: Callable[[], Client], where: str,
                 hint: str = "Start it with `roboeye run --sim`.", cell: str | None = None,
                 timeout_s: float = 5.0) -> None:
        self.make_client, self.where, self.hint, self.cell = make_client, where, hint, cell
        self.timeout_s = timeout_s
        self._client: Client | None = None

    @classmethod
    def socket(cls, socket_path: Path) -> ConsoleLink:
        """The link of a daemon's Unix socket."""
        return cls(lambda: ApiClient(socket_path), str(socket_path))

    async def close(self) -> None:
        client, self._client = self._client, None
        if client is not None:
            await client.close()

    async def request(self, op: str, **fields: Any) -> Any:
        """One request's result; RequestFailed on an error reply, DaemonUnreachable otherwise."""
        try:
            if self._client is None:
                client = self.make_client()
                try:
                    await asyncio.wait_for(client.connect(), self.timeout_s)
                except BaseException:
                    await client.close()  # a half-opened client's resources go with it
                    raise
                self._client = client
            return await asyncio.wait_for(self._client.request(op, **fields), self.timeout_s)
        except ApiRequestError as error:
            raise RequestFailed(error.code, str(error)) from error
        except TimeoutError as error:
            await self.close()
            raise DaemonUnreachable(f"{self.where}: no reply within {self.timeout_s:g} s"
                                    ) from error
        except (UserError, OSError, ValueError) as error:
            await self.close()
            raise DaemonUnreachable(f"{self.where}: {error or type(error).__name__}"
                                    ) from error
