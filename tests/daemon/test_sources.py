"""Camera sources: a replay of a folder with recorded timestamps, on the wall clock."""

from __future__ import annotations

import asyncio
import json

import cv2
import numpy as np
import pytest

from roboeye.camera_model import CameraModel
from roboeye.daemon.config import ConfigError
from roboeye.daemon.sources import ReplaySource
from roboeye.errors import SourceLost

CAMERA = CameraModel(64, 48, [[50, 0, 32], [0, 50, 24], [0, 0, 1]])


def _folder(tmp_path, times):
    for i in range(len(times)):
        image = np.full((48, 64, 3), 10 * i, np.uint8)
        cv2.imwrite(str(tmp_path / f"{i:03d}.png"), image)
    (tmp_path / "timestamps.json").write_text(json.dumps({"t_s": times}))
    return tmp_path


def test_a_replay_keeps_its_recorded_pace_stamps_capture_time_and_ends_lost(tmp_path) -> None:
    folder = _folder(tmp_path, [0.0, 0.05, 0.15, 0.2])

    async def run():
        source = ReplaySource(folder, CAMERA)
        await source.open()
        frames = [await source.read() for _ in range(4)]
        with pytest.raises(SourceLost, match="end of the replay after 4 frames"):
            await source.read()
        return frames

    frames = asyncio.run(run())
    assert [f.index for f in frames] == [0, 1, 2, 3]
    assert [int(f.image_bgr[0, 0, 0]) for f in frames] == [0, 10, 20, 30]
    gaps = np.diff([f.t_capture_s for f in frames])
    assert np.all(gaps >= np.array([0.05, 0.1, 0.05]) - 0.005)


def test_a_looped_replay_starts_again(tmp_path) -> None:
    folder = _folder(tmp_path, [0.0, 0.01])

    async def run():
        source = ReplaySource(folder, CAMERA, loop=True)
        await source.open()
        return [(await source.read()).image_bgr[0, 0, 0] for _ in range(5)]

    assert [int(v) for v in asyncio.run(run())] == [0, 10, 0, 10, 0]


def test_bad_timestamps_name_the_file(tmp_path) -> None:
    folder = _folder(tmp_path, [0.0, 0.01])
    (folder / "timestamps.json").write_text(json.dumps({"t_s": [0.3, 0.1]}))
    with pytest.raises(ConfigError, match=r"timestamps\.json: expected 2 non-decreasing"):
        asyncio.run(ReplaySource(folder, CAMERA).open())
