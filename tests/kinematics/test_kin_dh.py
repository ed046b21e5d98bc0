"""Forward kinematics against roboticstoolbox's DHRobot, the known poses, and the Jacobian."""

from __future__ import annotations

import numpy as np
import pytest
import roboticstoolbox as rtb
from hypothesis import given, settings
from hypothesis import strategies as st

from roboeye.kinematics.dh import (
    DHChain,
    fk,
    is_singular,
    jacobian,
    joint_frames,
    manipulability,
)
from roboeye.profiles import load_robot_profile, servo_deg_to_joints

ROBOTS = ["braccio", "visarm", "rx200"]


def _oracle(name: str) -> rtb.DHRobot:
    p = load_robot_profile(name)
    return rtb.DHRobot(
        [
            rtb.RevoluteDH(a=j.a_m, d=j.d_m, alpha=j.alpha_rad, offset=j.theta_offset_rad)
            for j in p.joints
        ]
    )


@pytest.mark.parametrize("name", ROBOTS)
def test_fk_matches_roboticstoolbox(name: str) -> None:
    p = load_robot_profile(name)
    chain = DHChain.from_profile(p)
    robot = _oracle(name)
    rng = np.random.default_rng(7)
    q = rng.uniform(p.lower_limits_rad, p.upper_limits_rad, size=(300, p.n_joints))
    ours = fk(chain, q)
    for qi, T in zip(q, ours, strict=True):
        ref = robot.fkine(qi).A
        assert np.max(np.abs(T[:3, 3] - ref[:3, 3])) * 1000 < 1e-6  # mm
        assert np.allclose(T[:3, :3], ref[:3, :3], atol=1e-12)
    # The batch and the single evaluation agree.
    assert np.allclose(fk(chain, q[0]), ours[0])


@pytest.mark.parametrize("name", ROBOTS)
def test_jacobian_matches_roboticstoolbox_and_differences(name: str) -> None:
    p = load_robot_profile(name)
    chain = DHChain.from_profile(p)
    robot = _oracle(name)
    rng = np.random.default_rng(3)
    for q in rng.uniform(p.lower_limits_rad, p.upper_limits_rad, size=(20, p.n_joints)):
        J = jacobian(chain, q)
        assert np.allclose(J, robot.jacob0(q), atol=1e-10)
        # Linear part against central differences of the tip position.
        eps = 1e-6
        for i in range(p.n_joints):
            dq = np.zeros(p.n_joints)
            dq[i] = eps
            diff = (fk(chain, q + dq)[:3, 3] - fk(chain, q - dq)[:3, 3]) / (2 * eps)
            assert np.allclose(J[:3, i], diff, atol=1e-7)


def test_rx200_home_position() -> None:
    chain = DHChain.from_profile(load_robot_profile("rx200"))
    T = fk(chain, np.zeros(5))
    assert T[:3, 3] * 1000 == pytest.approx([408.575, 0.0, 304.57], abs=1e-6)


def test_braccio_all_servos_90_points_straight_up() -> None:
    p = load_robot_profile("braccio")
    chain = DHChain.from_profile(p)
    frames = joint_frames(chain, servo_deg_to_joints(p, [90] * 5))
    tip = frames[-1]
    assert tip[:3, 3] * 1000 == pytest.approx([0, 0, 516], abs=1e-9)
    assert tip[:3, 2] == pytest.approx([0, 0, 1], abs=1e-12)  # approach axis up
    # Every joint origin on the vertical axis, rising.
    heights = frames[:, 2, 3] * 1000
    assert np.allclose(frames[:, :2, 3], 0, atol=1e-12)
    assert heights == pytest.approx([0, 71, 196, 321, 321, 516])


def test_tool_offset_moves_tip_back_along_approach() -> None:
    p = load_robot_profile("braccio")
    q = np.radians([10, -20, 30, -40, 15])
    T = fk(DHChain.from_profile(p), q)
    T_off = fk(DHChain.from_profile(p, tool_offset_m=0.02), q)
    assert np.allclose(T_off[:3, 3], T[:3, 3] - 0.02 * T[:3, 2])


@settings(max_examples=40, deadline=None)
@given(st.floats(-1.2, 1.2), st.floats(-1.2, 1.2))
def test_straight_arm_is_singular_bent_arm_is_not(q1: float, q5: float) -> None:
    p = load_robot_profile("braccio")
    chain = DHChain.from_profile(p)
    # Straight up: base and wrist-roll axes coincide (rank 4), whatever q1 and q5.
    straight = np.array([q1, 0.0, 0.0, 0.0, q5])
    assert is_singular(chain, straight, length_scale_m=0.4)
    assert manipulability(chain, straight, 0.4) < 1e-12
    bent = np.array([q1, -0.5, 0.8, 0.6, q5])
    assert not is_singular(chain, bent, length_scale_m=0.4)
    assert np.linalg.matrix_rank(jacobian(chain, bent)) == 5
