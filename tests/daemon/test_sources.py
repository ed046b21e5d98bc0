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


def _paced(folder, fps, n, busy_s=0.0, stall_at=None, stall_s=0.0, **kwargs):
    """Read n frames as a consumer would: `busy_s` of blocking work after each frame (the
    loop held, as a slow tracking stage holds it), one longer stall at frame `stall_at`."""
    import time

    async def run():
        source = ReplaySource(folder, CAMERA, fps=fps, loop=True, **kwargs)
        await source.open()
        frames, delivered = [], []
        for i in range(n):
            frame = await source.read()
            frames.append(frame)
            delivered.append(asyncio.get_running_loop().time())
            time.sleep(stall_s if i == stall_at else busy_s)
        return source, frames, np.array(delivered)

    return asyncio.run(run())


@pytest.mark.parametrize("fps,busy_fraction", [(30.0, 0.0), (30.0, 0.7), (45.0, 0.4)])
def test_a_replay_holds_the_asked_rate_on_a_fixed_schedule(tmp_path, fps, busy_fraction) -> None:
    """Lateness is not added to the next period: every frame is due exactly one period after
    the one before, except where the reader fell more than a period behind (a resync, which
    a loaded machine can cause: counted, and only those gaps are longer)."""
    for i in range(5):  # no timestamps.json: the asked fps sets the pace
        cv2.imwrite(str(tmp_path / f"{i:03d}.png"), np.full((48, 64, 3), i, np.uint8))
    n = int(2 * fps)
    source, frames, delivered = _paced(tmp_path, fps, n, busy_s=busy_fraction / fps)
    stamps = np.array([f.t_capture_s for f in frames])
    gaps = np.diff(stamps)
    on_schedule = np.abs(gaps - 1.0 / fps) < 1e-6
    assert np.all(gaps[~on_schedule] > 1.0 / fps)
    assert np.count_nonzero(~on_schedule) == source.resyncs <= n // 4, source.resyncs
    lost_s = float(np.sum(gaps[~on_schedule] - 1.0 / fps))
    assert abs((n - 1) / (stamps[-1] - stamps[0] - lost_s) / fps - 1) < 1e-6
    # Delivered at (never before) the due time, at most a period late.
    lag = delivered - stamps
    assert np.all(lag >= 0) and np.all(lag[1:][on_schedule] < 1.0 / fps)
    if source.resyncs == 0:
        assert abs((n - 1) / (delivered[-1] - delivered[0]) / fps - 1) < 0.03
    assert [(f.index, int(f.image_bgr[0, 0, 0])) for f in frames[4:7]] == [(4, 4), (0, 0), (1, 1)]


def test_a_replay_behind_by_more_than_a_period_resyncs_and_counts_it(tmp_path) -> None:
    folder = _folder(tmp_path, [0.0, 0.04, 0.08])
    source, frames, _ = _paced(folder, 25.0, 12, stall_at=4, stall_s=0.2)
    stamps = np.array([f.t_capture_s for f in frames])
    gaps = np.diff(stamps)
    assert gaps[4] > 0.19  # the stall: the next frame is stamped when it could be delivered
    # Every gap off the recorded 40 ms pace is a counted resync: the stall's, and any wake-up
    # a loaded machine made later than a period. No burst to catch up: no short gap.
    off_pace = np.abs(gaps - 0.04) >= 0.015
    assert off_pace[4] and source.resyncs == np.count_nonzero(off_pace) <= 3
    assert np.all(gaps > 0.025)


def test_a_preloaded_replay_reads_without_a_thread(tmp_path, monkeypatch) -> None:
    folder = _folder(tmp_path, [0.0, 0.01, 0.02])

    async def run():
        source = ReplaySource(folder, CAMERA, loop=True)
        await source.open()

        def no_thread(*args, **kwargs):
            raise AssertionError("a preloaded frame went through a worker thread")

        monkeypatch.setattr(asyncio, "to_thread", no_thread)
        return [int((await source.read()).image_bgr[0, 0, 0]) for _ in range(4)]

    assert asyncio.run(run()) == [0, 10, 20, 0]


def test_an_unloaded_replay_decodes_off_the_loop_at_the_same_pace(tmp_path) -> None:
    folder = _folder(tmp_path, [0.0, 0.03, 0.06, 0.09])
    _, frames, _ = _paced(folder, 30.0, 8, preload=False)
    assert [int(f.image_bgr[0, 0, 0]) for f in frames] == [0, 10, 20, 30, 0, 10, 20, 30]
    gaps = np.diff([f.t_capture_s for f in frames])
    assert np.all(np.abs(gaps - 0.03) < 0.01)
