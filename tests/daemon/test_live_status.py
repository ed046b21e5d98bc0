"""What an operator watches while the arm moves: the tip position moves with it (not only at
a motion's end), and a task's planned path is in its record before the arm takes it."""

from __future__ import annotations

import time

from .conftest import SMALL, start_daemon, wait_until


def test_the_tip_moves_live_and_the_plan_is_shown_before_the_motion(tmp_path) -> None:
    daemon = start_daemon(tmp_path, *SMALL)
    try:
        (task_id,) = daemon.request("tasks_add", tasks=[
            {"kind": "pick_and_place", "marker_id": 1, "place": "box"}])["result"]["ids"]
        wait_until(lambda: daemon.request("status")["result"]["task"], 60, "the pick to start")
        motions: list[set[tuple[float, ...]]] = []  # the tips seen during each motion
        planned_before_approach = None
        moving_before = None
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:
            status = daemon.request("status")["result"]
            task = status["task"]
            if task is None:
                break
            if status["arm"]["moving"]:
                if moving_before is False or not motions:
                    motions.append(set())
                motions[-1].add(tuple(status["arm"]["ee_xyz_mm"]))
            moving_before = status["arm"]["moving"]
            if planned_before_approach is None and task["step"].endswith(": approach"):
                record = daemon.request("task_result", task_id=task_id)["result"]
                objects = (record["result"] or {}).get("objects") or [{}]
                planned_before_approach = objects[0].get("path_world_mm")
            time.sleep(0.05)
        done = wait_until(lambda: (t := daemon.request("task_result", task_id=task_id)[
            "result"])["state"] not in ("queued", "running") and t, 60, "the pick's end")
        assert done["state"] == "done", done
        assert planned_before_approach, "no planned path in the record before the approach"
        assert planned_before_approach == done["result"]["objects"][0]["path_world_mm"]
        # Reported only at a motion's end, a tip has one value during a motion; live, many.
        assert max(len(tips) for tips in motions) >= 4, motions
    finally:
        assert daemon.stop() == 0
