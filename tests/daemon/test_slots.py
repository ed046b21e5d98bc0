"""Slots of a place: taken while hidden, and the ones the camera can check first."""

from __future__ import annotations

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from roboeye.calibration.camera_file import load_camera
from roboeye.daemon.slots import Footprint, PlacedMemory, SlotCamera, visible_top
from roboeye.geometry import invert_transform, look_at
from roboeye.profiles import profiles_dir

CAMERA_M = np.array([-0.12, 0.0, 0.62])  # above and behind the base, as the simulated webcam
CENTRE_M = np.array([0.30, 0.05, 0.0])
SPACING_M = 0.07


def _camera(target_m=(0.19, 0.0, 0.0)) -> SlotCamera:
    """The simulated 1080p webcam at CAMERA_M looking at `target_m` (robot frame)."""
    model = load_camera(profiles_dir() / "cameras" / "sim_webcam_1080p.yaml")
    T_cam_robot = look_at(CAMERA_M, target_m)  # robot -> camera, as T_cam_world
    return SlotCamera(invert_transform(T_cam_robot), model)


def test_a_remembered_object_keeps_its_slot_until_seen_elsewhere() -> None:
    memory = PlacedMemory()
    memory.remember("marker:1", Footprint(np.add(CENTRE_M, [0, 0, 0.03]), 0.021))
    free = memory.free_slots_m(CENTRE_M, SPACING_M, [], "marker:2", (0.04, 0.016), None)
    assert len(free) == 8 and not any(np.allclose(f, CENTRE_M) for f in free)
    assert memory.put_on("marker:1", CENTRE_M, SPACING_M)
    # The object being placed again does not block its own slot.
    again = memory.free_slots_m(CENTRE_M, SPACING_M, [], "marker:1", (0.03, 0.012), None)
    assert np.allclose(again[0], CENTRE_M)
    memory.forget("marker:1")
    assert not memory.put_on("marker:1", CENTRE_M, SPACING_M)


def test_slots_the_camera_sees_come_before_hidden_ones() -> None:
    """A tall object (80 mm) at the centre hides the slot right behind it (away from the
    camera) for a short cube: that slot goes last."""
    memory = PlacedMemory()
    memory.remember("tall", Footprint(np.add(CENTRE_M, [0, 0, 0.08]), 0.035))
    free = memory.free_slots_m(CENTRE_M, SPACING_M, [], "short", (0.025, 0.01), _camera())
    behind = np.add(CENTRE_M, [SPACING_M, 0.0, 0.0])  # farther from the camera along x
    assert np.allclose(free[-1], behind)
    assert not visible_top(CAMERA_M, np.add(behind, [0, 0, 0.025]), 0.01,
                           [Footprint(np.add(CENTRE_M, [0, 0, 0.08]), 0.035)])


def test_slots_out_of_the_image_come_last() -> None:
    """The camera looks away to the left of the place: slots off the image's edge go last."""
    camera = _camera(target_m=(0.30, 0.60, 0.0))
    free = PlacedMemory().free_slots_m(CENTRE_M, SPACING_M, [], "cube", (0.03, 0.012), camera)
    framed = [camera.sees_top(np.add(s, [0, 0, 0.03]), 0.012, []) for s in free]
    assert 0 < sum(framed) < len(free)
    assert framed == sorted(framed, reverse=True)  # every framed slot before every other


@settings(max_examples=200, deadline=None)
@given(height=st.floats(0.01, 0.06), half=st.floats(0.005, 0.025),
       dx=st.floats(-0.2, 0.2), dy=st.floats(-0.2, 0.2), other_h=st.floats(0.005, 0.06))
def test_visibility_matches_sampled_rays(height, half, dx, dy, other_h) -> None:
    """Against a brute-force check: sample each camera-to-corner ray and test the points
    (for another object beside this one, not under it)."""
    assume(max(abs(dx), abs(dy)) > 0.02 + half + 1e-3)

    def hidden_by_sampling(radius_m: float) -> bool:
        for sx in (-1, 1):
            for sy in (-1, 1):
                corner = np.add(top, [sx * half, sy * half, 0.0])
                points = CAMERA_M + np.linspace(0, 1, 4001)[:, None] * (corner - CAMERA_M)
                if ((np.abs(points[:, 0] - other.top_robot_m[0]) <= radius_m)
                        & (np.abs(points[:, 1] - other.top_robot_m[1]) <= radius_m)
                        & (points[:, 2] >= 0.0) & (points[:, 2] <= other_h)).any():
                    return True
        return False

    top = np.add(CENTRE_M, [0.0, 0.0, height])
    other = Footprint(np.add(CENTRE_M, [dx, dy, other_h]), 0.02)
    hidden_shrunk, hidden_grown = hidden_by_sampling(0.019), hidden_by_sampling(0.021)
    if hidden_shrunk == hidden_grown:  # not a ray grazing an edge
        assert visible_top(CAMERA_M, top, half, [other]) == (not hidden_shrunk)
