"""Every API request and the `roboeye` clients against a real daemon process (wall clock)."""

from __future__ import annotations

import base64
import json
import subprocess
import sys
import threading
import tomllib

from .conftest import PROJECT_DIR, daemon_env, wait_until


def roboeye(*args: str, timeout_s: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "roboeye.cli", *args], capture_output=True,
                          text=True, env=daemon_env(), cwd=PROJECT_DIR, timeout=timeout_s)


def test_requests_and_clients(small_daemon, tmp_path) -> None:
    d, sock = small_daemon, str(small_daemon.socket)
    watch = subprocess.Popen([sys.executable, "-m", "roboeye.cli", "watch", "--socket", sock,
                              "--events", "task", "fsm"], stdout=subprocess.PIPE, text=True,
                             env=daemon_env(), cwd=PROJECT_DIR)
    events: list[dict] = []
    reader = threading.Thread(target=lambda: events.extend(json.loads(x) for x in watch.stdout))
    reader.start()
    try:
        objects = wait_until(lambda: [o for o in d.request("objects")["result"]["objects"]
                                      if o["kind"] == "marker"], 60, "markers in the model")
        assert {o["marker_id"] for o in objects} <= {1, 2}
        assert all(len(o["xyz_mm"]) == 3 and o["state"] in ("confirmed", "coasting")
                   for o in objects)

        frame = d.request("frame", max_width=480)["result"]
        assert frame["width"] == 480 and base64.b64decode(frame["jpeg_b64"])[:2] == b"\xff\xd8"
        assert d.request("frame", max_width="big")["error"]["code"] == "bad_request"

        profiles = d.request("profiles")["result"]["profiles"]
        cube = next(n for n, p in sorted(profiles.items()) if p["marker_id"] == 1)
        assert profiles[cube]["offset_z_mm"] < 0  # the grasp is below the marker
        updated = d.request("profile_update", name=cube, fields={"offset_r_mm": 2.5})
        assert updated["ok"] and updated["result"]["offset_r_mm"] == 2.5
        after = d.request("profiles")["result"]["profiles"][cube]
        assert after["offset_r_mm"] == 2.5 and after["offset_z_mm"] == profiles[cube][
            "offset_z_mm"]
        bad = d.request("profile_update", name=cube, fields={"offset_ef_mm": -3})
        assert bad["error"]["code"] == "bad_request" and "offset_ef_mm" in bad["error"]["message"]
        assert d.request("profile_update", name="nope", fields={"offset_r_mm": 1})["error"][
            "code"] == "not_found"

        task_file = tmp_path / "tasks.toml"
        task_file.write_text('[[tasks]]\nkind = "home"\n[[tasks]]\nkind = "move_to"\n'
                             'place = "box"\n[[tasks]]\nkind = "home"\n')
        added = roboeye("tasks", "add", "--socket", sock, str(task_file))
        assert added.returncode == 0, added.stderr
        ids = [int(i) for i in added.stdout.split()]
        cancel = roboeye("tasks", "cancel", "--socket", sock, str(ids[2]))
        assert cancel.returncode == 0 and "cancel" in cancel.stdout

        def listed() -> list[dict] | None:
            proc = roboeye("tasks", "list", "--socket", sock, "--json")
            rows = [json.loads(line) for line in proc.stdout.splitlines()]
            return rows if all(r["state"] in ("done", "failed", "cancelled") for r in rows) \
                else None

        rows = wait_until(listed, 180, "the tasks to end", poll_s=1)
        assert [(r["id"], r["kind"], r["state"]) for r in rows] == [
            (ids[0], "home", "done"), (ids[1], "move_to", "done"),
            (ids[2], "home", "cancelled")]
        assert all({"id", "kind", "state", "attempts"} <= set(r) for r in rows)
        result = d.request("task_result", task_id=ids[1])["result"]
        assert result["result"]["target_mm"][1] < 0  # above the box, right of the base

        status = roboeye("status", "--socket", sock, "--json")
        s = json.loads(status.stdout)
        assert s["fsm"]["state"] == "READY" and s["task"] is None
        assert set(s["health"]) >= {"capture", "vision", "tracking", "runner", "arm", "health"}
        assert s["camera"]["frame_to_track_ms_p95"] is not None

        servo = s["arm"]["servo_deg"]
        jog = d.request("jog", joint=0, step_deg=5)
        assert jog["ok"] and jog["result"]["servo_deg"][0] == servo[0] + 5
        outside = d.request("jog", joint="gripper", step_deg=40)
        assert outside["error"]["code"] == "bad_request" and "limits" in outside["error"][
            "message"]
        home = d.request("home")
        assert home["ok"] and home["result"]["state"] == "READY", home
        estop = roboeye("estop", "--socket", sock)
        assert estop.returncode == 0 and json.loads(estop.stdout)["state"]
        assert d.request("sim_truth")["ok"]
        wait_until(lambda: any(e["event"] == "fsm" for e in events)
                   and any(e["event"] == "task" and e["data"]["state"] == "done"
                           for e in events), 30, "fsm and task events")
    finally:
        watch.terminate()
        watch.wait(30)
        reader.join(10)
    assert d.stop() == 0
    objects_file = next(d.state_dir.parent.glob("**/objects.toml"), None)
    if objects_file is not None:  # the runtime directory is removed at exit
        assert tomllib.loads(objects_file.read_text())


def test_clients_without_a_daemon_say_so_in_one_line(tmp_path) -> None:
    proc = roboeye("status", "--socket", str(tmp_path / "absent.sock"))
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "no daemon listening" in proc.stderr
