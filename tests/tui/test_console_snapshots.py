"""Every pane of the console at 80x24 and 160x48, fed the replies recorded from a real daemon,
and the banner of a console whose daemon is down."""

from __future__ import annotations

from pathlib import Path

import pytest

from roboeye.tui.app import PANES, ConsoleApp
from tests.tui.recorded_daemon import RecordedDaemon

SIZES = [(80, 24), (160, 48)]


@pytest.mark.parametrize("size", SIZES, ids=lambda s: f"{s[0]}x{s[1]}")
@pytest.mark.parametrize("pane", [p for p, _, _ in PANES])
def test_pane_snapshot(snap_compare, recorded_daemon: RecordedDaemon, pane: str,
                       size: tuple[int, int]) -> None:
    app = ConsoleApp(recorded_daemon.socket_path, poll=False)

    async def show(pilot) -> None:
        app.sub_title = "recorded daemon"
        app.action_show_pane(pane)
        await pilot.pause()
        await app.refresh_snapshot(with_frame=True)
        await pilot.pause()

    assert snap_compare(app, terminal_size=size, run_before=show)


@pytest.mark.parametrize("size", SIZES, ids=lambda s: f"{s[0]}x{s[1]}")
def test_unreachable_banner_snapshot(snap_compare, size: tuple[int, int]) -> None:
    app = ConsoleApp(Path("/nonexistent/roboeye.sock"), poll=False)

    async def show(pilot) -> None:
        app.sub_title = "no daemon"
        await pilot.pause()

    assert snap_compare(app, terminal_size=size, run_before=show)
