"""A client of the daemon's API socket (JSON lines), used by the CLI, the demo and tests."""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import json
import os
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

from roboeye.errors import UserError

DEFAULT_SOCKET = "/run/roboeye/roboeye.sock"
SOCKET_ENV = "ROBOEYE_SOCKET"
READ_LIMIT = 64 << 20


def default_socket() -> str:
    return os.environ.get(SOCKET_ENV, DEFAULT_SOCKET)


class ApiRequestError(UserError):
    """The daemon answered a request with an error (code and one-line message)."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(f"{code}: {message}")
        self.code = code


class ConnectionLost(UserError):
    """The daemon closed (or reset) the connection before answering."""


class ApiClient:
    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = str(path)
        self._reader: asyncio.StreamReader | None = None
        self._writer: asyncio.StreamWriter | None = None
        self._ids = itertools.count(1)
        self._lock = asyncio.Lock()

    async def connect(self, timeout_s: float = 0.0) -> ApiClient:
        """Connect, retrying for `timeout_s` while the socket does not exist yet."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while True:
            try:
                self._reader, self._writer = await asyncio.open_unix_connection(
                    self.path, limit=READ_LIMIT)
                return self
            except (FileNotFoundError, ConnectionRefusedError) as error:
                if loop.time() >= deadline:
                    raise UserError(f"--socket {self.path}: no daemon listening ({error.strerror};"
                                    " is `roboeye run` running?)") from None
                await asyncio.sleep(0.1)
            except PermissionError:
                raise UserError(f"--socket {self.path}: permission denied (the socket is 0660: "
                                "join the daemon's group)") from None

    async def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            with contextlib.suppress(Exception):
                await self._writer.wait_closed()

    async def __aenter__(self) -> ApiClient:
        return self if self._writer else await self.connect()

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def send_line(self, data: bytes) -> None:
        assert self._writer is not None
        try:
            self._writer.write(data)
            await self._writer.drain()
        except ConnectionError as error:
            raise self._lost(error) from None

    async def read_reply(self) -> dict[str, Any]:
        """The next line from the daemon, a JSON object; UserError if the connection ended
        or the line is not one (not a daemon of ours at that path)."""
        assert self._reader is not None
        try:
            line = await self._reader.readline()
        except ConnectionError as error:
            raise self._lost(error) from None
        except ValueError:  # a line over READ_LIMIT
            raise UserError(f"--socket {self.path}: a reply longer than {READ_LIMIT} bytes"
                            ) from None
        if not line:
            raise self._lost(None)
        try:
            reply = json.loads(line)
        except ValueError:
            reply = None
        if not isinstance(reply, dict):
            raise UserError(f"--socket {self.path}: not a roboeye daemon's reply: "
                            f"{line[:60]!r}")
        return reply

    def _lost(self, error: OSError | None) -> ConnectionLost:
        why = f" ({error.strerror or error})" if error is not None else ""
        return ConnectionLost(f"--socket {self.path}: the daemon closed the connection{why}")

    async def request(self, op: str, **fields: Any) -> Any:
        """One request and its reply's result; an error reply raises ApiRequestError.

        One request is outstanding at a time, so an error reply with id null (the daemon
        could not read our line as far as its id: over the line limit, too many connections)
        is the answer to it."""
        async with self._lock:
            rid = next(self._ids)
            await self.send_line((json.dumps({"id": rid, "op": op, **fields}) + "\n").encode())
            while True:
                reply = await self.read_reply()
                if reply.get("id") == rid or (reply.get("id") is None and
                                              reply.get("ok") is False):
                    break
        if not reply.get("ok"):
            error = reply.get("error") if isinstance(reply.get("error"), dict) else {}
            raise ApiRequestError(error.get("code", "internal"), error.get("message", ""))
        return reply.get("result")

    async def events(self, kinds: list[str] | None = None) -> AsyncIterator[dict[str, Any]]:
        """Subscribe on this connection and yield events (use a connection of its own)."""
        await self.request("subscribe", **({"events": kinds} if kinds else {}))
        while True:
            yield await self.read_reply()


async def wait_for_tasks(client: ApiClient, ids: list[int], poll_s: float = 0.2,
                         on_progress=None) -> list[dict[str, Any]]:
    """Poll until every task of `ids` is done, failed or cancelled; their records."""
    wanted = set(ids)
    while True:
        tasks = [t for t in (await client.request("tasks_list"))["tasks"] if t["id"] in wanted]
        if on_progress is not None:
            on_progress(tasks, await client.request("status"))
        if len(tasks) == len(wanted) and all(t["state"] in ("done", "failed", "cancelled")
                                             for t in tasks):
            return tasks
        await asyncio.sleep(poll_s)


def socket_path(value: str | None) -> Path:
    return Path(value or default_socket())
