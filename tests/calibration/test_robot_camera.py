"""Robot-camera calibration on a simulated Braccio: 20 poses, 0.3 px corner noise."""

from __future__ import annotations

import numpy as np
import pytest

from roboeye.calibration.patterns import square_corners
from roboeye.calibration.robot_camera import (
    calibrate_robot_camera,
    closed_form,
    manual_robot_world,
)
from roboeye.calibration.synthetic import (
    noisy_observations,
    visible_poses,
    wrist_observations,
)
from roboeye.errors import UserError
from roboeye.geometry import (
    invert_transform,
    make_transform,
    rotation_angle_between,
    rpy_to_matrix,
    transform_points,
)


def _pose_error(T, T_true) -> tuple[float, float]:
    return (np.linalg.norm(T[:3, 3] - T_true[:3, 3]) * 1e3,
            np.degrees(rotation_angle_between(T[:3, :3], T_true[:3, :3])))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fixed_camera_recovers_T_robot_world(braccio_rig, seed) -> None:
    rig, profile = braccio_rig
    rng = np.random.default_rng(seed)
    Q = visible_poses(rig, rng, 20, profile.lower_limits_rad, profile.upper_limits_rad)
    observations = noisy_observations(rig, Q, rng, 0.3)
    T_robot_world = make_transform(rpy_to_matrix(0, 0, 0.3), [0.12, -0.2, 0.0])
    T_cam_world = rig.T_cam_robot @ T_robot_world
    result = calibrate_robot_camera(rig.camera, observations, rig.fk)
    moved_mm, turned_deg = _pose_error(invert_transform(result.A) @ T_cam_world, T_robot_world)
    assert moved_mm < 2.0 and turned_deg < 0.2
    marker_mm, marker_deg = _pose_error(result.B, rig.T_gripper_marker)
    assert marker_mm < 2.0 and marker_deg < 0.5
    assert result.rms_px < 0.5 < result.initial_rms_px  # 0.3 px per axis = 0.42 px RMS
    assert result.per_pose_rms_px.shape == (20,)


def test_wrist_camera_recovers_T_gripper_cam(braccio_rig) -> None:
    rig, profile = braccio_rig
    camera = rig.camera
    T_gripper_cam = make_transform(rpy_to_matrix(0.05, -0.04, 1.5), [0.03, -0.01, -0.06])
    # A board standing 0.5 m in front of the robot, its face towards the robot.
    T_robot_target = make_transform(rpy_to_matrix(np.pi / 2, 0, -np.pi / 2), [0.5, 0.02, 0.25])
    corners = np.array([[x, y, 0.0] for x in (-0.12, 0.0, 0.12) for y in (-0.08, 0.08)])
    corners = np.vstack([corners, square_corners(0.05)])
    observations = wrist_observations(
        camera, rig.fk, T_gripper_cam, T_robot_target, corners, np.random.default_rng(5), 20,
        profile.lower_limits_rad, profile.upper_limits_rad, 0.3)
    result = calibrate_robot_camera(camera, observations, rig.fk, "wrist")
    moved_mm, turned_deg = _pose_error(invert_transform(result.A), T_gripper_cam)
    assert moved_mm < 2.0 and turned_deg < 0.3
    target_mm, _ = _pose_error(result.B, T_robot_target)
    assert target_mm < 2.0


def test_refinement_beats_the_closed_form(braccio_rig) -> None:
    rig, profile = braccio_rig
    rng = np.random.default_rng(9)
    Q = visible_poses(rig, rng, 20, profile.lower_limits_rad, profile.upper_limits_rad)
    observations = noisy_observations(rig, Q, rng, 0.3)
    A, _ = closed_form(rig.camera, observations, rig.fk)
    assert _pose_error(A, rig.T_cam_robot)[0] > _pose_error(
        calibrate_robot_camera(rig.camera, observations, rig.fk).A, rig.T_cam_robot)[0]


def test_too_few_poses_is_a_user_error(braccio_rig) -> None:
    rig, profile = braccio_rig
    rng = np.random.default_rng(0)
    Q = visible_poses(rig, rng, 4, profile.lower_limits_rad, profile.upper_limits_rad)
    with pytest.raises(UserError, match="4 usable poses, at least 5"):
        calibrate_robot_camera(rig.camera, noisy_observations(rig, Q, rng, 0.3), rig.fk)
    with pytest.raises(UserError, match="mount 'hand'"):
        calibrate_robot_camera(rig.camera, noisy_observations(rig, Q, rng, 0.3), rig.fk, "hand")


def test_manual_method_maps_the_board_origin_to_the_measured_point() -> None:
    T_robot_world = manual_robot_world([0.2, -0.1, 0.0], np.pi / 2)
    np.testing.assert_allclose(transform_points(T_robot_world, [0, 0, 0]), [0.2, -0.1, 0.0])
    np.testing.assert_allclose(transform_points(T_robot_world, [1, 0, 0]), [0.2, 0.9, 0.0],
                               atol=1e-12)
