"""Synthetic calibration data with known answers: camera placements and arm poses that keep a
gripper marker in view and facing the camera. Used by the tests and benchmarks/calibration.py
(which render the same set-ups with roboeye.sim for the end-to-end runs)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from roboeye.calibration.patterns import square_corners
from roboeye.calibration.robot_camera import PoseObservation
from roboeye.camera_model import CameraModel
from roboeye.geometry import (
    invert_transform,
    make_transform,
    rot_z,
    rvec_to_matrix,
    transform_points,
)

Array = NDArray[np.float64]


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


def random_board_poses(
    rng: np.random.Generator, camera: CameraModel, n: int, board_points: Array,
    *, depth_range_m: tuple[float, float] = (0.35, 0.8), max_tilt_rad: float = 0.8,
    margin_px: float = 15.0, max_tries: int = 200,
) -> list[Array]:
    """n poses T_cam_board of a board facing the camera whose points (`board_points`, (N, 3)
    in its frame) all land inside the image, as a careful person takes them: the board centre
    cycles over a 3x3 grid of image cells, the tilt axis turns by the golden angle from view
    to view, and the tilt is 40-100 % of `max_tilt_rad` (tilted views fix the focal length
    and principal point)."""
    centre = board_points.mean(axis=0)
    image_corners = [[0, 0], [camera.width, 0], [0, camera.height], [camera.width, camera.height]]
    radius2 = np.max(np.sum(camera.undistort_to_normalized(image_corners) ** 2, axis=1))
    facing = np.diag([1.0, -1.0, -1.0])  # board z (out of the face) towards the camera
    size = np.array([camera.width, camera.height], dtype=float)
    poses: list[Array] = []
    for k in range(n):
        cell = np.array([k % 3, (k // 3) % 3], dtype=float)
        axis_angle = k * np.pi * (3.0 - np.sqrt(5.0))
        for _ in range(max_tries):
            pixel = (cell + rng.uniform(0.0, 1.0, 2)) / 3.0 * size
            ray = np.append(camera.undistort_to_normalized(pixel)[0], 1.0)
            axis = np.array([np.cos(axis_angle), np.sin(axis_angle), 0.0])
            tilt = rng.uniform(0.4, 1.0) * max_tilt_rad * axis
            R = rvec_to_matrix(tilt) @ facing @ rot_z(rng.uniform(-0.4, 0.4))
            T_cam_board = make_transform(R, ray * rng.uniform(*depth_range_m) - R @ centre)
            if _board_in_view(camera, T_cam_board, board_points, radius2, margin_px):
                poses.append(T_cam_board)
                break
        else:
            raise RuntimeError(f"no board pose {k} fits in the image: a smaller board?")
    return poses


def _board_in_view(
    camera: CameraModel, T_cam_board: Array, board_points: Array, radius2: float,
    margin_px: float,
) -> bool:
    cam_points = transform_points(T_cam_board, board_points)
    if np.any(cam_points[:, 2] < 0.1):
        return False
    xy = cam_points[:, :2] / cam_points[:, 2:]
    if np.any(np.sum(xy**2, axis=1) > radius2):  # outside the lens model's valid range
        return False
    uv = camera.project_points(cam_points)
    return bool(uv.min() > margin_px and np.all(uv[:, 0] < camera.width - margin_px)
                and np.all(uv[:, 1] < camera.height - margin_px))


def wrist_observations(
    camera: CameraModel, fk: Callable[[Array], Array], T_gripper_cam: Array,
    T_robot_target: Array, target_points: Array, rng: np.random.Generator, n: int,
    lower_rad: Array, upper_rad: Array, noise_px: float, *, margin_px: float = 10.0,
) -> list[PoseObservation]:
    """n observations of a target fixed in the robot frame by a camera on the gripper: the
    pose that sees the target most centrally among random ones, then poses around it."""

    def seen(Q: Array) -> tuple[Array, Array]:
        T_cam_target = invert_transform(T_gripper_cam) @ np.linalg.inv(fk(Q)) @ T_robot_target
        points_cam = np.einsum("nij,kj->nki", T_cam_target[:, :3, :3], target_points)
        points_cam += T_cam_target[:, None, :3, 3]
        xy = points_cam[..., :2] / np.maximum(points_cam[..., 2:], 1e-9)
        spread = np.where(np.all(points_cam[..., 2] > 0.08, axis=1),
                          np.abs(xy).max(axis=(1, 2)), np.inf)
        return points_cam, spread

    Q = rng.uniform(lower_rad, upper_rad, (20000, len(lower_rad)))
    q_look = Q[np.argmin(seen(Q)[1])]
    Q = np.clip(q_look + rng.normal(0, 0.15, (4000, len(lower_rad))), lower_rad, upper_rad)
    points_cam, spread = seen(Q)
    size = np.array([camera.width, camera.height]) - margin_px
    observations: list[PoseObservation] = []
    for q, points in zip(Q[np.isfinite(spread)], points_cam[np.isfinite(spread)], strict=True):
        pixels = camera.project_points(points)
        if np.all((pixels > margin_px) & (pixels < size)):
            noisy = pixels + rng.normal(0.0, noise_px, pixels.shape)
            observations.append(PoseObservation(q, target_points, noisy))
            if len(observations) == n:
                return observations
    raise RuntimeError(f"only {len(observations)} wrist-camera poses see the target")
