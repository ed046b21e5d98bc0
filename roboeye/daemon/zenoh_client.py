"""A client of a cell over Zenoh, with ApiClient's interface (request, events), and the fleet
view of every cell it can reach (docs/ZENOH.md).

The session is a Zenoh client of the endpoint(s) given (`--zenoh`), scouting off; a cell
reached through another cell (a mesh) or a router is reached the same way. Zenoh's calls
block, so they run in threads; callbacks come on Zenoh's threads and are handed to the loop.
A motion request names this client's lease, whose heartbeats a thread publishes from the
first motion request until the client closes (zenoh_lease.py).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import secrets
import threading
import time
from collections.abc import AsyncIterator, Callable
from typing import Any

from roboeye.daemon.client import ApiRequestError
from roboeye.daemon.zenoh_config import (
    MOTION_OPS,
    ZenohConfig,
    cell_key,
    import_zenoh,
    open_session,
    session_settings,
)
from roboeye.errors import UserError

#: Seconds a request waits for its reply (a motion's: MOTION_TIMEOUT_S). A cell that does
#: not let this user make the request never answers (Zenoh's access control drops it).
REQUEST_TIMEOUT_S = 10.0
MOTION_TIMEOUT_S = 120.0
#: How long after its lease began a motion request refused for want of a heartbeat is asked
#: again (the first heartbeat may reach the cell after the request, on a loaded machine).
FIRST_BEAT_S = 2.0


def client_session(endpoints: list[str], auth: ZenohConfig | None = None) -> Any:
    """A Zenoh client session of `endpoints`, with the credentials of `auth` (its user,
    password file and TLS files; its other keys are a cell's and are not used)."""
    import_zenoh()
    zc = ZenohConfig(**{k: getattr(auth, k) for k in (
        "user", "password_file", "tls_root_ca", "tls_cert", "tls_key")}) if auth else \
        ZenohConfig()
    return open_session(session_settings(zc, mode="client", listen=(),
                                         connect=tuple(endpoints)))


def _error_code(reply: dict[str, Any]) -> str | None:
    error = reply.get("error")
    return error.get("code") if isinstance(error, dict) else None


def _decode(payload: Any) -> Any:
    try:
        return json.loads(payload.to_bytes())
    except ValueError:
        return None


class ZenohApiClient:
    """ApiClient's requests and events, to the cell `cell` over Zenoh."""

    def __init__(self, endpoints: list[str], cell: str, auth: ZenohConfig | None = None,
                 timeout_s: float = REQUEST_TIMEOUT_S) -> None:
        self.endpoints, self.cell, self.auth = endpoints, cell, auth
        self.timeout_s = timeout_s
        self.session: Any = None
        self.lease_id = secrets.token_hex(8)
        self._beating: threading.Thread | None = None
        self._lease_started = 0.0
        self._stop = threading.Event()

    @property
    def where(self) -> str:
        return f"--zenoh {','.join(self.endpoints)} --cell {self.cell}"

    async def connect(self, timeout_s: float = 0.0) -> ZenohApiClient:
        self.session = await asyncio.to_thread(client_session, self.endpoints, self.auth)
        return self

    async def close(self) -> None:
        self._stop.set()
        if self._beating is not None:
            await asyncio.to_thread(self._beating.join, 1.0)
        if self.session is not None:
            with contextlib.suppress(Exception):
                await asyncio.to_thread(self.session.close)
            self.session = None

    async def __aenter__(self) -> ZenohApiClient:
        return self if self.session is not None else await self.connect()

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def request(self, op: str, **fields: Any) -> Any:
        """One request and its reply's result; an error reply raises ApiRequestError."""
        if op in MOTION_OPS:
            self._hold_lease()
            fields = {**fields, "lease": self.lease_id}
        timeout = MOTION_TIMEOUT_S if op in MOTION_OPS else self.timeout_s
        payload = json.dumps({"op": op, **fields}).encode()
        reply = await self._get(op, payload, timeout)
        while op in MOTION_OPS and _error_code(reply) == "lease_required" and \
                time.monotonic() - self._lease_started < FIRST_BEAT_S:
            # The lease's first heartbeat and the request travel apart: the cell may see the
            # request first. Refused, it ran nothing, so asking again is safe.
            await asyncio.sleep(0.05)
            reply = await self._get(op, payload, timeout)
        if not reply.get("ok"):
            error = reply.get("error") if isinstance(reply.get("error"), dict) else {}
            raise ApiRequestError(error.get("code", "internal"), error.get("message", ""))
        return reply.get("result")

    async def _get(self, op: str, payload: bytes, timeout: float) -> dict[str, Any]:
        """The first reply that is a JSON object, handed to the loop as it arrives (no thread
        waits for the query to end); none before the query ends is a UserError."""
        import zenoh

        assert self.session is not None
        loop = asyncio.get_running_loop()
        answer: asyncio.Future[dict[str, Any] | None] = loop.create_future()

        def settle(value: dict[str, Any] | None) -> None:
            if not answer.done():
                answer.set_result(value)

        replies: list[dict[str, Any]] = []  # kept here too: the end settles with the first

        def on_reply(reply: Any) -> None:
            decoded = _decode(reply.ok.payload if reply.ok is not None else reply.err.payload)
            if isinstance(decoded, dict):
                replies.append(decoded)
                with contextlib.suppress(RuntimeError):  # the loop closed
                    loop.call_soon_threadsafe(settle, decoded)

        def on_end() -> None:
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(settle, replies[0] if replies else None)

        self.session.get(cell_key(self.cell, "api", op), zenoh.handlers.Callback(
            on_reply, on_end), payload=payload, timeout=timeout,
            target=zenoh.QueryTarget.ALL)
        reply = await answer
        if reply is None:
            raise UserError(f"{self.where}: no reply to {op!r} within {timeout:g} s (the cell "
                            "is not up, or this user may not make that request: "
                            "docs/ZENOH.md)")
        return reply

    def _hold_lease(self) -> None:
        """Heartbeats of this client's lease, from now until close(), at 3 per lease."""
        if self._beating is not None:
            return
        key = cell_key(self.cell, "lease", self.lease_id)
        publisher = self.session.declare_publisher(key)
        publisher.put(b"")  # live before the request arrives, as a rule (see request)
        self._lease_started = time.monotonic()

        def beat() -> None:
            while not self._stop.wait(0.1):
                with contextlib.suppress(Exception):
                    publisher.put(b"")

        self._beating = threading.Thread(target=beat, name="zenoh-lease", daemon=True)
        self._beating.start()

    async def events(self, kinds: list[str] | None = None) -> AsyncIterator[dict[str, Any]]:
        """The cell's events (every kind, or `kinds`), as the socket's subscription yields
        them."""
        keys = [cell_key(self.cell, "events", k) for k in kinds] if kinds else \
            [cell_key(self.cell, "events", "*")]
        async for _key, event in subscribe(self.session, keys):
            if isinstance(event, dict):
                yield event


async def subscribe(session: Any, keys: list[str], decode: Callable[[Any], Any] = _decode
                    ) -> AsyncIterator[tuple[str, Any]]:
    """(key, decoded payload) of every sample on `keys`, on the caller's loop."""
    loop = asyncio.get_running_loop()
    queue: asyncio.Queue[tuple[str, Any]] = asyncio.Queue(1024)

    def offer(item: tuple[str, Any]) -> None:
        if queue.full():
            queue.get_nowait()
        queue.put_nowait(item)

    def on_sample(sample: Any) -> None:
        item = (str(sample.key_expr), decode(sample.payload))
        with contextlib.suppress(RuntimeError):
            loop.call_soon_threadsafe(offer, item)

    subscribers = [session.declare_subscriber(k, on_sample) for k in keys]
    try:
        while True:
            yield await queue.get()
    finally:
        for s in subscribers:
            with contextlib.suppress(Exception):
                s.undeclare()
