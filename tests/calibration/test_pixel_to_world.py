"""Pixel -> world: the exact inverse of projecting world points through a distorted camera."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from roboeye.calibration.pixel_to_world import pixel_depth_to_world, pixel_to_world_plane
from roboeye.camera_model import CameraModel
from roboeye.geometry import (
    invert_transform,
    make_transform,
    rpy_to_matrix,
    transform_points,
)

CAMERA = CameraModel(
    1280, 720, np.array([[900.0, 0, 645.0], [0, 905.0, 355.0], [0, 0, 1]]),
    np.array([0.09, -0.15, 0.001, -0.0005, 0.04]),
)


def _overhead_camera(tilt_rad: float, yaw_rad: float, height_m: float) -> np.ndarray:
    """T_cam_world of a camera above the table looking down, tilted and turned."""
    R_world_cam = rpy_to_matrix(np.pi + tilt_rad, 0.0, yaw_rad)  # z of camera points down
    T_world_cam = make_transform(R_world_cam, [0.1, -0.05, height_m])
    return invert_transform(T_world_cam)


def _visible(points_world: np.ndarray, T_cam_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pixels = CAMERA.project_points(transform_points(T_cam_world, points_world))
    inside = (
        (pixels[:, 0] > 0) & (pixels[:, 0] < CAMERA.width - 1)
        & (pixels[:, 1] > 0) & (pixels[:, 1] < CAMERA.height - 1)
    )
    return points_world[inside], pixels[inside]


@settings(max_examples=40, deadline=None)
@given(
    tilt=st.floats(-0.4, 0.4), yaw=st.floats(-np.pi, np.pi), height=st.floats(0.4, 1.2),
    plane_z=st.floats(-0.05, 0.1), seed=st.integers(0, 2**31 - 1),
)
def test_plane_points_come_back(tilt, yaw, height, plane_z, seed) -> None:
    T_cam_world = _overhead_camera(tilt, yaw, height)
    rng = np.random.default_rng(seed)
    points = np.column_stack([rng.uniform(-0.4, 0.6, (60, 2)), np.full(60, plane_z)])
    points, pixels = _visible(points, T_cam_world)
    back = pixel_to_world_plane(CAMERA, T_cam_world, pixels, plane_z_m=plane_z)
    np.testing.assert_allclose(back, points, atol=1e-7)


@settings(max_examples=40, deadline=None)
@given(tilt=st.floats(-0.4, 0.4), yaw=st.floats(-np.pi, np.pi), seed=st.integers(0, 2**31 - 1))
def test_depth_points_come_back(tilt, yaw, seed) -> None:
    T_cam_world = _overhead_camera(tilt, yaw, 0.9)
    rng = np.random.default_rng(seed)
    points = rng.uniform([-0.3, -0.3, 0.0], [0.3, 0.3, 0.3], (50, 3))
    points, pixels = _visible(points, T_cam_world)
    depth = transform_points(T_cam_world, points)[:, 2]
    back = pixel_depth_to_world(CAMERA, T_cam_world, pixels, depth)
    np.testing.assert_allclose(back, points, atol=1e-7)


def test_a_scalar_depth_applies_to_every_pixel() -> None:
    T_cam_world = _overhead_camera(0.0, 0.0, 0.8)
    back = pixel_depth_to_world(CAMERA, T_cam_world, [[100.0, 100.0], [900.0, 600.0]], 0.8)
    np.testing.assert_allclose(back[:, 2], 0.0, atol=1e-12)  # camera looks straight down


def test_rays_missing_the_plane_are_nan() -> None:
    # Camera 0.5 m up looking horizontally along world +x: the top image rows see the sky.
    R_world_cam = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    T_cam_world = invert_transform(make_transform(R_world_cam, [0, 0, 0.5]))
    out = pixel_to_world_plane(CAMERA, T_cam_world, np.array([[640.0, 10.0], [640.0, 700.0]]))
    assert np.all(np.isnan(out[0]))
    assert out[1, 2] == pytest.approx(0.0)
    assert out[1, 0] > 0.5  # in front of the camera


def test_single_pixel_and_bad_shape() -> None:
    T_cam_world = _overhead_camera(0.0, 0.0, 0.8)
    assert pixel_to_world_plane(CAMERA, T_cam_world, [645.0, 355.0]).shape == (1, 3)
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        pixel_to_world_plane(CAMERA, T_cam_world, np.zeros((3, 3)))
