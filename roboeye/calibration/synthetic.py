"""Synthetic calibration data with known answers: camera placements and arm poses that keep a
gripper marker in view and facing the camera. Used by the tests and benchmarks/calibration.py
(which render the same set-ups with roboeye.sim for the end-to-end runs)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from roboeye.calibration.patterns import square_corners
from roboeye.calibration.robot_camera import PoseObservation
from roboeye.camera_model import CameraModel
from roboeye.geometry import invert_transform, make_transform, transform_points

Array = NDArray[np.float64]


def look_at(eye_world: ArrayLike, target_world: ArrayLike, up_world: ArrayLike = (0, 0, 1)
            ) -> Array:
    """T_cam_world of a camera at `eye_world` looking at `target_world` (OpenCV axes)."""
    eye = np.asarray(eye_world, dtype=float)
    z = np.asarray(target_world, dtype=float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up_world, dtype=float))
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return invert_transform(make_transform(np.column_stack([x, y, z]), eye))


@dataclass(frozen=True)
class ArmRig:
    """A fixed camera watching an arm that carries a square marker on its gripper."""

    camera: CameraModel
    T_cam_robot: Array
    T_gripper_marker: Array
    marker_length_m: float
    fk: Callable[[Array], Array]  # T_robot_gripper (N, 4, 4) of (N, n) joint angles

    def marker_pixels(self, joints_rad: Array) -> tuple[Array, Array]:
        """Pixels (N, 4, 2) of the marker corners and the cosine between the marker normal
        and the direction to the camera (> 0: the face is visible), per pose."""
        T_cam_marker = self.T_cam_robot @ self.fk(joints_rad) @ self.T_gripper_marker
        corners = square_corners(self.marker_length_m)
        pixels = np.array([self.camera.project_points(transform_points(T, corners))
                           for T in T_cam_marker])
        normals = T_cam_marker[:, :3, 2]
        to_camera = -T_cam_marker[:, :3, 3]
        facing = np.sum(normals * to_camera, axis=1) / np.linalg.norm(to_camera, axis=1)
        return pixels, facing


def visible_poses(
    rig: ArmRig, rng: np.random.Generator, n: int, lower_rad: Array, upper_rad: Array,
    *, min_facing: float = 0.35, margin_px: float = 20.0, max_tries: int = 20000,
) -> Array:
    """n random joint vectors (n, dof) in the limits whose marker is inside the image and
    faces the camera at least `min_facing` (cosine)."""
    found: list[Array] = []
    for _ in range(max_tries // 200):
        Q = rng.uniform(lower_rad, upper_rad, (200, len(lower_rad)))
        pixels, facing = rig.marker_pixels(Q)
        inside = np.all(
            (pixels[..., 0] > margin_px) & (pixels[..., 0] < rig.camera.width - margin_px)
            & (pixels[..., 1] > margin_px) & (pixels[..., 1] < rig.camera.height - margin_px),
            axis=1,
        )
        found.extend(Q[inside & (facing > min_facing)])
        if len(found) >= n:
            return np.array(found[:n])
    raise RuntimeError(f"only {len(found)} visible poses found; move the camera")


def noisy_observations(
    rig: ArmRig, joints_rad: Array, rng: np.random.Generator, noise_px: float
) -> list[PoseObservation]:
    """Observations of the gripper marker with Gaussian corner noise."""
    pixels, _ = rig.marker_pixels(joints_rad)
    corners = square_corners(rig.marker_length_m)
    return [
        PoseObservation(q, corners, px + rng.normal(0.0, noise_px, px.shape))
        for q, px in zip(joints_rad, pixels, strict=True)
    ]
