"""`roboeye arm`'s signal handling with drivers whose firmware has no e-stop, or whose e-stop
hangs: the interrupted command still gets its JSON line and the exit status says which
signal (the roboeye firmware's real e-stop is tested in tests/cli_fuzz/test_fuzz_subprocess)."""

from __future__ import annotations

import asyncio
import io
import json
import os
import signal

import pytest

from roboeye.control import cli
from roboeye.control.driver import ArmState
from roboeye.control.errors import NotSupported


class SlowDriver:
    """Moves for a minute; its e-stop is missing (`NotSupported`) or never answers."""

    def __init__(self, estop: str) -> None:
        self.estop_kind = estop
        self.calls: list[str] = []

    async def connect(self) -> ArmState:
        self.calls.append("connect")
        return ArmState("READY", (0, 0, 0, 0, 0, 65))

    async def status(self) -> ArmState:
        return ArmState("READY", (0, 0, 0, 0, 0, 65))

    async def execute_keypoints(self, points, delta_t_ms: int) -> ArmState:
        self.calls.append("move")
        await asyncio.sleep(60)
        raise AssertionError("not interrupted")

    async def estop(self) -> ArmState:
        self.calls.append("estop")
        if self.estop_kind == "missing":
            raise NotSupported("this firmware has no e-stop")
        await asyncio.sleep(60)
        raise AssertionError("not timed out")

    async def close(self) -> None:
        self.calls.append("close")


@pytest.mark.parametrize(("signum", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
@pytest.mark.parametrize(("estop", "said"), [
    ("missing", "no further commands sent (this firmware has no e-stop)"),
    ("hangs", "e-stop failed (timed out)"),
])
def test_a_signal_mid_move_answers_the_command(monkeypatch, capsys, signum: int, status: int,
                                               estop: str, said: str) -> None:
    monkeypatch.setattr(cli, "STOP_TIMEOUT_S", 0.2)
    driver = SlowDriver(estop)
    commands = [cli.parse_command(text) for text in ("move:1,2,3,4,5,6", "status")]
    out = io.StringIO()

    async def run() -> int:
        asyncio.get_running_loop().call_later(0.2, os.kill, os.getpid(), signum)
        return await cli.run_commands(driver, commands, 20, out)

    assert asyncio.run(asyncio.wait_for(run(), 10)) == status
    moved, rest = (json.loads(line) for line in out.getvalue().splitlines())
    name = signal.Signals(signum).name
    assert moved["command"] == "move:1,2,3,4,5,6" and moved["ok"] is False
    assert moved["error"] == f"interrupted by {name}: {said}"
    assert rest["error"] == f"not run: interrupted by {name}: {said}"
    assert driver.calls == ["connect", "move", "estop", "close"]
    assert capsys.readouterr().err == f"roboeye arm: interrupted by {name}: {said}\n"
