"""`roboeye fleet status | watch`: every cell reachable over Zenoh (docs/ZENOH.md).

A cell is up while its liveliness token `roboeye/<cell>/alive` is; its row comes from its
`status` request (one query answered by every cell) and, in `watch`, its events merged
with a `cell` field and its comings and goings as `cell` events.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import Any

from roboeye.daemon.zenoh_client import REQUEST_TIMEOUT_S, _decode, subscribe

ALIVE = "roboeye/*/alive"


def _cell_of(key: str) -> str:
    return key.split("/")[1]


def cells_up(session: Any, timeout_s: float = 2.0) -> set[str]:
    return {_cell_of(str(r.ok.key_expr)) for r in session.liveliness().get(ALIVE,
                                                                           timeout=timeout_s)
            if r.ok is not None}


def statuses(session: Any, timeout_s: float = REQUEST_TIMEOUT_S
             ) -> dict[str, tuple[float, dict[str, Any]]]:
    """Each cell's status reply and when it came (time.time()), by cell name (one query:
    every cell answers it)."""
    import zenoh

    found: dict[str, tuple[float, dict[str, Any]]] = {}
    for answer in session.get("roboeye/*/api/status", timeout=timeout_s,
                              target=zenoh.QueryTarget.ALL,
                              consolidation=zenoh.ConsolidationMode.NONE):
        if answer.ok is None:
            continue
        reply = _decode(answer.ok.payload)
        if isinstance(reply, dict) and reply.get("ok"):
            found[_cell_of(str(answer.ok.key_expr))] = (time.time(), reply["result"])
    return found


def fleet_rows(session: Any, timeout_s: float = 3.0) -> list[dict[str, Any]]:
    """One row per cell seen: up (liveliness) and what its status says (None: no reply)."""
    up = cells_up(session, timeout_s)
    status = statuses(session, timeout_s)
    now = time.time()
    return [fleet_row(cell, cell in up, *status.get(cell, (None, None)), now=now)
            for cell in sorted(up | set(status))]


def fleet_row(cell: str, up: bool, seen: float | None, status: dict[str, Any] | None,
              now: float) -> dict[str, Any]:
    """A cell's row: up or not, and what its `status` (received at `seen`) says."""
    known = status is not None
    return {"cell": cell, "up": up,
            "robot": status["robot"]["profile"] if known else None,
            "fsm": status["fsm"]["state"] if known else None,
            "task": status["task"] if known else None,
            "health": health_of(status) if known else None,
            "last_seen_s": None if seen is None else round(now - seen, 3)}


def health_of(status: dict[str, Any]) -> str:
    """"ok", or what is wrong: e-stopped, not ready, the daemon tasks that are down."""
    down = [name for name, h in status["health"].items() if not h.get("alive", True)]
    wrong = (["estop"] if status["estop"].get("latched") else []) + \
        ([] if status["ready"] else ["not ready"]) + \
        ([] if status["link"].get("connected", True) else ["link down"]) + down
    return "ok" if not wrong else ",".join(wrong)


def row_fields(row: dict[str, Any]) -> tuple[str, ...]:
    """A row's columns as text (HEADER's): cell, up, robot, fsm, task, health, last seen."""
    task = row["task"]
    what = "idle" if task is None else f"{task['id']} {task['kind']} {task['step'] or '-'}"
    seen = "-" if row["last_seen_s"] is None else f"{row['last_seen_s']:.1f}s"
    return (row["cell"], "up" if row["up"] else "down", row["robot"] or "-", row["fsm"] or "-",
            what, row["health"] or "-", seen)


def format_row(row: dict[str, Any]) -> str:
    cell, up, robot, fsm, what, health, seen = row_fields(row)
    return f"{cell:16s} {up:4s} {robot:10s} {fsm:10s} {what:28s} {health:12s} {seen}"


HEADER = f"{'cell':16s} {'':4s} {'robot':10s} {'fsm':10s} {'task':28s} {'health':12s} last seen"


async def watch(session: Any, kinds: list[str] | None = None
                ) -> AsyncIterator[dict[str, Any]]:
    """Every cell's events, with its name, and `cell` events when one comes or goes."""
    keys = [f"roboeye/*/events/{k}" for k in kinds] if kinds else ["roboeye/*/events/*"]
    async for cell, event in follow(session, keys):
        if isinstance(event, Coming):
            yield {"event": "cell", "cell": cell, "data": {"up": event.up}}
        elif isinstance(event, dict):
            yield {"cell": cell, **event}


@dataclass(frozen=True)
class Coming:
    """A cell's liveliness token came (up) or went."""

    up: bool


async def follow(session: Any, keys: list[str]) -> AsyncIterator[tuple[str, Any]]:
    """(cell, Coming) when a cell comes or goes (first: every cell up now), merged with
    (cell, decoded payload) of every sample on `keys` (roboeye/*/...)."""
    loop = asyncio.get_running_loop()
    changes: asyncio.Queue[tuple[str, Coming]] = asyncio.Queue()

    def on_alive(sample: Any) -> None:
        import zenoh

        change = (_cell_of(str(sample.key_expr)), Coming(sample.kind == zenoh.SampleKind.PUT))
        with contextlib.suppress(RuntimeError):
            loop.call_soon_threadsafe(changes.put_nowait, change)

    alive = session.liveliness().declare_subscriber(ALIVE, on_alive, history=True)
    samples = subscribe(session, keys, _decode)
    pending: set[asyncio.Future[Any]] = set()
    try:
        next_sample = asyncio.ensure_future(anext(samples))
        next_change = asyncio.ensure_future(changes.get())
        pending = {next_sample, next_change}
        while True:
            done, _ = await asyncio.wait(pending, return_when=asyncio.FIRST_COMPLETED)
            if next_change in done:
                yield next_change.result()
                next_change = asyncio.ensure_future(changes.get())
            if next_sample in done:
                key, value = next_sample.result()
                yield _cell_of(key), value
                next_sample = asyncio.ensure_future(anext(samples))
            pending = {next_sample, next_change}
    finally:
        for job in pending:
            job.cancel()
        # The generator runs in its task until that takes the cancellation: then it can close.
        await asyncio.gather(*pending, return_exceptions=True)
        await samples.aclose()
        with contextlib.suppress(Exception):
            alive.undeclare()
