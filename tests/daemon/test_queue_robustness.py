"""The task queue against poison: numbers that JSON or TOML turn into infinity or NaN, out of
range or oversized fields, rows written by hand or by an older version, a task that crashes
the runner, another process holding the database's lock, a full disk and a damaged file.

Most tests use TaskStore (or check_task) directly; a real daemon process only where the
behaviour is the daemon's (the API's answers and the runner under a lock, `roboeye run` on a
damaged file)."""

from __future__ import annotations

import asyncio
import json
import math
import os
import sqlite3
import subprocess
import sys
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from roboeye.daemon.events import EventBus
from roboeye.daemon.queue import FINAL, LOCK_TIMEOUT_S, QueueDamaged, QueueError, TaskStore
from roboeye.daemon.runner import TaskRunner
from roboeye.daemon.supervisor import Daemon, Health
from roboeye.daemon.tasks import (
    KINDS,
    MARKER_IDS,
    NAME_CHARS,
    XYZ_MM_LIMIT,
    TaskError,
    check_task,
    load_task_file,
)

from .conftest import PROJECT_DIR, SMALL, daemon_env, start_daemon, wait_until

# ---------------------------------------------------------------------------- poison values
#: Numbers no task may carry: JSON's 1e400 (infinity), NaN, beyond the bounds, not numbers.
NOT_FINITE = [math.inf, -math.inf, math.nan, json.loads("1e400"), -json.loads("1e400")]
BAD_COORDINATES = [*NOT_FINITE, XYZ_MM_LIMIT + 0.5, -1e6, 10**400, True, "1", None]
BAD_MARKER_IDS = [*NOT_FINITE, MARKER_IDS[0] - 1, MARKER_IDS[1] + 1, 10**400, 1.0, True, "1"]
BAD_NAMES = ["", "x" * (NAME_CHARS + 1), "a\nb", "tab\there", "\x00", 5, None, ["box"]]


def _refused(task: dict[str, Any], *words: str) -> str:
    with pytest.raises(TaskError) as error:
        check_task(task, "field 'tasks': tasks[0]")
    message = str(error.value)
    assert all(w in message for w in ("tasks[0]", *words)), message
    return message


@pytest.mark.parametrize("index", range(3))
@pytest.mark.parametrize("value", BAD_COORDINATES, ids=repr)
@pytest.mark.parametrize("kind", ["move_to", "pick_and_place"])
def test_a_coordinate_that_is_not_a_finite_bounded_number_is_refused(kind, value, index) -> None:
    xyz = [0.0, 100.0, 20.0]
    xyz[index] = value
    task = {"kind": kind, "xyz_mm": xyz, **({"marker_id": 1} if kind == "pick_and_place" else {})}
    _refused(task, f"field 'xyz_mm[{index}]'")


@given(st.floats(allow_nan=True, allow_infinity=True))
@settings(max_examples=300, deadline=None)
def test_a_coordinate_passes_exactly_when_finite_and_within_the_limit(value: float) -> None:
    task = {"kind": "move_to", "xyz_mm": [value, 0, 0]}
    if math.isfinite(value) and abs(value) <= XYZ_MM_LIMIT:
        assert check_task(task, "api") == task
    else:
        _refused(task, "field 'xyz_mm[0]'", "-2000..2000")


@pytest.mark.parametrize("value", BAD_MARKER_IDS, ids=repr)
@pytest.mark.parametrize(("kind", "key", "rest"), [
    ("move_to", "marker_id", {}),
    ("pick_and_place", "marker_id", {"place": "box"}),
    ("pick_and_place", "to_marker_id", {"colour": "red"}),
    ("calibrate", "marker_id", {}),
])
def test_a_marker_id_outside_the_dictionaries_is_refused(kind, key, rest, value) -> None:
    _refused({"kind": kind, key: value, **rest}, f"field '{key}'", "0..4095")


@pytest.mark.parametrize("value", BAD_NAMES, ids=repr)
@pytest.mark.parametrize(("kind", "key", "rest"), [
    ("move_to", "place", {}),
    ("pick_and_place", "colour", {"place": "box"}),
    ("pick_and_place", "block_class", {"place": "box"}),
    ("pick_and_place", "place", {"marker_id": 1}),
    ("teach", "name", {}),
    ("replay", "name", {}),
    ("stack", "place", {}),
])
def test_a_name_that_is_not_a_short_printable_string_is_refused(kind, key, rest, value) -> None:
    _refused({"kind": kind, key: value, **rest}, f"field '{key}'")


@pytest.mark.parametrize("colours", [
    *[["red", bad] for bad in BAD_NAMES], ["red"] * 33, "red", [math.nan]], ids=repr)
def test_a_stacks_colours_are_a_short_list_of_names(colours) -> None:
    _refused({"kind": "stack", "place": "box", "colours": colours}, "field 'colours")


@pytest.mark.parametrize("value", [*NOT_FINITE, 10**400, 4.0, 201, 0], ids=repr)
@pytest.mark.parametrize("key", ["poses", "marker_length_mm"])
def test_a_calibrate_number_that_is_not_finite_or_out_of_range_is_refused(key, value) -> None:
    _refused({"kind": "calibrate", key: value}, f"field '{key}'")


def test_every_good_field_at_its_bounds_passes() -> None:
    name = "n" * NAME_CHARS
    for task in ({"kind": "move_to", "xyz_mm": [-XYZ_MM_LIMIT, XYZ_MM_LIMIT, 0]},
                 {"kind": "pick_and_place", "marker_id": MARKER_IDS[1], "to_marker_id": 0},
                 {"kind": "pick_and_place", "colour": name, "place": name},
                 {"kind": "stack", "place": "box", "colours": ["red"] * 32},
                 {"kind": "teach", "name": "pose éà 1"}):
        assert check_task(task, "api") == task


@pytest.mark.parametrize(("line", "field"), [
    ("xyz_mm = [inf, 0, 0]", "xyz_mm[0]"), ("xyz_mm = [0, nan, 0]", "xyz_mm[1]"),
    ("xyz_mm = [0, 0, -inf]", "xyz_mm[2]"), ("xyz_mm = [0, 0, 1e400]", "xyz_mm[2]"),
    ("xyz_mm = [0, 0, 2001]", "xyz_mm[2]"), ("marker_id = 99999", "marker_id"),
    (f"place = \"{'p' * 101}\"", "place"),
])
def test_a_task_file_goes_through_the_same_check(tmp_path, line, field) -> None:
    file = tmp_path / "tasks.toml"
    file.write_text(f'[[tasks]]\nkind = "move_to"\n{line}\n')
    with pytest.raises(TaskError) as error:  # the TOML reader refuses inf and nan itself
        load_task_file(file)
    assert all(w in str(error.value) for w in (str(file), "tasks[0]", field)), error.value


def test_roboeye_tasks_add_refuses_a_far_coordinate_before_connecting(tmp_path) -> None:
    file = tmp_path / "tasks.toml"
    file.write_text('[[tasks]]\nkind = "move_to"\nxyz_mm = [0, 2500, 0]\n')
    proc = subprocess.run(
        [sys.executable, "-m", "roboeye.cli", "tasks", "add", "--socket",
         str(tmp_path / "none.sock"), str(file)],
        capture_output=True, text=True, env=daemon_env(), cwd=PROJECT_DIR, timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "field 'xyz_mm[1]' = 2500" in lines[0] and str(file) in lines[0]


# ---------------------------------------------------------------------------- the queue's rows
def _run(body: Callable[[], Awaitable[Any]]) -> Any:
    return asyncio.run(asyncio.wait_for(body(), 60))


def _new_queue(path: Path) -> None:
    async def body() -> None:
        store = await TaskStore.open(path)
        await store.close()

    _run(body)


def _write_rows(path: Path, rows: list[tuple[str, str, str, str | None, str]]) -> None:
    """(kind, params, state, result, history) rows, written as another program would."""
    db = sqlite3.connect(path)
    with db:
        db.executemany("INSERT INTO tasks (kind, params, state, result, history) "
                       "VALUES (?, ?, ?, ?, ?)", rows)
    db.close()


GOOD_HISTORY = '[{"t_s": 0.0, "state": "queued"}]'
#: Rows no version of the daemon should run: (kind, params, state, result, history), and a
#: word the reason must hold.
BAD_ROWS = {
    "params not JSON": (("home", "{not json", "queued", None, GOOD_HISTORY), "params"),
    "params not an object": (("home", "[1, 2]", "queued", None, GOOD_HISTORY), "params"),
    "history not JSON": (("home", "{}", "queued", None, "[{"), "history"),
    "result not JSON": (("home", "{}", "interrupted", "{]", GOOD_HISTORY), "result"),
    "state unknown": (("home", "{}", "paused", None, GOOD_HISTORY), "'paused'"),
    "kind unknown": (("fly", "{}", "queued", None, GOOD_HISTORY), "'fly'"),
    "NaN in xyz_mm": (("move_to", '{"xyz_mm": [NaN, 0, 0]}', "queued", None, GOOD_HISTORY),
                      "NaN"),
    "1e999 in xyz_mm": (("move_to", '{"xyz_mm": [0, 1e999, 0]}', "queued", None,
                         GOOD_HISTORY), "1e999"),
    "Infinity in xyz_mm": (("move_to", '{"xyz_mm": [0, 0, -Infinity]}', "interrupted", None,
                            GOOD_HISTORY), "Infinity"),
    "xyz_mm out of bounds": (("move_to", '{"xyz_mm": [0, 0, 5000]}', "queued", None,
                              GOOD_HISTORY), "xyz_mm[2]"),
    "marker id out of range": (("move_to", '{"marker_id": 70000}', "queued", None,
                                GOOD_HISTORY), "marker_id"),
    "field unknown": (("home", '{"speed": 3}', "queued", None, GOOD_HISTORY), "speed"),
}


@pytest.mark.parametrize("name", list(BAD_ROWS))
def test_a_bad_row_is_failed_with_its_reason_and_the_rest_is_served(tmp_path, name) -> None:
    path = tmp_path / "q.sqlite"
    _new_queue(path)
    bad, word = BAD_ROWS[name]
    good = ("move_to", '{"xyz_mm": [0, 150, 30]}', "queued", None, GOOD_HISTORY)
    _write_rows(path, [good, bad, good])

    async def body() -> None:
        store = await TaskStore.open(path)
        listed = [r.to_json() for r in await store.list()]
        json.dumps(listed, allow_nan=False)  # what the API sends
        assert [t["id"] for t in listed] == [1, 2, 3]
        assert "error" in listed[1] and word in listed[1]["error"], listed[1]
        await store.recover(1.0)
        served = []
        while (record := await store.next_runnable(2.0)) is not None:
            served.append(record.id)
            await store.set_state(record.id, "done", 3.0)
        assert served == [1, 3]
        failed = await store.get(2)
        assert failed is not None and failed.state == "failed", failed
        assert "unusable" in failed.result["reason"] and word in failed.result["reason"]
        assert failed.history[-1]["state"] == "failed"
        await store.close()

    _run(body)


def test_results_with_nan_are_stored_as_json_and_read_back(tmp_path) -> None:
    async def body() -> None:
        store = await TaskStore.open(tmp_path / "q.sqlite")
        [task_id] = await store.add([("home", {})], 0.0)
        await store.set_state(task_id, "done", 1.0, result={"rms_px": math.nan,
                                                            "per_pose": [1.0, math.inf]})
        record = await store.get(task_id)
        assert record is not None and record.problem is None
        assert record.result == {"rms_px": None, "per_pose": [1.0, None]}
        await store.close()

    _run(body)


@pytest.mark.parametrize("task_id", [0, -1, 2**63 - 1, 2**63, -(2**63) - 1, 10**30])
def test_a_task_id_that_is_no_task_is_none_whatever_its_size(tmp_path, task_id) -> None:
    async def body() -> None:
        store = await TaskStore.open(tmp_path / "q.sqlite")
        await store.add([("home", {})], 0.0)
        assert await store.get(task_id) is None
        await store.close()

    _run(body)


def test_every_task_kind_has_a_handler() -> None:
    assert all(callable(getattr(TaskRunner, f"_do_{kind}", None)) for kind in KINDS)


# ---------------------------------------------------------------------------- a poison task
class _StubArm:
    async def stop_if_moving(self) -> None:
        pass


class _CrashingRunner:
    """Runs the queue like the TaskRunner; a task with marker 13 crashes it (as a NaN
    reaching the planner did), every other one is done."""

    def __init__(self, daemon: Daemon) -> None:
        self.d = daemon
        self.current = None
        self.ran: list[int] = []

    async def run(self) -> None:
        while (record := await self.d.store.next_runnable(self.d.now())) is not None:
            self.current = await self.d.store.set_state(record.id, "running", self.d.now(),
                                                        attempt=True)
            self.ran.append(record.id)
            if record.params.get("marker_id") == 13:
                raise FloatingPointError("planner: the target is NaN")
            await self.d.store.set_state(record.id, "done", self.d.now())
            self.current = None
        await asyncio.sleep(3600)


def _bare_daemon(store: TaskStore) -> Daemon:
    """A Daemon with just what `_supervise` uses."""
    daemon = Daemon.__new__(Daemon)
    daemon.health, daemon.bus, daemon.arm = Health(), EventBus(), _StubArm()
    daemon.store = store
    daemon.runner = _CrashingRunner(daemon)  # type: ignore[assignment]
    return daemon


@pytest.mark.parametrize("crashed_before", [0, 1])
def test_a_task_that_crashes_the_runner_twice_fails_and_the_queue_runs_on(
        tmp_path, crashed_before) -> None:
    async def body() -> None:
        store = await TaskStore.open(tmp_path / "q.sqlite")
        ids = await store.add([("home", {}), ("move_to", {"marker_id": 13}), ("home", {})], 0.0)
        for _ in range(crashed_before):  # a crash in an earlier run of the daemon
            await store.set_state(ids[1], "running", 0.1, attempt=True)
            await store.set_state(ids[1], "interrupted", 0.2, "runner crashed: X: y")
        daemon = _bare_daemon(store)
        supervisor = asyncio.create_task(daemon._supervise("runner", daemon.runner.run))

        async def all_final() -> list:
            while True:
                records = [await store.get(i) for i in ids]
                if all(r.state in FINAL for r in records):
                    return records
                await asyncio.sleep(0.05)

        try:
            records = await asyncio.wait_for(all_final(), 20)
        finally:
            supervisor.cancel()
        assert [r.state for r in records] == ["done", "failed", "done"]
        reason = records[1].result["reason"]
        assert reason.startswith("the runner crashed twice on this task: FloatingPointError")
        assert "NaN" in reason and records[1].attempts == 2
        assert daemon.runner.ran.count(ids[1]) == 2 - crashed_before
        await store.close()

    _run(body)


# ---------------------------------------------------------------------------- the lock
LOCKER = """
import sqlite3, sys, time
db = sqlite3.connect(sys.argv[1], isolation_level=None, timeout=10)
if sys.argv[3] == "readers-too":
    db.execute("PRAGMA locking_mode=EXCLUSIVE")
db.execute("BEGIN EXCLUSIVE")
print("locked", flush=True)
time.sleep(float(sys.argv[2]))
db.execute("COMMIT")
"""


def _hold_lock(path: Path, seconds: float, mode: str = "writers") -> subprocess.Popen:
    """Another process holding the database's exclusive lock for `seconds` (as the sqlite3
    shell would with BEGIN EXCLUSIVE), once this returns."""
    proc = subprocess.Popen([sys.executable, "-c", LOCKER, str(path), str(seconds), mode],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "locked"
    return proc


async def _timed(work: Awaitable[Any]) -> tuple[float, Any]:
    t0 = time.monotonic()
    try:
        value = await work
    except QueueError as error:
        value = error
    return time.monotonic() - t0, value


def test_a_lock_held_by_another_process_is_a_bounded_wait_and_a_clear_error(tmp_path) -> None:
    path = tmp_path / "q.sqlite"

    async def body() -> None:
        store = await TaskStore.open(path)
        await store.add([("home", {})], 0.0)
        locker = _hold_lock(path, 2 * LOCK_TIMEOUT_S + 2)
        waited, error = await _timed(store.add([("home", {}), ("home", {})], 1.0))
        assert isinstance(error, QueueError) and waited < LOCK_TIMEOUT_S + 1.5
        assert f"the task queue {path} is locked by another process" in str(error)
        waited, error = await _timed(store.set_state(1, "running", 1.0))
        assert isinstance(error, QueueError) and waited < LOCK_TIMEOUT_S + 1.5
        waited, listed = await _timed(store.list())  # WAL: readers are not held up
        assert waited < 1.0 and [r.state for r in listed] == ["queued"]
        locker.wait(30)
        assert await store.add([("home", {})], 2.0) == [2]
        assert (await store.set_state(1, "running", 3.0)).state == "running"
        await store.close()

    _run(body)


def test_opening_a_queue_another_process_holds_locked_is_a_clear_error(tmp_path) -> None:
    path = tmp_path / "q.sqlite"
    _new_queue(path)
    locker = _hold_lock(path, LOCK_TIMEOUT_S + 1.5, "readers-too")
    try:
        waited, error = _run(lambda: _timed(TaskStore.open(path)))
        assert isinstance(error, QueueError) and "locked by another process" in str(error)
        assert waited < LOCK_TIMEOUT_S + 1.5
    finally:
        locker.wait(30)


def test_the_runner_waits_out_a_lock_with_one_fault_and_then_serves_the_queue(tmp_path) -> None:
    path = tmp_path / "q.sqlite"

    async def body() -> None:
        store = await TaskStore.open(path)
        ids = await store.add([("home", {})] * 3, 0.0)
        daemon = _bare_daemon(store)
        faults = daemon.bus.subscribe(["fault"])
        locker = await asyncio.to_thread(_hold_lock, path, 3 * LOCK_TIMEOUT_S)
        supervisor = asyncio.create_task(daemon._supervise("runner", daemon.runner.run))
        try:
            await asyncio.to_thread(locker.wait, 30)
            while [(await store.get(i)).state for i in ids] != ["done"] * 3:
                await asyncio.sleep(0.05)
        finally:
            supervisor.cancel()
        events = [faults.queue.get_nowait()["data"] for _ in range(faults.queue.qsize())]
        assert [e["fault"] for e in events] == ["queue_unavailable"], events
        assert "locked by another process" in events[0]["reason"]
        await store.close()

    _run(body)


def test_the_daemon_answers_and_the_runner_survives_while_the_queue_is_locked(tmp_path) -> None:
    daemon = start_daemon(tmp_path, *SMALL)
    try:
        path = daemon.state_dir / "tasks.sqlite"
        reply = daemon.request("tasks_add", tasks=[{"kind": "home"}] * 3)
        assert reply["ok"], reply
        wait_until(lambda: daemon.request("status")["result"]["task"], 60, "a task to run",
                   poll_s=0.05)
        locker = _hold_lock(path, 12.0)  # longer than two of the old 5 s waits
        t0 = time.monotonic()
        reply = daemon.request("tasks_add", tasks=[{"kind": "home"}])
        assert time.monotonic() - t0 < LOCK_TIMEOUT_S + 3
        assert reply["error"]["code"] == "queue_unavailable", reply
        assert "locked by another process" in reply["error"]["message"]
        for _ in range(5):  # the event loop is not held up by the lock
            t0 = time.monotonic()
            assert daemon.request("status")["ok"] and daemon.request("tasks_list")["ok"]
            assert time.monotonic() - t0 < 1.0
            time.sleep(0.5)
        locker.wait(30)
        assert daemon.request("tasks_add", tasks=[{"kind": "home"}])["ok"]

        def all_final() -> list[dict] | None:
            tasks = daemon.request("tasks_list")["result"]["tasks"]
            return tasks if all(t["state"] in FINAL for t in tasks) else None

        tasks = wait_until(all_final, 120, "the queue to be served after the lock", poll_s=0.5)
        assert [t["state"] for t in tasks] == ["done"] * 4, tasks
        faults = [e for e in daemon.log_lines()
                  if e.get("event") == "task queue unavailable, the runner waits for it"]
        assert len(faults) == 1, faults
    finally:
        assert daemon.stop() == 0, daemon.log.read_text()[-3000:]


# ---------------------------------------------------------------------------- a full disk
async def _add_fifty(store: TaskStore) -> Any:
    name = "p" * NAME_CHARS  # big rows: the batch needs new pages
    return await _timed(store.add([("pick_and_place", {"colour": name, "place": name})] * 50,
                                  1.0))


def _assert_full_and_nothing_stored(error: Any, stored: list) -> None:
    assert isinstance(error, QueueError) and "the disk is full" in str(error), error
    assert error.code == "queue_unavailable" and len(stored) == 3


def test_a_batch_that_fills_the_database_stores_none_of_its_tasks(tmp_path) -> None:
    async def body() -> None:
        store = await TaskStore.open(tmp_path / "q.sqlite")
        await store.add([("home", {})] * 3, 0.0)

        def cap(pages: int | None) -> None:  # the database may not grow past its size now
            db = store._db
            now = db.execute("PRAGMA page_count").fetchone()[0]
            db.execute(f"PRAGMA max_page_count = {pages or now}")

        await store._call(cap, None)
        _, error = await _add_fifty(store)
        _assert_full_and_nothing_stored(error, await store.list())
        await store._call(cap, 10**6)
        _, ids = await _add_fifty(store)
        assert len(ids) == 50 and len(await store.list()) == 53
        await store.close()

    _run(body)


@pytest.fixture
def small_disk(tmp_path) -> Path:
    disk = tmp_path / "disk"
    disk.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(disk)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a small tmpfs here (not root?)")
    yield disk
    subprocess.run(["umount", "-l", str(disk)], check=True)


def test_a_batch_on_a_full_disk_stores_none_of_its_tasks(small_disk) -> None:
    async def body() -> None:
        store = await TaskStore.open(small_disk / "q.sqlite")
        await store.add([("home", {})] * 3, 0.0)
        filler = small_disk / "filler"
        fd = os.open(filler, os.O_WRONLY | os.O_CREAT)
        try:  # every free block of the disk
            with pytest.raises(OSError):
                while True:
                    os.write(fd, b"\0" * 4096)
        finally:
            os.close(fd)
        _, error = await _add_fifty(store)
        _assert_full_and_nothing_stored(error, await store.list())
        filler.unlink()
        _, ids = await _add_fifty(store)
        assert len(ids) == 50 and len(await store.list()) == 53
        await store.close()

    _run(body)


# ---------------------------------------------------------------------------- a damaged file
def _queue_with_tasks(path: Path, count: int = 200) -> bytes:
    async def body() -> None:
        store = await TaskStore.open(path)
        await store.add([("pick_and_place", {"colour": "red" * 30, "place": "box"})] * count, 0)
        await store.close()

    _run(body)
    return path.read_bytes()


def _damage(kind: str, data: bytes) -> bytes:
    page = 4096
    cuts = {"0 bytes": 0, "10 bytes": 10, "99 bytes": 99, "100 bytes": 100, "1000 bytes": 1000,
            "one page": page, "one page and a byte": page + 1, "half": len(data) // 2,
            "all but a page": len(data) - page, "all but a byte": len(data) - 1}
    if kind in cuts:
        return data[:cuts[kind]]
    if kind == "garbage":
        return os.urandom(len(data))
    if kind == "garbage after the header":
        return data[:100] + os.urandom(len(data) - 100)
    assert kind == "garbage in a page"
    return data[:2 * page] + os.urandom(page) + data[3 * page:]


DAMAGE = ["0 bytes", "10 bytes", "99 bytes", "100 bytes", "1000 bytes", "one page",
          "one page and a byte", "half", "all but a page", "all but a byte", "garbage",
          "garbage after the header", "garbage in a page"]


@pytest.mark.parametrize("kind", DAMAGE)
def test_a_damaged_queue_is_refused_at_open_and_left_as_it_is(tmp_path, kind) -> None:
    path = tmp_path / "q.sqlite"
    damaged = _damage(kind, _queue_with_tasks(path))
    path.write_bytes(damaged)
    with pytest.raises(QueueDamaged) as error:
        _run(lambda: TaskStore.open(path))
    message = str(error.value)
    assert f"the task queue {path} is damaged (" in message and f"mv {path} " in message
    assert "\n" not in message and path.read_bytes() == damaged


def test_a_database_of_another_schema_is_refused(tmp_path) -> None:
    path = tmp_path / "q.sqlite"
    db = sqlite3.connect(path)
    db.execute("CREATE TABLE tasks (id INTEGER PRIMARY KEY, what TEXT)")
    db.close()
    with pytest.raises(QueueDamaged, match="no 'tasks' table with the columns id, kind"):
        _run(lambda: TaskStore.open(path))


def test_a_new_queue_is_made_whole_before_it_takes_the_name(tmp_path) -> None:
    path = tmp_path / "state" / "q.sqlite"
    _queue_with_tasks(path, 3)
    assert sorted(p.name for p in path.parent.iterdir()) == ["q.sqlite"]
    assert len(_run(lambda: _list(path))) == 3


async def _list(path: Path) -> list:
    store = await TaskStore.open(path)
    try:
        return await store.list()
    finally:
        await store.close()


def test_roboeye_run_on_a_damaged_queue_exits_2_with_one_line(tmp_path) -> None:
    state = tmp_path / "state"
    state.mkdir()
    path = state / "tasks.sqlite"
    path.write_bytes(b"this is not a database" * 100)
    proc = subprocess.run(
        [sys.executable, "-m", "roboeye.cli", "run", "--sim", *SMALL, "--socket",
         str(tmp_path / "api.sock"), "--state-dir", str(state)],
        capture_output=True, text=True, env=daemon_env(), cwd=PROJECT_DIR, timeout=120)
    assert proc.returncode == 2, proc.stderr[-3000:]
    lines = [line for line in proc.stderr.splitlines() if "Traceback" in line or "damaged" in line]
    assert len(lines) == 1 and f"the task queue {path} is damaged" in lines[0], proc.stderr
    assert path.read_bytes() == b"this is not a database" * 100
