"""The e-stop latches (ISO 13850): after an `estop` mid-task the arm does not move again, the
task ends stopped (not re-planned), the queue waits and every motion request is refused, also
after a kill -9 and a restart, until an operator resumes; the resume alone moves nothing."""

from __future__ import annotations

import signal
import time

from .conftest import SMALL, start_daemon, wait_until

#: Longer than the 3-5 s after which the runner used to "recover" from the e-stop and move.
HOLD_S = 8.0
MOTION_REQUESTS = (("home", {}), ("release", {}), ("jog", {"joint": 0, "step_deg": 2}),
                   ("tasks_add", {"tasks": [{"kind": "home"}]}))


def _status(daemon) -> dict:
    return daemon.request("status")["result"]


def _task(daemon, task_id: int) -> dict:
    return daemon.request("task_result", task_id=task_id)["result"]


def _assert_still(daemon, servo_deg: list[float], queued_id: int | None,
                  fsm_states: tuple[str, ...] = ("ERROR_STATE", "NOP", "START")) -> None:
    """For HOLD_S: nothing moves, the FSM stays stopped, nothing starts."""
    deadline = time.monotonic() + HOLD_S
    while time.monotonic() < deadline:
        status = _status(daemon)
        assert status["arm"]["servo_deg"] == servo_deg, "the arm moved while e-stopped"
        assert status["fsm"]["state"] in fsm_states, status["fsm"]
        assert status["task"] is None, status["task"]
        if queued_id is not None:
            assert _task(daemon, queued_id)["state"] == "queued"
        time.sleep(0.5)


def _assert_motion_refused(daemon) -> None:
    for op, fields in MOTION_REQUESTS:
        reply = daemon.request(op, **fields)
        assert not reply["ok"] and reply["error"]["code"] == "estopped", (op, reply)
        assert "resume first" in reply["error"]["message"], reply


def test_an_estop_mid_task_latches_across_a_restart_until_resume(tmp_path) -> None:
    first = start_daemon(tmp_path, *SMALL)
    try:
        ids = first.request("tasks_add", tasks=[
            {"kind": "pick_and_place", "marker_id": 1, "place": "box"},
            {"kind": "home"}])["result"]["ids"]
        wait_until(lambda: (s := _status(first))["task"] and s["arm"]["moving"]
                   and "look" not in s["task"]["step"], 120, "the pick to be moving")
        reply = first.request("estop", source="test operator")
        assert reply["ok"] and reply["result"]["estop"]["latched"], reply
        stopped = wait_until(lambda: (t := _task(first, ids[0]))["state"] != "running" and t,
                             30, "the stopped task to end")
        assert stopped["state"] == "cancelled", stopped
        assert "stopped by the e-stop (test operator)" in stopped["result"]["reason"]
        assert [h["state"] for h in stopped["history"]] == ["queued", "running", "cancelled"]
        status = _status(first)
        assert status["estop"]["latched"] and status["estop"]["source"] == "test operator"
        assert isinstance(status["estop"]["since_s"], float)
        _assert_still(first, status["arm"]["servo_deg"], ids[1])
        _assert_motion_refused(first)
        after_stop = first.log.read_text().split('"event": "e-stop latched"', 1)[1]
        assert "re-planning" not in after_stop  # (a link fault before it may re-plan)
        first.proc.send_signal(signal.SIGKILL)
        first.proc.wait(30)
    finally:
        if first.proc.poll() is None:
            first.proc.kill()

    second = start_daemon(tmp_path, *SMALL, state_dir=first.state_dir)
    try:
        status = _status(second)
        assert status["estop"]["latched"] and status["estop"]["source"] == "test operator"
        _assert_motion_refused(second)
        _assert_still(second, status["arm"]["servo_deg"], ids[1])
        assert second.request("task_cancel", task_id=ids[1])["result"]["state"] == "cancelled"
        again = second.request("task_cancel", task_id=ids[1])  # ended: refused, not "ok"
        assert again["error"]["code"] == "not_cancellable", again
        assert f"task {ids[1]} (home) is already cancelled" in again["error"]["message"]
        # The reset alone moves nothing and starts nothing.
        resumed = second.request("resume", source="test operator")["result"]
        assert resumed["resumed"] and not resumed["estop"]["latched"]
        assert not _status(second)["estop"]["latched"]
        assert second.request("resume")["result"]["resumed"] is False
        servo_after = _status(second)["arm"]["servo_deg"]
        time.sleep(2.0)
        assert _status(second)["arm"]["servo_deg"] == servo_after
        # Then the operator's next task runs.
        (home,) = second.request("tasks_add", tasks=[{"kind": "home"}])["result"]["ids"]
        done = wait_until(lambda: (t := _task(second, home))["state"] in ("done", "failed")
                          and t, 120, "the home after the resume")
        assert done["state"] == "done", done
    finally:
        assert second.stop() == 0


def test_the_latch_is_the_daemons_on_firmware_without_an_estop(tmp_path) -> None:
    """Visarm's firmware has no e-stop command (it answers only after a motion): the motion in
    progress completes, and then nothing more moves, on the daemon's latch alone: a replay of
    six waypoints stopped during its first never reaches its end (on virtual time, which the
    camera's renders pace, the stop may land a waypoint or two later, never five)."""
    daemon = start_daemon(tmp_path, *SMALL, "--profile", "visarm", "--fast")  # load-proof
    try:
        assert (home := daemon.request("home"))["ok"], home
        for step in (30, -45, 45, -45, 45, -45):
            assert daemon.request("jog", joint=0, step_deg=step)["ok"]
            (teach,) = daemon.request("tasks_add", tasks=[{"kind": "teach", "name": "w"}]
                                      )["result"]["ids"]
            wait_until(lambda t=teach: _task(daemon, t)["state"] == "done", 60, "the teach")
        ids = daemon.request("tasks_add", tasks=[
            {"kind": "replay", "name": "w"}, {"kind": "home"}])["result"]["ids"]
        wait_until(lambda: (s := _status(daemon))["task"] and s["arm"]["moving"], 120,
                   "the replay to be moving", poll_s=0.02)
        reply = daemon.request("estop")["result"]
        assert reply["firmware_stopped"] is False and reply["estop"]["latched"], reply
        stopped = wait_until(lambda: (t := _task(daemon, ids[0]))["state"] != "running" and t,
                             60, "the stopped replay to end")
        assert stopped["state"] == "cancelled" and "e-stop" in stopped["result"]["reason"], \
            stopped
        servo_deg = _status(daemon)["arm"]["servo_deg"]
        _assert_still(daemon, servo_deg, ids[1], ("READY",))  # no error state of its own
        _assert_motion_refused(daemon)
    finally:
        assert daemon.stop() == 0
