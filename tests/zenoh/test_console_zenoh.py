"""The console over Zenoh (`roboeye tui --zenoh`), a real Textual app driven by Pilot against
two real cells (daemon processes, `run --sim` with a Zenoh config; b dials a, the console dials
a and reaches b through it): with --cell it shows that cell's status and camera frame, and its
e-stop latches the cell; without --cell it starts on the cell list, live, and choosing a cell
opens that cell's panes (F7 back to the list, ctrl+e stopping the shown cell from there); a
cell killed -9 is shown gone (banner, list row down) and the console is back on it once it
restarts.

The cells run on the wall clock with a small camera at 2 fps (0.2 cores each measured): a
`--fast` daemon renders without pause on virtual time (0.86 cores measured, idle), which two
cores shared by the suite cannot spare for two cells.
The console is built from the command line's own arguments (roboeye.tui.cli)."""

from __future__ import annotations

import asyncio
import signal
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from textual.widgets import DataTable, Static, TabbedContent

from roboeye.cli import build_parser
from roboeye.daemon.client import ApiClient
from roboeye.tui.app import ConsoleApp
from roboeye.tui.camera_pane import CameraPane
from roboeye.tui.cli import _zenoh_console
from tests.tui.test_console_live import choose_row, until

from ..daemon.conftest import DaemonProcess, start_daemon
from .ports import free_endpoint

zenoh = pytest.importorskip("zenoh")
pytestmark = pytest.mark.timeout(300)

CELL_ARGS = ("--resolution", "640x360", "--objects", "1", "--blocks", "0", "--camera-fps", "2")
SIZE = (120, 36)
LIVELINESS_TIMEOUT_S = 2


@dataclass
class Cells:
    root: Path
    endpoint: str  # cell a's: the console's
    a: DaemonProcess
    b: DaemonProcess

    def start_b(self) -> DaemonProcess:
        return start_daemon(self.root / "b", *CELL_ARGS, "--zenoh-config",
                            str(self.root / "b.toml"), state_dir=self.root / "b" / "state")


@pytest.fixture(scope="module")
def cells(tmp_path_factory) -> Any:
    root = tmp_path_factory.mktemp("console-zenoh")
    ep_a, ep_b = free_endpoint(), free_endpoint()
    common = f"enabled = true\nliveliness_timeout_s = {LIVELINESS_TIMEOUT_S}\n"
    (root / "a.toml").write_text(f'[zenoh]\ncell = "a"\nlisten = ["{ep_a}"]\n' + common)
    (root / "b.toml").write_text(f'[zenoh]\ncell = "b"\nlisten = ["{ep_b}"]\n'
                                 f'connect = ["{ep_a}"]\n' + common)
    for name in "ab":
        (root / name).mkdir()
    with ThreadPoolExecutor(2) as pool:  # both start-ups at once: half the wait
        a = pool.submit(start_daemon, root / "a", *CELL_ARGS, "--zenoh-config",
                        str(root / "a.toml"))
        b = pool.submit(start_daemon, root / "b", *CELL_ARGS, "--zenoh-config",
                        str(root / "b.toml"))
        started = Cells(root, ep_a, a.result(), b.result())
    try:
        yield started
    finally:
        for daemon in (started.a, started.b):
            if daemon.proc.poll() is None:
                daemon.proc.kill()
                daemon.proc.wait()


def console(cells: Cells, *args: str) -> ConsoleApp:
    """The console `roboeye tui --zenoh <a's endpoint> ARGS` runs."""
    parsed = build_parser().parse_args(["tui", "--zenoh", cells.endpoint, *args])
    link, fleet = _zenoh_console(parsed)
    return ConsoleApp(link, fleet=fleet)


async def ask(daemon: DaemonProcess, op: str, **fields: Any) -> Any:
    """The daemon's answer over its own socket (what it is, not what the console says)."""
    async with ApiClient(daemon.socket) as client:
        return await client.request(op, **fields)


def state_line(app: ConsoleApp) -> str:
    return str(app.query_one("#state-line", Static).render())


def cell_rows(app: ConsoleApp) -> dict[str, list[str]]:
    table = app.query_one("#cells-table", DataTable)
    return {str(key.value): [str(c) for c in table.get_row(key)] for key in table.rows}


async def test_the_console_over_zenoh_shows_the_cell_and_its_estop_latches_it(cells) -> None:
    app = console(cells, "--cell", "a")
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: app.online and app.snapshot.status, "the console online",
                    timeout_s=60)
        assert app.sub_title == f"--zenoh {cells.endpoint} --cell a"
        status = await ask(cells.a, "status")
        assert app.snapshot.status["robot"] == status["robot"]
        assert state_line(app).startswith("cell a   FSM ")
        assert app.snapshot.section("fsm")["state"] in state_line(app)
        assert app.snapshot.section("fsm")["state"] in str(
            app.query_one("#dash-fsm", Static).render())
        assert not status["estop"]["latched"]
        await pilot.press("f6")  # the camera's frame comes over Zenoh too
        camera = app.query_one(CameraPane)
        await until(pilot, lambda: camera.aspect is not None, "a camera frame", timeout_s=30)
        assert camera.aspect == pytest.approx(640 / 360, rel=0.02)

        await pilot.press("f4", "ctrl+e")  # from a pane with a table focused, as an operator
        await until(pilot, lambda: _latched(cells.a), "cell a e-stopped", timeout_s=30)
        banner = app.query_one("#estop-banner", Static)
        await until(pilot, lambda: banner.display, "the e-stop banner", timeout_s=30)
        assert "E-STOPPED by console" in str(banner.render())
        assert not await _latched(cells.b)

        await pilot.press("ctrl+r", "ctrl+r")  # the reset, over Zenoh too
        await until(pilot, lambda: not banner.display, "the banner gone", timeout_s=30)
        assert not await _latched(cells.a)


async def test_the_cell_list_shows_both_cells_and_opens_the_chosen_ones_panes(cells) -> None:
    app = console(cells)
    tabs = lambda: app.query_one(TabbedContent)  # noqa: E731
    async with app.run_test(size=SIZE) as pilot:
        assert tabs().active == "cells" and app.client is None
        assert state_line(app).startswith("no cell open")
        rows = await until(pilot, lambda: _both_reported(app), "both cells listed",
                           timeout_s=30)
        for name, daemon in (("a", cells.a), ("b", cells.b)):
            cell, up, robot, fsm, *_ = rows[name]
            status = await ask(daemon, "status")
            assert (cell, up, robot) == (name, "up", status["robot"]["profile"])
            assert fsm == status["fsm"]["state"]

        await choose_row(pilot, app.query_one("#cells-table", DataTable), "b")
        await pilot.press("enter")
        await until(pilot, lambda: app.online and app.snapshot.status, "cell b's panes",
                    timeout_s=60)
        assert tabs().active == "dashboard" and app.client is not None
        assert app.client.cell == "b" and app.sub_title.endswith("--cell b")
        assert state_line(app).startswith("cell b   FSM ")
        status = await ask(cells.b, "status")
        assert app.snapshot.section("fsm")["state"] == status["fsm"]["state"]
        files = [Path(p["file"]) for p in app.snapshot.profiles.values() if p.get("file")]
        assert files and all(f.is_relative_to(cells.b.state_dir) for f in files)  # b's, not a's

        await pilot.press("f7")  # back to the list: the open cell marked, its e-stop one key
        assert tabs().active == "cells"
        await pilot.press("ctrl+e")
        await until(pilot, lambda: _latched(cells.b), "cell b e-stopped", timeout_s=30)
        assert not await _latched(cells.a)
        assert (await ask(cells.b, "resume", source="test"))["resumed"]


async def test_a_cell_gone_is_shown_so_and_the_console_is_back_once_it_is(cells) -> None:
    app = console(cells, "--cell", "b")
    banner = lambda: app.query_one("#banner", Static)  # noqa: E731
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, lambda: app.online, "the console online", timeout_s=60)
        await until(pilot, lambda: cell_rows(app).get("b", [""])[1:2] == ["up"], "b listed up",
                    timeout_s=30)
        await asyncio.to_thread(cells.b.stop, signal.SIGKILL)
        await until(pilot, lambda: banner().display and not app.online, "the banner",
                    timeout_s=30)
        assert "Daemon unreachable at --zenoh" in str(banner().render())
        assert "STALE" in state_line(app)
        await until(pilot, lambda: cell_rows(app)["b"][1] == "down", "b listed down",
                    timeout_s=LIVELINESS_TIMEOUT_S + 10)
        cells.b = await asyncio.to_thread(cells.start_b)
        await until(pilot, lambda: app.online and not banner().display, "the reconnection",
                    timeout_s=60)
        await until(pilot, lambda: cell_rows(app)["b"][1] == "up", "b listed up again",
                    timeout_s=30)


async def _latched(daemon: DaemonProcess) -> bool:
    return bool((await ask(daemon, "status"))["estop"]["latched"])


def _both_reported(app: ConsoleApp) -> dict[str, list[str]] | None:
    """The list's rows once a and b are up and their status has come (an FSM state)."""
    rows = cell_rows(app)
    done = {"a", "b"} <= set(rows) and all(rows[c][1] == "up" and rows[c][3] != "-"
                                           for c in "ab")
    return rows if done else None
