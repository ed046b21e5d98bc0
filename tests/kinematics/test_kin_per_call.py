"""The per-call IK paths (floats, planar_one) against the batch implementations (numpy): the
same joints within 1e-9 rad, the same found/unreachable outcome and the same reason, on
random targets (reachable ones from FK of random configurations, and random points that are
often not), with and without a tool offset."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from roboeye.errors import UnreachableError
from roboeye.kinematics import planar as pl
from roboeye.kinematics import planar_one as one
from roboeye.kinematics.dh import DHChain, fk, tip_position
from roboeye.kinematics.ik import solve_ik
from roboeye.kinematics.ik_armlab import armlab_batch
from roboeye.kinematics.ik_common import IKResult, IKTarget, reason_name
from roboeye.kinematics.ik_roboeye import (
    SCAN_STEP_RAD,
    _coarse_to_fine,
    _scan_deltas,
    method2_batch,
    method3_batch,
)
from roboeye.kinematics.ik_visarm import visarm_batch
from roboeye.profiles import RobotProfile, load_robot_profile

ROBOTS = ["braccio", "visarm", "rx200"]
PROFILES = {name: load_robot_profile(name) for name in ROBOTS}
SETTINGS = settings(max_examples=60, deadline=None)
ANGLE = st.floats(-math.pi, math.pi)
ROLL = st.one_of(st.none(), ANGLE)  # None: a free roll, every base branch


def _config(data: st.DataObject, profile: RobotProfile) -> np.ndarray:
    return np.array([data.draw(st.floats(*j.limits_rad)) for j in profile.joints])


def _position(data: st.DataObject, profile: RobotProfile, tool_offset_m: float) -> np.ndarray:
    """A reachable target (FK of a random configuration) or a random point in a box around
    the arm, above z_min (below it both paths stop at the same z check)."""
    if data.draw(st.booleans(), label="reachable"):
        p = fk(pl.planar_arm(profile, tool_offset_m).chain, _config(data, profile))[:3, 3]
    else:
        r = st.floats(-0.6, 0.6)
        p = np.array([data.draw(r), data.draw(r), data.draw(st.floats(-0.2, 0.6))])
    p[2] = max(p[2], profile.z_min_m)
    return p


def _outcome(profile: RobotProfile, target: IKTarget, method: str,
             q_prev: np.ndarray | None = None) -> IKResult | str:
    try:
        return solve_ik(profile, target, method, q_prev)
    except UnreachableError as error:
        return error.reason


def _agree(got: IKResult | str, q: np.ndarray, found: bool, reason: int) -> None:
    if not found:
        assert got == reason_name(reason)
    elif isinstance(got, str):  # found, but the final FK check refused it
        assert got == "out_of_reach"
    else:
        assert np.max(np.abs(got.joints_rad - q)) <= 1e-9


def _batch_roll(roll: float | None) -> list[float] | None:
    return None if roll is None else [roll]


def _draw(data: st.DataObject) -> tuple[RobotProfile, float, np.ndarray]:
    profile = PROFILES[data.draw(st.sampled_from(ROBOTS))]
    offset = data.draw(st.sampled_from([0.0, 0.015]))
    return profile, offset, _position(data, profile, offset)


@SETTINGS
@given(data=st.data(), pitch=ANGLE, roll=ROLL)
def test_method2_per_call_equals_batch(data: st.DataObject, pitch: float,
                                       roll: float | None) -> None:
    profile, offset, P = _draw(data)
    arm = pl.planar_arm(profile, offset)
    q, found, reason = method2_batch(arm, P[None], [pitch], _batch_roll(roll))
    got = _outcome(profile, IKTarget(P, pitch_rad=pitch, roll_rad=roll, tool_offset_m=offset),
                   "2")
    _agree(got, q[0], found[0], reason[0])


@SETTINGS
@given(data=st.data(), pitch=ANGLE, roll=ROLL, with_prev=st.booleans())
def test_visarm_per_call_equals_batch(data: st.DataObject, pitch: float, roll: float | None,
                                      with_prev: bool) -> None:
    profile, offset, P = _draw(data)
    arm = pl.planar_arm(profile, offset)
    prev = _config(data, profile) if with_prev else None
    q, found, reason = visarm_batch(arm, P[None], [pitch], _batch_roll(roll),
                                    None if prev is None else prev[None])
    target = IKTarget(P, pitch_rad=pitch, roll_rad=roll, tool_offset_m=offset)
    _agree(_outcome(profile, target, "visarm", prev), q[0], found[0], reason[0])


@SETTINGS
@given(data=st.data(), pitch=ANGLE, yaw=ANGLE)
def test_armlab_per_call_equals_batch(data: st.DataObject, pitch: float, yaw: float) -> None:
    profile, offset, P = _draw(data)
    arm = pl.planar_arm(profile, offset)
    q, found, reason, used = armlab_batch(arm, P[None], [-pitch], [yaw])
    target = IKTarget(P, pitch_rad=pitch, block_yaw_rad=yaw, tool_offset_m=offset)
    got = _outcome(profile, target, "armlab")
    _agree(got, q[0], found[0], reason[0])
    if isinstance(got, IKResult):
        assert bool(got.notes) == (abs(used[0] - pitch) > 1e-12)


@settings(max_examples=40, deadline=None)
@given(data=st.data(), roll=ROLL)
def test_method3_per_call_equals_batch(data: st.DataObject, roll: float | None) -> None:
    profile, offset, P = _draw(data)
    arm = pl.planar_arm(profile, offset)
    q, found, reason = method3_batch(arm, P[None], _batch_roll(roll))
    got = _outcome(profile, IKTarget(P, roll_rad=roll, tool_offset_m=offset), "3")
    _agree(got, q[0], found[0], reason[0])
    if isinstance(got, IKResult) and roll is None:
        assert got.joints_rad[4] == arm.free_q5
        assert got.notes[1] == f"roll free, wrist roll at {math.degrees(arm.free_q5):.1f} deg"
    if isinstance(got, IKResult) and math.hypot(P[0], P[1]) > 1e-6:  # pitch defined
        pitch, _ = pl.tool_pitch_roll(arm, got.joints_rad)
        note = got.notes[0]
        value = note.removeprefix("pitch ").removesuffix(" deg")
        assert note == f"pitch {value} deg" and value != "-0.0"
        assert abs(float(value) - math.degrees(float(pitch))) <= 0.05 + 1e-9  # to rounding


@settings(max_examples=40, deadline=None)
@given(data=st.data(), roll=ROLL, near=st.booleans())
def test_method3_closest_per_call_equals_batch(data: st.DataObject, roll: float | None,
                                               near: bool) -> None:
    """With a previous configuration: near the target's own (a planner's next keypoint, the
    pruned per-call search) or anywhere (mostly the vectorised scan)."""
    profile = PROFILES[data.draw(st.sampled_from(ROBOTS))]
    offset = data.draw(st.sampled_from([0.0, 0.015]))
    arm = pl.planar_arm(profile, offset)
    q0 = _config(data, profile)
    P = fk(arm.chain, q0)[:3, 3]
    if P[2] < profile.z_min_m:
        P = _position(data, profile, offset)
    noise = np.array([data.draw(st.floats(-0.2, 0.2)) for _ in range(5)])
    prev = q0 + noise if near else _config(data, profile)
    q, found, reason = method3_batch(arm, P[None], _batch_roll(roll), prev[None])
    got = _outcome(profile, IKTarget(P, roll_rad=roll, tool_offset_m=offset), "3", prev)
    _agree(got, q[0], found[0], reason[0])


@pytest.mark.parametrize("name", ROBOTS)
@SETTINGS
@given(data=st.data())
def test_float_helpers_equal_their_numpy_versions(name: str, data: st.DataObject) -> None:
    profile = PROFILES[name]
    arm = pl.planar_arm(profile, data.draw(st.sampled_from([0.0, 0.02])))
    q = _config(data, profile)
    T = fk(arm.chain, q)
    assert np.allclose(tip_position(arm.chain, q.tolist()), T[:3, 3], rtol=0, atol=1e-12)
    assert np.allclose(tip_position(DHChain.from_profile(profile), q.tolist()),
                       fk(DHChain.from_profile(profile), q)[:3, 3], rtol=0, atol=1e-12)
    pitch, _ = pl.tool_pitch_roll(arm, q)
    if np.hypot(T[0, 3], T[1, 3]) > 1e-6:  # the radial direction is defined
        got = one.tool_pitch(one.floats(arm), q.tolist(), T[:3, 3].tolist())
        assert abs(math.remainder(got - float(pitch), 2 * math.pi)) <= 1e-9
    yaw, pitch_t = data.draw(ANGLE), data.draw(ANGLE)
    symmetry = data.draw(st.sampled_from([math.pi / 2, math.pi, 2 * math.pi / 3, 2 * math.pi]))
    expected = float(pl.roll_for_jaw_yaw(arm, T[:3, 3], pitch_t, yaw, symmetry))
    got_roll = one.jaw_roll(one.floats(arm), T[:3, 3].tolist(), pitch_t, yaw, symmetry)
    assert got_roll == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize("free", [False, True])
@pytest.mark.parametrize("name", ROBOTS)
def test_method3_per_call_equals_batch_on_many_reachable_targets(name: str, free: bool
                                                                 ) -> None:
    """3000 reachable targets, at their own roll or with the roll free: besides q4 = 0 and
    the coarse-to-fine search, these include wrist bands narrower than a coarse stride (on
    the Visarm, ~1 % at their roll), found by the full scan."""
    profile = PROFILES[name]
    arm = pl.planar_arm(profile)
    rng = np.random.default_rng(7)
    q = rng.uniform(profile.lower_limits_rad, profile.upper_limits_rad, (6000, 5))
    P = fk(arm.chain, q)[:, :3, 3]
    keep = (P[:, 2] >= profile.z_min_m) & (np.hypot(P[:, 0], P[:, 1]) > 0.01)
    P, q = P[keep][:3000], q[keep][:3000]
    _, roll = pl.tool_pitch_roll(arm, q)
    rolls = [None] * len(P) if free else roll.tolist()
    q_batch, found, _ = method3_batch(arm, P, None if free else roll)
    assert found.all()
    got = np.array([solve_ik(profile, IKTarget(P[i], roll_rad=rolls[i]), "3").joints_rad
                    for i in range(len(P))])
    assert np.max(np.abs(got - q_batch)) <= 1e-9
    if name == "visarm" and not free:
        rest = np.flatnonzero(np.abs(q_batch[:, 3]) > 1e-12)
        _, coarse_hit = _coarse_to_fine(arm, P[rest], pl.branch_q5(arm, roll[rest]),
                                        _scan_deltas(arm, SCAN_STEP_RAD))
        assert (~coarse_hit).any()  # the sample covers the full-scan case


@pytest.mark.parametrize("free", [False, True])
@pytest.mark.parametrize("name", ROBOTS)
def test_method3_closest_per_call_equals_batch_on_many_targets(name: str, free: bool) -> None:
    """The pruned closest-configuration search (bounds on q2, q3 per wrist link) against the
    batch's full scan, for previous configurations near the target's own (the pick
    planner's case) on 1000 reachable targets, with and without a tool offset, at their own
    roll or with the roll free."""
    profile = PROFILES[name]
    rng = np.random.default_rng(11)
    for offset in (0.0, 0.015):
        arm = pl.planar_arm(profile, offset)
        q = rng.uniform(profile.lower_limits_rad, profile.upper_limits_rad, (2000, 5))
        P = fk(arm.chain, q)[:, :3, 3]
        keep = P[:, 2] >= profile.z_min_m  # below it, both stop at solve_ik's z check
        P, q = P[keep][:1000], q[keep][:1000]
        _, roll = pl.tool_pitch_roll(arm, q)
        prev = q + rng.normal(0.0, 0.05, q.shape)
        q_batch, found, _ = method3_batch(arm, P, None if free else roll, prev)
        for i in np.flatnonzero(found):
            target = IKTarget(P[i], roll_rad=None if free else float(roll[i]),
                              tool_offset_m=offset)
            _agree(_outcome(profile, target, "3", prev[i]), q_batch[i], True, 0)
