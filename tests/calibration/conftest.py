"""A simulated arm with a gripper marker, shared by the calibration tests."""

from __future__ import annotations

import pytest

from roboeye.calibration.synthetic import ArmRig
from roboeye.geometry import look_at, make_transform, rpy_to_matrix
from roboeye.kinematics.dh import DHChain, fk
from roboeye.profiles import load_robot_profile

from .rendered import make_camera


@pytest.fixture(scope="session")
def braccio_rig() -> tuple[ArmRig, object]:
    """A 1280x720 camera 0.7 m from a Braccio carrying a 40 mm marker on its gripper."""
    profile = load_robot_profile("braccio")
    chain = DHChain.from_profile(profile)
    camera = make_camera(1280, 720)
    T_cam_robot = look_at([0.5, -0.42, 0.42], [0.0, 0.0, 0.2])
    T_gripper_marker = make_transform(rpy_to_matrix(0.2, -0.15, 0.4), [0.01, 0.015, -0.03])
    rig = ArmRig(camera, T_cam_robot, T_gripper_marker, 0.04, lambda Q: fk(chain, Q))
    return rig, profile
