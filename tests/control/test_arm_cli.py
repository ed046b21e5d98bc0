"""`roboeye arm` against `roboeye sim-firmware` (all three firmwares) over real ptys."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Iterator

import pytest

from roboeye.cli import main

from .conftest import PROJECT_DIR


def serve(*options: str) -> tuple[subprocess.Popen, str]:
    command = [sys.executable, "-m", "roboeye.cli", "sim-firmware", *options]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, text=True, cwd=PROJECT_DIR)
    assert process.stdout is not None
    return process, process.stdout.readline().strip()


@pytest.fixture(scope="module")
def port() -> Iterator[str]:
    process, path = serve("--soft-start-s", "0.1")
    yield path
    process.terminate()
    process.wait(5)


def arm(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, list[dict], str]:
    status = main(["arm", *args])
    captured = capsys.readouterr()
    return status, [json.loads(line) for line in captured.out.splitlines()], captured.err


def test_commands_run_in_order_one_json_line_each(port: str, capsys) -> None:
    status, lines, _ = arm(
        capsys, "--port", port, "--profile", "braccio", "status", "initialize",
        "move:100,80,100,90,90,40", "pointwise:100,80,100,90,90,41;101,80,100,90,90,42",
        "home", "wait:0.1", "estop", "release",
    )
    assert status == 0
    assert [line["command"] for line in lines][:3] == [
        "status", "initialize", "move:100,80,100,90,90,40"
    ]
    keys = {"command", "ok", "state", "servo_deg", "error", "firmware_error"}
    assert all(set(line) == keys for line in lines)
    assert all(line["ok"] and line["error"] is None for line in lines)
    assert [line["state"] for line in lines] == [
        "NOP", "READY", "READY", "READY", "READY", "READY", "ERROR_STATE", "NOP"
    ]
    assert lines[2]["servo_deg"] == [100, 80, 100, 90, 90, 40]
    assert lines[3]["servo_deg"] == [101, 80, 100, 90, 90, 42]
    assert lines[4]["servo_deg"] == [90, 90, 90, 90, 90, 73]


def test_a_failed_command_stops_the_rest_and_exits_2(port: str, capsys) -> None:
    status, lines, _ = arm(capsys, "--port", port, "move:90,90,90,90,90,40", "status")
    assert status == 2
    assert lines[0]["ok"] is False
    assert "BAD_STATE" in lines[0]["error"] and lines[0]["state"] == "NOP"
    assert lines[1] == {"command": "status", "ok": False, "state": None, "servo_deg": None,
                        "error": "not run: an earlier command failed", "firmware_error": None}


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["jump"], "unknown arm command 'jump'"),
        (["move:1,2,3"], "expected 6 servo degrees"),
        (["pointwise:1,2,3,4,5,6;x"], "point 2"),
        (["wait:-1"], "wait:SECONDS"),
        (["--profile", "braccio", "move:90,5,90,90,90,40"],
         "joint 2 at 5 deg is outside profile braccio servo limits 15..165"),
        (["--port", "loop://", "status"], "loop:// does not work"),
        (["--port", "bogus://x", "status"], "expected a device or pty path"),
    ],
)
def test_bad_commands_are_refused_before_connecting(capsys, args, message: str) -> None:
    status, lines, err = arm(capsys, "--port", "/nonexistent/tty", *args)
    assert status == 2
    assert lines == []
    assert message in err and err.count("\n") == 1


def test_an_absent_port_fails_every_command(capsys) -> None:
    status, lines, _ = arm(
        capsys, "--port", "/nonexistent/tty", "--connect-timeout-s", "0.2", "status", "home"
    )
    assert status == 2
    assert [line["ok"] for line in lines] == [False, False]
    assert "cannot connect" in lines[0]["error"] and "/nonexistent/tty" in lines[0]["error"]


def test_visarm_driver_from_the_command_line(capsys) -> None:
    process, path = serve("--firmware", "visarm", "--boot-s", "0.05")
    try:
        status, lines, _ = arm(
            capsys, "--port", path, "--driver", "visarm", "--profile", "visarm",
            "--reset-wait-s", "2", "status", "move:2,-3,4,0,0,68", "home", "estop",
        )
    finally:
        process.terminate()
        process.wait(5)
    assert status == 2
    assert lines[0]["servo_deg"] == [0, 0, 0, 0, 0, 0]  # booted centred, gripper included
    assert lines[1]["servo_deg"] == [2, -3, 4, 0, 0, 68]
    assert lines[2]["servo_deg"] == [0, 0, 0, 0, 0, 65]
    assert lines[3]["ok"] is False and "no e-stop" in lines[3]["error"]


@pytest.mark.parametrize(
    ("move", "joint", "value"),
    [("move:91,0,0,0,0,70", 1, "91"), ("move:0,0,0,0,-12345678901,70", 5, "-12345678901"),
     ("move:0,0,0,0,0,91", 6, "91")],
)
def test_visarm_moves_the_firmware_would_clamp_are_refused_unsent(capsys, move, joint,
                                                                 value) -> None:
    process, path = serve("--firmware", "visarm", "--boot-s", "0.05")
    try:
        status, lines, _ = arm(
            capsys, "--port", path, "--driver", "visarm", "--reset-wait-s", "2", move,
        )
        again, after, _ = arm(capsys, "--port", path, "--driver", "visarm",
                              "--reset-wait-s", "2", "status")
    finally:
        process.terminate()
        process.wait(5)
    assert status == 2 and lines[0]["ok"] is False
    assert f"joint {joint} at {value} deg is outside -90..90" in lines[0]["error"]
    assert again == 0 and after[0]["servo_deg"] == [0, 0, 0, 0, 0, 0]  # nothing moved


def test_legacy_driver_from_the_command_line(capsys) -> None:
    process, path = serve("--firmware", "roboeye-legacy", "--soft-start-s", "0.1",
                          "--boot-s", "0.2")
    try:
        status, lines, _ = arm(
            capsys, "--port", path, "--driver", "roboeye-legacy", "--reset-wait-s", "1.5",
            "status", "initialize", "move:100,80,100,90,90,40",
            "pointwise:100,81,100,90,90,40;100,82,100,90,90,41", "home", "release",
        )
    finally:
        process.terminate()
        process.wait(5)
    assert status == 0, lines
    assert [line["state"] for line in lines] == ["NOP", "READY", "READY", "READY", "READY",
                                                 "NOP"]
    assert lines[2]["servo_deg"] == [100, 80, 100, 90, 90, 40]
    assert lines[3]["servo_deg"] == [100, 82, 100, 90, 90, 41]
    assert lines[4]["servo_deg"] == [87, 81, 99, 95, 90, 0]  # the firmware's own home
    assert lines[5]["servo_deg"] is None  # released: no servo holds a position


def test_legacy_driver_on_a_board_that_does_not_reboot(capsys) -> None:
    """Two `roboeye arm` sessions on one board with its auto-reset disabled: the first finds
    it in NOP or some state it cannot tell from NOP, the second finds it READY."""
    process, path = serve("--firmware", "roboeye-legacy", "--soft-start-s", "0.1",
                          "--boot-s", "0.1", "--no-auto-reset")
    options = ("--port", path, "--driver", "roboeye-legacy", "--reset-wait-s", "0.5",
               "--time-scale", "0.1")
    try:
        time.sleep(1.5)  # booted before any host opened the port: its boot bytes are gone
        first, lines, _ = arm(capsys, *options, "status", "initialize", "move:100,80,100,90,90,40")
        second, again, _ = arm(capsys, *options, "status", "move:101,80,100,90,90,41", "home",
                               "release")
    finally:
        process.terminate()
        process.wait(5)
    assert first == 0 and second == 0, (lines, again)
    assert [line["state"] for line in lines] == ["UNKNOWN", "READY", "READY"]
    assert "NOP, ERROR_STATE or END" in lines[0]["firmware_error"]
    assert [line["state"] for line in again] == ["READY", "READY", "READY", "NOP"]
    assert again[0]["servo_deg"] is None  # READY, where it was left: not reported
    assert again[2]["servo_deg"] == [87, 81, 99, 95, 90, 0]
