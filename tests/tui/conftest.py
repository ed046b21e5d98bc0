"""Fixtures of the console tests: a socket serving recorded daemon replies, in its own thread."""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.tui.recorded_daemon import RecordedDaemon


@pytest.fixture
def recorded_daemon(tmp_path: Path) -> Iterator[RecordedDaemon]:
    """A RecordedDaemon listening on a socket in tmp_path, served from a background loop."""
    daemon = RecordedDaemon(tmp_path / "recorded.sock")
    loop = asyncio.new_event_loop()
    started = threading.Event()
    stop = asyncio.Event()

    async def serve() -> None:
        async with daemon:
            started.set()
            await stop.wait()

    thread = threading.Thread(target=loop.run_until_complete, args=(serve(),), daemon=True)
    thread.start()
    assert started.wait(10), "the recorded daemon did not start"
    yield daemon
    loop.call_soon_threadsafe(stop.set)
    thread.join(10)
    loop.close()
