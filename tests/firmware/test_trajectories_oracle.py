"""The pulse-path oracle itself: strict about order and tolerance, not fooled by one
jittered pulse (CI once failed on a soft-start frame after a 0.7-degree glitch)."""

from __future__ import annotations

import pytest

from .simlink import PulseFrame
from .trajectories import keypoint_path, match_path

RELEASE_POSE = (90, 90, 90, 90, 90, 10)
HOME = (90, 90, 90, 90, 90, 73)
PATH = keypoint_path(RELEASE_POSE, [HOME])


def gripper_frames(*gripper_deg: float) -> list[PulseFrame]:
    return [PulseFrame(20_000 * i, (90, 90, 90, 90, 90, g)) for i, g in enumerate(gripper_deg)]


def test_a_jittered_pulse_does_not_push_the_match_ahead() -> None:
    frames = gripper_frames(9.9, 10.6, 9.9, 9.9, 11.0, 12.2, 40.0, 73.0)
    assert match_path(frames, PATH) == pytest.approx(0.4)


def test_going_backwards_is_off_the_path() -> None:
    with pytest.raises(AssertionError, match="off the path"):
        match_path(gripper_frames(9.9, 20.0, 15.0), PATH)


def test_a_frame_beyond_tolerance_is_off_the_path() -> None:
    with pytest.raises(AssertionError, match="off the path"):
        match_path(gripper_frames(10.0, 74.5), PATH)


def test_the_reported_deviation_is_to_the_closest_point() -> None:
    assert match_path(gripper_frames(10.0, 30.3, 72.9), PATH) == pytest.approx(0.3)
