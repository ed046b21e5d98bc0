"""One scenario with the real firmware in simavr: `roboeye tasks run --sim --port PTY` drives
the Braccio ELF through the daemon (home, a move to a named place, teach and replay)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from ..control.conftest import FIRMWARE_ELF, start_backend
from .conftest import PROJECT_DIR, daemon_env

TASKS = """
[[tasks]]
kind = "home"
[[tasks]]
kind = "move_to"
place = "box"
[[tasks]]
kind = "teach"
name = "over-the-box"
[[tasks]]
kind = "home"
[[tasks]]
kind = "replay"
name = "over-the-box"
"""


@pytest.mark.firmware
def test_the_daemon_drives_the_real_firmware_in_simavr(tmp_path) -> None:
    if not FIRMWARE_ELF.exists():
        pytest.skip(f"{FIRMWARE_ELF} not built: run `make -C firmware` first")
    simavr = start_backend("simavr", tmp_path)
    task_file = tmp_path / "tasks.toml"
    task_file.write_text(TASKS)
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "roboeye.cli", "tasks", "run", str(task_file), "--sim",
             "--port", simavr.path, "--time-scale", "3", "--objects", "1", "--blocks", "0",
             "--resolution", "1280x720"],
            capture_output=True, text=True, env=daemon_env(), cwd=PROJECT_DIR, timeout=900)
    finally:
        simavr.stop()
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = [line for line in proc.stdout.splitlines() if line.startswith("task ")]
    assert lines == ["task 1 home: done", "task 2 move_to: done", "task 3 teach: done",
                     "task 4 home: done", "task 5 replay: done"]
    assert f'"port": "{simavr.path}"' in proc.stderr
