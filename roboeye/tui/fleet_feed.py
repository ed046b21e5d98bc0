"""The console's fleet over Zenoh: the links of its cells, and every cell seen, as `roboeye
fleet status` lists them (roboeye.daemon.fleet), kept up to date without polling: from the
cells' liveliness tokens (up or gone) and their status publications (each cell publishes its
status on change and every `status_period_s`; "last seen" is the age of the latest)."""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from typing import Any

from roboeye.daemon.fleet import Coming, fleet_row, follow
from roboeye.errors import UserError
from roboeye.tui.client import Client, ConsoleLink

#: What the cell list follows besides the liveliness tokens.
STATUS_KEYS = ["roboeye/*/status"]
#: Seconds between attempts to open the fleet's session while its endpoint refuses.
RETRY_S = 1.0


@dataclass
class FleetTable:
    """Every cell seen since the console started: up or not, its latest status and when."""

    up: dict[str, bool] = field(default_factory=dict)
    status: dict[str, tuple[float, dict[str, Any]]] = field(default_factory=dict)
    #: Why the fleet cannot be reached now (None while its session is open).
    error: str | None = None

    def note(self, cell: str, value: Any, now: float) -> None:
        """A liveliness change or a status sample of `cell`; anything else is ignored (a
        publication on roboeye/*/status that is not a cell's status)."""
        if isinstance(value, Coming):
            self.up[cell] = value.up
            return
        try:
            fleet_row(cell, True, now, value, now)
        except (KeyError, TypeError, AttributeError):
            return
        self.status[cell] = (now, value)

    def rows(self, now: float) -> list[dict[str, Any]]:
        return [fleet_row(cell, self.up.get(cell, False), *self.status.get(cell, (None, None)),
                          now=now) for cell in sorted(set(self.up) | set(self.status))]


class ZenohFleet:
    """Cells reached over Zenoh at `endpoints`: `make_client(cell)` makes a client of one
    (ZenohApiClient), `open_session()` the session the cell list follows."""

    def __init__(self, endpoints: list[str], make_client: Callable[[str], Client],
                 open_session: Callable[[], Any]) -> None:
        self.endpoints = endpoints
        self.make_client, self.open_session = make_client, open_session

    @property
    def where(self) -> str:
        return f"--zenoh {','.join(self.endpoints)}"

    def link(self, cell: str) -> ConsoleLink:
        return ConsoleLink(lambda: self.make_client(cell), f"{self.where} --cell {cell}",
                           hint=f"Is it up? `roboeye fleet status {self.where}` lists the "
                                "cells.", cell=cell)

    async def tables(self) -> AsyncIterator[FleetTable]:
        """The table after every change (and while the endpoint refuses: its error, retried
        every RETRY_S)."""
        table = FleetTable()
        while True:
            try:
                session = await asyncio.to_thread(self.open_session)
            except UserError as error:
                table.error = str(error)
                yield table
                await asyncio.sleep(RETRY_S)
                continue
            table.error = None
            yield table
            try:
                async for cell, value in follow(session, STATUS_KEYS):
                    table.note(cell, value, time.time())
                    yield table
            except Exception as error:  # the session broke under the subscriptions
                table.error = f"{self.where}: {error or type(error).__name__}"
                yield table
            finally:
                with contextlib.suppress(Exception):
                    await asyncio.to_thread(session.close)
            await asyncio.sleep(RETRY_S)
