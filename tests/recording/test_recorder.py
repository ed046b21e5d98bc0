"""The run recorder writes what rerun's own reader gets back: entities, times and values."""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from roboeye.errors import UserError
from roboeye.kinematics.dh import DHChain, joint_origins
from roboeye.profiles import load_robot_profile

rerun_chunk = pytest.importorskip("rerun.chunk", reason="the rerun extra is not installed")


def read_back(path: Path) -> dict[str, list]:
    """entity path -> its record batches, read with rerun's RrdReader."""
    entities: dict[str, list] = {}
    for chunk in rerun_chunk.RrdReader(path).stream():
        entities.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return entities


def column(batches: list, name: str) -> list:
    return [value for batch in batches for value in batch.column(name).to_pylist()]


def test_a_recorded_run_reads_back(tmp_path: Path) -> None:
    from roboeye.recording.recorder import RunRecorder

    robot = load_robot_profile("braccio")
    rng = np.random.default_rng(3)
    times_s = np.sort(rng.uniform(0, 30, 5))
    tracks = [rng.uniform(-0.3, 0.3, 3) for _ in times_s]
    q = [rng.uniform(robot.lower_limits_rad, robot.upper_limits_rad) for _ in times_s]
    recorder = RunRecorder(tmp_path / "run.rrd", robot)
    for t, xyz, q_rad in zip(times_s, tracks, q, strict=True):
        recorder.frame(t, rng.integers(0, 255, (720, 1280, 3), dtype=np.uint8),
                       [(4, [[100, 100], [140, 100], [140, 140], [100, 140]])])
        recorder.tracks(t, [("marker:4", xyz)])
        recorder.joints(t, q_rad)
    recorder.path(times_s[-1], "planned", [[0.1, 0, 0.2], [0.2, 0.1, 0.05]])
    recorder.event(times_s[-1], "task", "pick_and_place 1 done")
    recorder.close()

    entities = read_back(tmp_path / "run.rrd")
    expected = {"/camera/image", "/camera/image/markers", "/world/tracks", "/world/arm",
                "/world/paths/planned", "/events",
                *(f"/arm/joints/{j.name}" for j in robot.joints)}
    assert expected <= set(entities)
    daemon_times = sorted(t / 1e9 for batch in entities["/world/tracks"]
                          for t in batch.column("daemon").cast("int64").to_pylist())
    np.testing.assert_allclose(daemon_times, times_s, atol=1e-6)
    positions = column(entities["/world/tracks"], "Points3D:positions")
    np.testing.assert_allclose([p[0] for p in positions], tracks, atol=1e-6)
    base = column(entities[f"/arm/joints/{robot.joints[0].name}"], "Scalars:scalars")
    np.testing.assert_allclose([v[0] for v in base], [qi[0] for qi in q])
    skeleton = column(entities["/world/arm"], "LineStrips3D:strips")[-1][0]
    np.testing.assert_allclose(skeleton, joint_origins(DHChain.from_profile(robot), q[-1]),
                               atol=1e-6)
    assert column(entities["/events"], "TextLog:text") == [["task: pick_and_place 1 done"]]
    jpeg = np.frombuffer(bytes(column(entities["/camera/image"], "EncodedImage:blob")[0][0]),
                         np.uint8)
    assert cv2.imdecode(jpeg, cv2.IMREAD_COLOR).shape == (360, 640, 3)  # downscaled 1280x720


def test_without_the_extra_the_flag_says_how_to_install(monkeypatch: pytest.MonkeyPatch,
                                                        tmp_path: Path) -> None:
    from roboeye.recording.recorder import RunRecorder

    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun now raises ImportError
    with pytest.raises(UserError, match=r"pip install 'roboeye\[rerun\]'"):
        RunRecorder(tmp_path / "run.rrd", load_robot_profile("braccio"))
    assert not (tmp_path / "run.rrd").exists()
