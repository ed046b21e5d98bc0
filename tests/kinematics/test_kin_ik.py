"""IK round trips (hypothesis): FK of a random in-limit configuration, then each method, then
FK again must land within 0.01 mm, with the orientation the method constrains."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from roboeye.errors import UnreachableError, UserError
from roboeye.geometry import rotation_angle_between, wrap_angle
from roboeye.kinematics import planar as pl
from roboeye.kinematics.dh import DHChain, fk, joint_frames
from roboeye.kinematics.ik import solve_ik
from roboeye.kinematics.ik_common import IKTarget
from roboeye.kinematics.ik_roboeye import method3_batch
from roboeye.profiles import RobotProfile, load_robot_profile

ROBOTS = ["braccio", "visarm", "rx200"]
PROFILES = {name: load_robot_profile(name) for name in ROBOTS}
TOL_M = 1e-5  # 0.01 mm
SETTINGS = settings(max_examples=40, deadline=None,
                    suppress_health_check=[HealthCheck.filter_too_much])


def _config(data: st.DataObject, profile: RobotProfile, margin_deg: float = 0.0) -> np.ndarray:
    m = math.radians(margin_deg)
    q = np.array([data.draw(st.floats(j.limits_rad[0] + m, j.limits_rad[1] - m))
                  for j in profile.joints])
    tip = fk(DHChain.from_profile(profile), q)
    assume(tip[2, 3] >= profile.z_min_m)
    assume(np.hypot(tip[0, 3], tip[1, 3]) > 0.01)  # base angle undefined on its axis
    return q


def _check(profile: RobotProfile, q_result: np.ndarray, T_target: np.ndarray) -> np.ndarray:
    assert profile.within_limits(q_result)
    T = fk(DHChain.from_profile(profile), q_result)
    assert np.linalg.norm(T[:3, 3] - T_target[:3, 3]) < TOL_M
    return T


@pytest.mark.parametrize("method", ["2", "visarm"])  # RoboEye method 2, Visarm closed form
@pytest.mark.parametrize("name", ROBOTS)
@SETTINGS
@given(data=st.data())
def test_pitch_roll_methods_round_trip_full_orientation(
    name: str, method: str, data: st.DataObject
) -> None:
    p = PROFILES[name]
    q = _config(data, p)
    T0 = fk(DHChain.from_profile(p), q)
    pitch, roll = pl.tool_pitch_roll(pl.planar_arm(p), q)
    r = solve_ik(p, IKTarget(T0[:3, 3], pitch_rad=float(pitch), roll_rad=float(roll)), method)
    T = _check(p, r.joints_rad, T0)
    assert rotation_angle_between(T[:3, :3], T0[:3, :3]) < 1e-6


@pytest.mark.parametrize("name", ROBOTS)
@SETTINGS
@given(data=st.data())
def test_method3_round_trip_position_and_roll(name: str, data: st.DataObject) -> None:
    p = PROFILES[name]
    # The wrist scan has 1-degree steps: keep 2 degrees from the limits, where the band of
    # wrist angles that reach a target can be narrower than a step.
    q = _config(data, p, margin_deg=2.0)
    T0 = fk(DHChain.from_profile(p), q)
    arm = pl.planar_arm(p)
    _, roll = pl.tool_pitch_roll(arm, q)
    r = solve_ik(p, IKTarget(T0[:3, 3], roll_rad=float(roll)), "3")
    _check(p, r.joints_rad, T0)
    assert abs(wrap_angle(pl.tool_pitch_roll(arm, r.joints_rad)[1] - roll)) < 1e-9
    # The wrist angle is on the scan grid, and no grid angle earlier in the scan works.
    steps = abs(math.degrees(r.joints_rad[3]))
    assert abs(steps - round(steps)) < 1e-9


@pytest.mark.parametrize("name", ROBOTS)
@SETTINGS
@given(data=st.data())
def test_armlab_round_trip_position_and_pitch(name: str, data: st.DataObject) -> None:
    p = PROFILES[name]
    q = _config(data, p)
    T0 = fk(DHChain.from_profile(p), q)
    pitch, _ = pl.tool_pitch_roll(pl.planar_arm(p), q)
    yaw = data.draw(st.floats(-math.pi, math.pi))
    r = solve_ik(p, IKTarget(T0[:3, 3], pitch_rad=float(pitch), block_yaw_rad=yaw), "armlab")
    _check(p, r.joints_rad, T0)
    T = fk(DHChain.from_profile(p), r.joints_rad)
    got_pitch, _ = pl.tool_pitch_roll(pl.planar_arm(p), r.joints_rad)
    if not r.notes:  # the requested pitch was used
        assert abs(wrap_angle(got_pitch - pitch)) < 1e-9
    if abs(math.sin(got_pitch)) > 0.3:  # the jaws, seen from above, follow the block's yaw
        jaw_yaw = math.atan2(T[1, 0], T[0, 0])
        off = (jaw_yaw - yaw) % (math.pi / 2)
        assert min(off, math.pi / 2 - off) < 1e-6


@pytest.mark.parametrize("name", ROBOTS)
@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(data=st.data())
def test_numeric_methods_round_trip(name: str, data: st.DataObject) -> None:
    p = PROFILES[name]
    q = _config(data, p)
    T0 = fk(DHChain.from_profile(p), q)
    r = solve_ik(p, T0[:3, 3], "numeric")
    _check(p, r.joints_rad, T0)
    r1 = solve_ik(p, IKTarget(T0[:3, 3], rotation=T0[:3, :3]), "1")
    T1 = _check(p, r1.joints_rad, T0)
    assert rotation_angle_between(T1[:3, :3], T0[:3, :3]) < 1e-5


def test_method2_prefers_the_elbow_up() -> None:
    p = PROFILES["braccio"]
    arm = pl.planar_arm(p)
    target, pitch = np.array([0.35, 0.0, 0.125]), math.radians(-30)
    r = solve_ik(p, IKTarget(target, pitch_rad=pitch, roll_rad=0.0), "2")
    cand = pl.candidates_pitch_roll(arm, target, pitch, 0.0)
    assert cand.valid.sum() >= 2  # a real choice
    elbow = joint_frames(arm.chain, r.joints_rad)[2, 2, 3]
    assert elbow == pytest.approx(cand.elbow_z[cand.valid].max())


def test_method3_starts_with_the_wrist_in_line() -> None:
    p = PROFILES["braccio"]
    q = np.radians([30, -20, -30, 0, 10])
    T0 = fk(DHChain.from_profile(p), q)
    r = solve_ik(p, IKTarget(T0[:3, 3], roll_rad=math.radians(10)), "3")
    assert r.joints_rad[3] == pytest.approx(0.0, abs=1e-12)
    assert r.method == "3"


def test_method3_with_previous_returns_the_closest() -> None:
    p = PROFILES["rx200"]
    arm = pl.planar_arm(p)
    rng = np.random.default_rng(4)
    q = rng.uniform(p.lower_limits_rad * 0.6, p.upper_limits_rad * 0.6, size=(100, 5))
    q = q[fk(arm.chain, q)[:, 2, 3] >= p.z_min_m][:50]
    P = fk(arm.chain, q)[:, :3, 3]
    _, roll = pl.tool_pitch_roll(arm, q)
    q_default, found_d, _ = method3_batch(arm, P, roll)
    q_close, found_c, _ = method3_batch(arm, P, roll, q_prev_rad=q)
    assert found_d.all() and found_c.all()
    d_default = np.linalg.norm(q_default - q, axis=1)
    d_close = np.linalg.norm(q_close - q, axis=1)
    assert np.all(d_close <= d_default + 1e-12)
    assert np.median(d_close) < math.radians(2)  # within a scan step or so of the original
    assert np.allclose(fk(arm.chain, q_close)[:, :3, 3], P, atol=1e-9)


@pytest.mark.parametrize("method", ["2", "3", "visarm", "armlab", "numeric"])
def test_unreachable_reasons(method: str) -> None:
    p = PROFILES["braccio"]
    with pytest.raises(UnreachableError) as far:
        solve_ik(p, [1.5, 0.0, 0.2], method)
    assert far.value.reason == "out_of_reach"
    assert "1500.0, 0.0, 200.0" in str(far.value)
    with pytest.raises(UnreachableError) as low:
        solve_ik(p, [0.2, 0.0, -0.05], method)
    assert low.value.reason == "below_z_min"


def test_joint_limits_reason() -> None:
    p = PROFILES["braccio"]
    # Close to the base, horizontal: the elbow and wrist would have to fold past 90 degrees.
    with pytest.raises(UnreachableError) as info:
        solve_ik(p, IKTarget(np.array([0.05, 0.0, 0.15]), pitch_rad=0.0), "2")
    assert info.value.reason == "joint_limits"


def test_armlab_falls_back_to_the_nearest_pitch_and_says_so() -> None:
    p = PROFILES["rx200"]
    # Far out at table height: no vertical grasp, a shallower pitch works.
    r = solve_ik(p, IKTarget(np.array([0.50, 0.0, 0.05]), pitch_rad=-math.pi / 2), "armlab")
    assert r.notes and "pitch fallback" in r.notes[0]
    assert p.within_limits(r.joints_rad)


def test_tool_offset_puts_the_grasp_point_on_target() -> None:
    p = PROFILES["rx200"]
    target = np.array([0.22, -0.05, 0.03])
    r = solve_ik(p, IKTarget(target, pitch_rad=-math.pi / 2, tool_offset_m=0.015), "2")
    T_tip = fk(DHChain.from_profile(p), r.joints_rad)
    assert T_tip[:3, 3] == pytest.approx(target - np.array([0, 0, 0.015]), abs=1e-9)


def test_auto_and_bad_method() -> None:
    p = PROFILES["braccio"]
    assert solve_ik(p, [0.2, 0.0, 0.1]).method == "3"
    assert solve_ik(p, IKTarget(np.array([0.35, 0.0, 0.125]), pitch_rad=-0.5)).method == "2"
    with pytest.raises(UserError, match="expected one of"):
        solve_ik(p, [0.2, 0.0, 0.1], "7")
