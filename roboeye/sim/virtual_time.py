"""An asyncio event loop on virtual time: when nothing is ready, the clock jumps to the next
timer instead of sleeping, so timeouts, rates and watchdogs keep their meaning while a long
simulated run takes milliseconds. Real file descriptors (ptys, sockets) are still polled,
without waiting, but virtual timeouts run out long before real bytes cross a real pty: use
it with in-process links (`roboeye.sim.harness`), not with ptys or subprocesses. The loop
only blocks for real when no timer is pending.

Each loop iteration also advances the clock by one microsecond, as a real clock would: code
that sleeps the float rounding error left before a deadline then finishes instead of
spinning at a frozen time."""

from __future__ import annotations

import asyncio
import selectors
from collections.abc import Coroutine
from typing import Any, TypeVar

T = TypeVar("T")
TICK_S = 1e-6


class _JumpingSelector(selectors.DefaultSelector):  # type: ignore[misc, valid-type]
    def __init__(self) -> None:
        super().__init__()
        self.loop: VirtualTimeLoop | None = None

    def select(self, timeout: float | None = None):  # type: ignore[override]
        events = super().select(0)
        if self.loop is not None:
            self.loop.advance(TICK_S)
        if events or (timeout is not None and timeout <= TICK_S):
            return events
        if timeout is None or self.loop is None:  # no timer pending: wait for real I/O
            return super().select(timeout)
        self.loop.advance(timeout - TICK_S)
        return []


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """`loop.time()` starts at 0 and only moves when the loop would otherwise wait."""

    def __init__(self) -> None:
        selector = _JumpingSelector()
        super().__init__(selector)
        selector.loop = self
        self._virtual_now = 0.0

    def time(self) -> float:
        return self._virtual_now

    def advance(self, seconds: float) -> None:
        self._virtual_now += seconds


def run_virtual(coro: Coroutine[Any, Any, T]) -> T:
    """Run a coroutine to completion on a fresh virtual-time loop."""
    with asyncio.Runner(loop_factory=VirtualTimeLoop) as runner:
        return runner.run(coro)
