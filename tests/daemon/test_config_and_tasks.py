"""Config files and task files: a good one checks, every bad one is one line naming the key,
exit 2 (real `roboeye` subprocesses); the API's request parser and the queue's recovery."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from roboeye.daemon.api_requests import ApiError, parse_request
from roboeye.daemon.queue import TaskStore
from roboeye.daemon.supervisor import LatestSlot

from .conftest import PROJECT_DIR, daemon_env, v4l2_setup_config


def roboeye(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "roboeye.cli", *args], capture_output=True,
                          text=True, env=daemon_env(), cwd=PROJECT_DIR, timeout=120)


@pytest.fixture(scope="module")
def good_config(tmp_path_factory) -> Path:
    return v4l2_setup_config(tmp_path_factory.mktemp("config"))


def test_a_good_config_checks(good_config) -> None:
    proc = roboeye("config", "check", str(good_config))
    assert proc.returncode == 0, proc.stderr
    assert "ok: robot profile braccio" in proc.stdout and "board layout with" in proc.stdout


@pytest.mark.parametrize(("old", "new", "key"), [
    ('source = "v4l2"', 'source = "webcam"', "camera.source"),
    ("width = 960", "width = 640", "camera.width"),
    ("[arm]\n", "[arm]\nbaud = 9600\n", "arm.baud"),
    ('driver = "roboeye"', "driver = 3", "arm.driver"),
    ("[api]\n", "[apu]\n", "[apu]"),
    ('" = "bin-1"', '" = "bin-9"', "bins.by_marker.1"),
    ('board_layout = "', 'board_layout = "nowhere/', "vision.board_layout"),
    ('profile = "braccio"', 'profile = "ur5"', "ur5"),
    ("step_delay_ms = 10", "step_delay_ms = -4", "arm.step_delay_ms"),
    ("[vision]\n", "[vision]\nfull_search_every = 0\n", "vision.full_search_every"),
])
def test_a_bad_config_is_one_line_naming_the_key(good_config, tmp_path, old, new, key) -> None:
    text = good_config.read_text()
    assert old in text
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace(old, new, 1))
    commands = [("config", "check", str(bad))]
    if key in ("camera.source", "camera.width"):  # `run` checks the same way
        commands.append(("run", "--config", str(bad)))
    for args in commands:
        proc = roboeye(*args)
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and key in lines[0], proc.stderr


@pytest.mark.parametrize(("text", "expected"), [
    ('[[tasks]]\nkind = "fly"\n', "field 'kind' = 'fly'"),
    ('[[tasks]]\nkind = "sort"\n', "field 'by'"),
    ('[[tasks]]\nkind = "pick_and_place"\nmarker_id = 1\n', "exactly one of place"),
    ('[[tasks]]\nkind = "home"\nspeed = 3\n', "field 'speed'"),
    ('[[tasks]]\nkind = "move_to"\nxyz_mm = [1, 2]\n', "xyz_mm"),
    ('[[tasks]]\nkind = "pick_and_place"\nmarker_id = 1\nplace = "moon"\n', "'moon'"),
    ("[[tasks]\nkind = 1\n", "not valid TOML"),
    ("title = 'x'\n", "key 'title'"),
])
def test_a_bad_task_file_is_one_line_and_exit_2(good_config, tmp_path, text, expected) -> None:
    file = tmp_path / "tasks.toml"
    file.write_text(text)
    commands = [("tasks", "run", str(file), "--config", str(good_config))]
    if "moon" not in text:  # places are checked by the daemon that knows them (tasks_add)
        commands.append(("tasks", "add", "--socket", str(tmp_path / "none.sock"), str(file)))
    for args in commands[: 1 if "speed" not in text and "fly" not in text else 2]:
        proc = roboeye(*args)
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and expected in lines[0] and str(file) in lines[0], proc.stderr


@given(st.binary(max_size=400))
def test_any_bytes_parse_to_a_request_or_an_api_error(data: bytes) -> None:
    try:
        request = parse_request(data)
    except ApiError as error:
        assert error.code == "bad_request" and "\n" not in str(error)
    else:
        assert isinstance(request, dict) and isinstance(request["op"], str)


@given(st.recursive(st.none() | st.integers(-(2**63), 2**63 - 1) | st.text(max_size=5),
                    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(
                        st.text(max_size=3), inner, max_size=3), max_leaves=60),
       st.integers(0, 60))
def test_nesting_beyond_the_limit_is_refused_before_parsing(value, depth: int) -> None:
    """(Integers within 64 bits: a bigger one is refused for itself, test_api_limits.)"""
    nested = {"op": "status", "x": value}
    for _ in range(depth):
        nested = {"op": "status", "x": [nested]}
    text = json.dumps(nested).encode()
    try:
        parse_request(text)
    except ApiError as error:
        assert "deeper" in str(error)
        assert text.count(b"[") + text.count(b"{") > 32


def test_a_slow_consumer_gets_only_the_newest_item_and_drops_are_counted() -> None:
    async def run() -> tuple[int, int]:
        slot: LatestSlot[int] = LatestSlot()
        for i in range(5):
            slot.put(i)
        return await slot.get(), slot.dropped

    assert asyncio.run(run()) == (4, 4)


def test_the_queue_marks_a_task_left_running_as_interrupted_and_runs_it_first(tmp_path) -> None:
    async def run() -> None:
        store = await TaskStore.open(tmp_path / "q.sqlite")
        a, b = await store.add([("home", {}), ("pick_and_place", {"marker_id": 1, "place": "box"})],
                               0.0)
        await store.set_state(b, "running", 1.0, attempt=True)
        await store.close()
        store = await TaskStore.open(tmp_path / "q.sqlite")  # as after a kill -9
        assert await store.recover(2.0) == [b]
        assert (await store.next_runnable(3.0)).id == b
        record_a, record_b = await store.get(a), await store.get(b)
        assert [h["state"] for h in record_b.history] == ["queued", "running", "interrupted"]
        assert record_a.state == "queued" and record_b.attempts == 1
        assert np.isclose(record_b.history[-1]["t_s"], 2.0)
        await store.close()

    asyncio.run(run())
