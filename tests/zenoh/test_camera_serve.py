"""A remote camera as real processes on loopback endpoints: `roboeye camera serve` replaying
frames publishes them as JPEG with monotonic capture times; a daemon (`roboeye run --config`,
the firmware emulator on a pty) whose camera source is that server finds the markers in the
served frames, stamps each frame with its capture time (the server holds every frame 380 ms
before sending it: the daemon's latency includes them), reports the camera lost when the
server stops, and resumes when it is back."""

from __future__ import annotations

import itertools
import json
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from roboeye.daemon.zenoh_camera import FrameMeta, frame_key

from ..daemon.conftest import PROJECT_DIR, DaemonProcess, daemon_env, wait_until
from .ports import free_endpoint

pytest.importorskip("zenoh")

DATA = PROJECT_DIR / "tests" / "data" / "rendered-sample"


def start_serve(endpoint: str, device: Path, *args: str) -> subprocess.Popen[str]:
    """`roboeye camera serve` in a subprocess; returns once it says it serves."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "roboeye.cli", "camera", "serve", "--zenoh", endpoint,
         "--device", str(device), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, env=daemon_env(), cwd=PROJECT_DIR)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    assert line.startswith("roboeye camera serve: camera "), (line, proc.stderr.read())
    return proc


class Receiver:
    """A subscriber of the frames in this process: (attachment, JPEG, arrival wall time)."""

    def __init__(self, endpoint: str, name: str) -> None:
        from roboeye.daemon.zenoh_client import client_session

        self.frames: list[tuple[FrameMeta, bytes, float]] = []
        self._lock = threading.Lock()
        self.session = client_session([endpoint])
        self.subscriber = self.session.declare_subscriber(frame_key(name), self._on)

    def _on(self, sample) -> None:
        meta = FrameMeta.parse(sample.attachment.to_bytes())
        assert meta is not None
        with self._lock:
            self.frames.append((meta, sample.payload.to_bytes(), time.time()))

    def got(self) -> list[tuple[FrameMeta, bytes, float]]:
        with self._lock:
            return list(self.frames)

    def close(self) -> None:
        self.session.close()


def test_camera_serve_publishes_a_replay_as_jpeg_frames_with_their_capture_times(
        tmp_path) -> None:
    frames = tmp_path / "frames"
    frames.mkdir()
    sources = sorted(DATA.glob("*.jpg"))[:3]
    for i, file in enumerate(sources):
        shutil.copyfile(file, frames / f"{i:02d}.jpg")
    (frames / "timestamps.json").write_text(json.dumps({"t_s": [0.0, 0.1, 0.25]}))
    periods = {0: 0.1, 1: 0.15, 2: 0.1}  # after frame i; the last: 1 / --fps
    images = [cv2.imread(str(f)) for f in sources]
    endpoint = free_endpoint()
    server = start_serve(endpoint, frames, "--loop", "--fps", "10", "--name", "bench")
    receiver = Receiver(endpoint, "bench")
    try:
        wait_until(lambda: len(receiver.got()) >= 10, 30, "ten frames")
        got = receiver.got()
    finally:
        receiver.close()
        server.send_signal(signal.SIGTERM)
        _, err = server.communicate(timeout=30)
    assert server.returncode == 128 + signal.SIGTERM
    assert err.splitlines() == ["roboeye camera serve: interrupted (SIGTERM)"]
    assert {meta.index for meta, _, _ in got} == {0, 1, 2}
    for meta, jpeg, arrived in got:
        image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
        assert image.shape == (1080, 1920, 3) and (meta.width, meta.height) == (1920, 1080)
        errors = [np.abs(image.astype(np.int16) - other).mean() for other in images]
        assert errors[meta.index] < 2.0, errors  # its own source, within JPEG's error
        assert min(e for i, e in enumerate(errors) if i != meta.index) > 10, errors
        assert meta.t_capture_wall_s <= meta.t_sent_wall_s <= arrived
        assert arrived - meta.t_capture_wall_s < 1.0
    captures = [meta.t_capture_wall_s for meta, _, _ in got]
    assert all(b > a for a, b in itertools.pairwise(captures))
    # the replay's pace: each capture time one recorded period after the one before
    paced = [abs(b[0].t_capture_wall_s - a[0].t_capture_wall_s - periods[a[0].index]) < 0.005
             for a, b in itertools.pairwise(got)]
    assert sum(paced) >= 0.75 * len(paced), captures


def test_a_daemon_on_a_served_camera_sees_its_markers_at_their_capture_times(tmp_path) -> None:
    from roboeye.daemon.simrun import write_sim_config
    from roboeye.profiles import load_robot_profile
    from roboeye.sim.world.sim_world import SimWorld, SimWorldSpec

    world = SimWorld(SimWorldSpec(load_robot_profile("braccio"), n_marker_cubes=2, n_blocks=0,
                                  resolution=(1280, 720)))
    setup = world.write_setup(tmp_path / "setup")
    markers = {o.marker_id for o in world.layout.objects if o.marker_id is not None}
    frames = tmp_path / "frames"
    frames.mkdir()
    image = world.renderer.render(world.snapshot())
    for i in range(2):
        cv2.imwrite(str(frames / f"{i:02d}.png"), image)
    endpoint = free_endpoint()
    serve_args = (endpoint, frames, "--loop", "--fps", "4", "--delay-ms", "380", "--name", "pi")
    server = start_serve(*serve_args)
    receiver = Receiver(endpoint, "pi")
    firmware = subprocess.Popen([sys.executable, "-m", "roboeye.cli", "sim-firmware",
                                 "--soft-start-s", "0.2"], stdout=subprocess.PIPE, text=True,
                                env=daemon_env(), cwd=PROJECT_DIR)
    assert firmware.stdout is not None
    port = firmware.stdout.readline().strip()
    config = write_sim_config(tmp_path, setup, "braccio", "roboeye", port, tmp_path / "state",
                              tmp_path / "api.sock", 10, with_blocks=False)
    config.write_text(config.read_text().replace(
        '[camera]\nsource = "sim"',
        f'[camera]\nsource = "zenoh"\nendpoint = "{endpoint}"\nname = "pi"\nwidth = 1280\n'
        'height = 720\nlost_after_s = 1.0'))
    log = tmp_path / "daemon.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "roboeye.cli", "run", "--config",
                                 str(config)], stdout=out, stderr=subprocess.STDOUT,
                                env=daemon_env(), cwd=PROJECT_DIR)
    daemon = DaemonProcess(proc, tmp_path / "api.sock", tmp_path / "state", log)
    servers = [server]
    try:
        wait_until(lambda: daemon.socket.exists(), 120, "the socket")

        def seen() -> set[int] | None:
            objects = daemon.request("objects")["result"]["objects"]
            found = {o["marker_id"] for o in objects if o["marker_id"] is not None}
            return found if found == markers else None

        wait_until(seen, 60, f"the markers {markers} in the world model")
        status = daemon.request("status")["result"]
        assert status["ready"] and status["camera"]["source"] == "zenoh"
        # The daemon's latency counts from the capture, not the arrival: the 380 ms the
        # server held each frame are in it.
        assert status["health"]["tracking"]["latency_ms"] >= 380, status["health"]
        assert status["camera"]["frame_to_track_ms_p95"] >= 380, status["camera"]
        # Its newest frame's time is a capture time sent (on this machine's monotonic clock,
        # the daemon's), within the frame request's rounding; an arrival time would be 380 ms
        # (and transit) later, 120 ms away from any capture of this 4 fps grid.
        t_frame = daemon.request("frame", max_width=64)["result"]["t_s"]
        offset = time.time() - time.monotonic()
        sent = [meta.t_capture_wall_s - offset for meta, _, _ in receiver.got()]
        assert min(abs(t_frame - t) for t in sent) < 0.003, (t_frame, sent[-8:])

        def lost() -> list[dict]:
            return [e for e in daemon.log_lines() if e.get("event") == "camera lost, reopening"]

        before = len(lost())
        server.send_signal(signal.SIGTERM)
        server.wait(30)
        stopped = time.monotonic()
        first = wait_until(lambda: lost()[before:], 10, "the camera reported lost")[0]
        assert time.monotonic() - stopped < 3.0
        # its liveliness token went: lost at once, not lost_after_s after the last frame
        assert "camera 'pi'" in first["error"] and "server is gone" in first["error"], first
        servers.append(start_serve(*serve_args))
        restarted = time.monotonic()
        wait_until(lambda: daemon.request("frame", max_width=64)["result"]["t_s"] > restarted,
                   20, "a frame captured after the restart")
        assert daemon.request("status")["result"]["ready"]
    finally:
        assert daemon.stop() == 0
        receiver.close()
        for s in servers:
            if s.poll() is None:
                s.send_signal(signal.SIGTERM)
            s.communicate(timeout=30)
        firmware.terminate()
        firmware.wait(30)
