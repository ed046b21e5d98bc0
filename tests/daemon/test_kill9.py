"""kill -9 of a real daemon process during a pick: after the restart every task is kept, the
interrupted one is marked interrupted, re-planned from a fresh look and done."""

from __future__ import annotations

import signal

from .conftest import SMALL, start_daemon, wait_until


def _tasks(daemon) -> list[dict]:
    return daemon.request("tasks_list")["result"]["tasks"]


def test_kill_9_during_a_pick_loses_no_task_and_replans_the_interrupted_one(tmp_path) -> None:
    first = start_daemon(tmp_path, *SMALL)
    try:
        reply = first.request("tasks_add", tasks=[
            {"kind": "pick_and_place", "marker_id": 1, "place": "box"},
            {"kind": "pick_and_place", "marker_id": 2, "place": "box"},
            {"kind": "home"}])
        assert reply["ok"], reply
        ids = reply["result"]["ids"]

        def in_motion() -> bool:
            status = first.request("status")["result"]
            task = status["task"]
            return bool(task and task["id"] == ids[0] and status["arm"]["moving"]
                        and "look" not in task["step"])

        wait_until(in_motion, 120, "the first pick to be moving")
        first.proc.send_signal(signal.SIGKILL)
        assert first.proc.wait(30) == -signal.SIGKILL
    finally:
        if first.proc.poll() is None:
            first.proc.kill()

    second = start_daemon(tmp_path, *SMALL, state_dir=first.state_dir)
    try:
        after = {t["id"]: t for t in _tasks(second)}
        assert sorted(after) == ids
        assert [h["state"] for h in after[ids[0]]["history"]][:3] == \
            ["queued", "running", "interrupted"]

        def all_final() -> list[dict] | None:
            tasks = _tasks(second)
            return tasks if all(t["state"] in ("done", "failed") for t in tasks) else None

        final = {t["id"]: t for t in wait_until(all_final, 400, "the tasks to end", poll_s=1)}
        first_task = final[ids[0]]
        assert first_task["state"] == "done", first_task
        states = [h["state"] for h in first_task["history"]]
        assert states == ["queued", "running", "interrupted", "running", "done"]
        assert "re-planned" in first_task["history"][3]["note"]
        assert first_task["attempts"] == 2
        assert final[ids[1]]["state"] == "done" and final[ids[2]]["state"] == "done", \
            [final[i]["result"] for i in ids[1:]]
        placed = first_task["result"]["objects"][0]
        assert placed["ok"] and placed["placement_error_mm"] < 10
    finally:
        assert second.stop() == 0


def test_sigterm_during_a_pick_completes_the_motion_saves_the_queue_and_exits_0(tmp_path) -> None:
    daemon = start_daemon(tmp_path, *SMALL)
    try:
        ids = daemon.request("tasks_add", tasks=[
            {"kind": "pick_and_place", "marker_id": 2, "place": "box"}])["result"]["ids"]

        def in_motion() -> bool:
            status = daemon.request("status")["result"]
            return bool(status["task"] and status["arm"]["moving"])

        wait_until(in_motion, 120, "the pick to be moving")
    finally:
        code = daemon.stop(signal.SIGTERM, timeout_s=120)
    assert code == 0, daemon.log.read_text()[-2000:]
    events = daemon.log_lines()
    stopped = [e for e in events if e.get("event") == "stopped"]
    assert stopped and stopped[-1]["fsm"] == "READY"  # the motion ended: not moving, not held
    task_end = [e for e in events if e.get("event") == "task interrupted"]
    assert task_end and task_end[-1]["task"] == ids[0]
    again = start_daemon(tmp_path, *SMALL, state_dir=daemon.state_dir)
    try:
        task = again.request("task_result", task_id=ids[0])["result"]
        assert task["state"] in ("interrupted", "running", "done")
        assert "daemon stopped" in task["history"][2]["note"]
    finally:
        assert again.stop() == 0
