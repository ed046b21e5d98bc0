"""Simulated marker detections: true corners + pixel noise, then OpenCV's planar PnP.

For long tracking sequences where rendering every frame is too slow: the pose, the
reprojection error and the second planar solution come from the same `solvePnPGeneric`
(IPPE_SQUARE) call a real detector makes, so flips and depth noise behave as in real frames.
The corner noise should be taken from real detections on rendered frames (benchmarks do).
"""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
from numpy.typing import NDArray

from roboeye.camera_model import CameraModel
from roboeye.geometry import transform_points

Array = NDArray[np.float64]


def marker_object_points(length_m: float) -> Array:
    """Corners TL, TR, BR, BL in the marker frame (OpenCV's IPPE_SQUARE order)."""
    h = length_m / 2.0
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


def solve_marker_pose(
    camera: CameraModel, corners_px: Array, length_m: float, marker_id: int
) -> SimpleNamespace:
    """A detection-like record (MarkerDetection fields) from four corner pixels."""
    ok, rvecs, tvecs, errors = cv2.solvePnPGeneric(
        marker_object_points(length_m),
        corners_px.reshape(4, 1, 2).astype(np.float64),
        camera.K,
        camera.dist,
        flags=cv2.SOLVEPNP_IPPE_SQUARE,
    )
    if not ok:
        return SimpleNamespace(
            marker_id=marker_id,
            corners_px=corners_px,
            rvec=None,
            tvec=None,
            reprojection_error_px=None,
            alternative=None,
        )
    errors = np.asarray(errors, dtype=float).reshape(-1)
    alternative = None
    if len(rvecs) > 1:
        alternative = (rvecs[1].reshape(3), tvecs[1].reshape(3), float(errors[1]))
    return SimpleNamespace(
        marker_id=marker_id,
        corners_px=corners_px,
        rvec=rvecs[0].reshape(3),
        tvec=tvecs[0].reshape(3),
        reprojection_error_px=float(errors[0]),
        alternative=alternative,
    )


def simulate_marker_detection(
    camera: CameraModel,
    T_cam_marker: Array,
    length_m: float,
    sigma_px: float,
    rng: np.random.Generator,
    marker_id: int = 0,
) -> SimpleNamespace:
    """Project the corners, add Gaussian pixel noise, and solve the pose as a detector does."""
    corners_cam = transform_points(T_cam_marker, marker_object_points(length_m))
    corners_px = camera.project_points(corners_cam) + rng.normal(0.0, sigma_px, (4, 2))
    return solve_marker_pose(camera, corners_px, length_m, marker_id)
