"""Checkerboard corner order: the same board frame whatever order a detector reports."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from roboeye.calibration.extrinsics import solve_pnp_refined
from roboeye.calibration.patterns import CheckerboardPattern, _canonical_order
from roboeye.geometry import make_transform, rot_z, rvec_to_matrix, transform_points

from .rendered import make_camera

PATTERN = CheckerboardPattern(7, 5, 0.03)
CAMERA = make_camera(1280, 720)


@settings(max_examples=60, deadline=None)
@given(
    tilt=st.tuples(st.floats(-0.6, 0.6), st.floats(-0.6, 0.6)),
    roll=st.floats(-1.2, 1.2),
    flip_rows=st.booleans(),
    flip_cols=st.booleans(),
)
def test_any_reported_order_gives_one_board_frame_facing_the_camera(
    tilt, roll, flip_rows, flip_cols
) -> None:
    R = rvec_to_matrix([tilt[0], tilt[1], 0.0]) @ np.diag([1.0, -1.0, -1.0]) @ rot_z(roll)
    points = PATTERN.board_points_m()
    T_cam_board = make_transform(R, [0.0, 0.0, 0.6] - R @ points.mean(axis=0))
    pixels = CAMERA.project_points(transform_points(T_cam_board, points))
    grid = pixels.reshape(PATTERN.inner_rows, PATTERN.inner_cols, 2)
    reported = grid[:: -1 if flip_rows else 1, :: -1 if flip_cols else 1]
    ordered = _canonical_order(reported).reshape(-1, 2)
    np.testing.assert_array_equal(ordered, _canonical_order(grid).reshape(-1, 2))
    assert ordered[-1, 0] > ordered[0, 0]  # x runs left to right in the image
    T = solve_pnp_refined(CAMERA, points, ordered).T_cam_world
    assert T[2, 2] < 0  # board z (out of the face) points back at the camera
    turned = R @ rot_z(np.pi)  # the board seen upside down: origin at the other corner
    assert np.allclose(T[:3, :3], R, atol=1e-6) or np.allclose(T[:3, :3], turned, atol=1e-6)
