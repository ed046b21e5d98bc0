"""`roboeye run --sim --fast --record X.rrd` as a real process: a pick runs, SIGTERM stops it,
and rerun's own reader finds frames, tracks, joints and task events on the daemon's clock."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from .conftest import SMALL, daemon_env, start_daemon, wait_until

rerun_chunk = pytest.importorskip("rerun.chunk", reason="the rerun extra is not installed")


def _daemon_times_s(batches: list) -> list[float]:
    return [t / 1e9 for batch in batches
            for t in batch.column("daemon").cast("int64").to_pylist()]


def test_a_recorded_pick_reads_back_on_the_daemons_clock(tmp_path: Path) -> None:
    record = tmp_path / "run.rrd"
    daemon = start_daemon(tmp_path, *SMALL, "--fast", "--seed", "5", "--record", str(record))
    try:
        reply = daemon.request("tasks_add", tasks=[
            {"kind": "pick_and_place", "marker_id": 2, "place": "box"}])
        assert reply["ok"], reply
        task_id = reply["result"]["ids"][0]

        def ended() -> dict | None:
            tasks = daemon.request("tasks_list")["result"]["tasks"]
            task = next(t for t in tasks if t["id"] == task_id)
            return task if task["state"] in ("done", "failed") else None

        task = wait_until(ended, 180, "the pick to end")
    finally:
        code = daemon.stop()
    assert code == 0, daemon.log.read_text()[-2000:]

    entities: dict[str, list] = {}
    for chunk in rerun_chunk.RrdReader(record).stream():
        entities.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    joints = [name for name in entities if name.startswith("/arm/joints/")]
    assert {"/camera/image", "/camera/image/markers", "/world/tracks", "/world/arm",
            "/world/paths/planned", "/events"} <= set(entities), sorted(entities)
    assert len(joints) == 5
    for entity in ("/camera/image", "/world/tracks", joints[0], "/events"):
        times = _daemon_times_s(entities[entity])
        assert len(times) >= 2, entity
        assert np.all(np.diff(times) >= 0), (entity, times)
        assert times[-1] > times[0], entity
    texts = [t for batch in entities["/events"]
             for t in batch.column("TextLog:text").to_pylist()]
    task_texts = [t[0] for t in texts if t[0].startswith("task:")]
    assert any(f"id={task_id}" in t and "state=running" in t for t in task_texts), task_texts
    assert any(f"id={task_id}" in t and f"state={task['state']}" in t for t in task_texts)
    labels = [lab for batch in entities["/world/tracks"]
              for row in batch.column("Points3D:labels").to_pylist() if row for lab in row]
    assert "marker:2" in labels


def test_without_rerun_the_flag_is_one_line_and_exit_2(tmp_path: Path) -> None:
    import subprocess

    shadow = tmp_path / "shadow"  # a `rerun` that cannot be imported, first on the path
    shadow.mkdir()
    (shadow / "rerun.py").write_text("raise ImportError('no rerun here')\n")
    env = daemon_env()
    env["PYTHONPATH"] = f"{shadow}:{env['PYTHONPATH']}"
    done = subprocess.run([sys.executable, "-m", "roboeye.cli", "run", "--sim", "--fast",
                           *SMALL, "--socket", str(tmp_path / "s.sock"),
                           "--record", str(tmp_path / "x.rrd")],
                          env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    errors = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(errors) == 1 and "pip install 'roboeye[rerun]'" in errors[0], done.stderr
    assert not (tmp_path / "x.rrd").exists()
