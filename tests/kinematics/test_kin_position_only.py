"""Position-only targets (no pitch, no roll): the roll is free, so every base branch must be
tried, including the arm reaching over its back (base turned by 180 deg, shoulder leaning
back). Targets are FK of random configurations within 5-95 % of each joint's range, made
without the solver; the CLI's default method, the closest-configuration search and the pick
planner must all reach them."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from roboeye.errors import UnreachableError
from roboeye.kinematics import planar as pl
from roboeye.kinematics.dh import DHChain, fk
from roboeye.kinematics.grasp import plan_pick_place
from roboeye.kinematics.ik import solve_ik
from roboeye.kinematics.ik_common import IKTarget
from roboeye.kinematics.ik_roboeye import SCAN_STEP_RAD, _first_in_order, _scan_deltas
from roboeye.profiles import RobotProfile, joints_to_servo_deg, load_robot_profile

ROBOTS = ["braccio", "visarm", "rx200"]
PROFILES = {name: load_robot_profile(name) for name in ROBOTS}
TOL_M = 1e-5  # 0.01 mm
MARGIN = 0.05  # of each joint's range
SETTINGS = settings(max_examples=60, deadline=None,
                    suppress_health_check=[HealthCheck.filter_too_much])


def _inner(profile: RobotProfile) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = profile.lower_limits_rad, profile.upper_limits_rad
    return lo + MARGIN * (hi - lo), hi - MARGIN * (hi - lo)


def _config(data: st.DataObject, profile: RobotProfile, chain: DHChain) -> np.ndarray:
    lo, hi = _inner(profile)
    q = np.array([data.draw(st.floats(a, b)) for a, b in zip(lo, hi, strict=True)])
    tip = fk(chain, q)[:3, 3]
    assume(fk(DHChain.from_profile(profile), q)[2, 3] >= profile.z_min_m)  # the whole tool's
    assume(math.hypot(tip[0], tip[1]) > 0.01)  # the base angle is undefined on its axis
    return q


def _reversed(profile: RobotProfile, q: np.ndarray, tip_m: np.ndarray) -> bool:
    """Whether q reaches its tip over its back (planar.tool_pitch_roll's `facing`, negated)."""
    psi = math.atan2(tip_m[1], tip_m[0])
    return math.cos(q[0] + profile.joints[0].theta_offset_rad - psi) < 0


def _check(profile: RobotProfile, chain: DHChain, q: np.ndarray, target_m: np.ndarray) -> None:
    assert profile.within_limits(q)
    assert np.linalg.norm(fk(chain, q)[:3, 3] - target_m) <= TOL_M


def _samples(profile: RobotProfile, chain: DHChain, n: int, seed: int
             ) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    lo, hi = _inner(profile)
    q = rng.uniform(lo, hi, (4 * n, 5))
    P = fk(chain, q)[:, :3, 3]
    keep = (P[:, 2] >= profile.z_min_m) & (np.hypot(P[:, 0], P[:, 1]) > 0.01)
    return q[keep][:n], P[keep][:n]


@pytest.mark.parametrize("name", ROBOTS)
@SETTINGS
@given(data=st.data(), offset=st.sampled_from([0.0, 0.015]))
def test_position_only_round_trip_by_the_default_method(name: str, data: st.DataObject,
                                                        offset: float) -> None:
    p = PROFILES[name]
    chain = DHChain.from_profile(p, offset)
    q = _config(data, p, chain)
    target = fk(chain, q)[:3, 3]
    r = solve_ik(p, IKTarget(target, tool_offset_m=offset))
    assert r.method == "3"
    _check(p, chain, r.joints_rad, target)


@pytest.mark.parametrize("method", ["2", "visarm"])
@pytest.mark.parametrize("name", ROBOTS)
@SETTINGS
@given(data=st.data())
def test_pitch_without_roll_round_trip(name: str, method: str, data: st.DataObject) -> None:
    """A pitch but no roll: the roll is free for methods 2 and visarm too, and the pitch is
    the one asked for."""
    p = PROFILES[name]
    chain = DHChain.from_profile(p)
    q = _config(data, p, chain)
    target = fk(chain, q)[:3, 3]
    arm = pl.planar_arm(p)
    pitch = float(pl.tool_pitch_roll(arm, q)[0])
    r = solve_ik(p, IKTarget(target, pitch_rad=pitch), method)
    _check(p, chain, r.joints_rad, target)
    assert abs(math.remainder(float(pl.tool_pitch_roll(arm, r.joints_rad)[0]) - pitch,
                              2 * math.pi)) < 1e-9
    assert r.joints_rad[4] == arm.free_q5


@pytest.mark.parametrize("name", ROBOTS)
@SETTINGS
@given(data=st.data(), with_roll=st.booleans(), with_prev=st.booleans())
def test_targets_on_the_edge_of_the_limits(name: str, data: st.DataObject, with_roll: bool,
                                           with_prev: bool) -> None:
    """Configurations with joints often exactly at a limit, where the wrist angles that reach
    a target can form a band narrower than the scan's step: still solved (by the solutions
    with a joint at its limit), free roll or the configuration's own roll."""
    p = PROFILES[name]
    chain = DHChain.from_profile(p)
    q = np.array([data.draw(st.one_of(st.sampled_from(j.limits_rad), st.floats(*j.limits_rad)))
                  for j in p.joints])
    target = fk(chain, q)[:3, 3]
    assume(target[2] >= p.z_min_m and math.hypot(target[0], target[1]) > 0.01)
    roll = float(pl.tool_pitch_roll(pl.planar_arm(p), q)[1]) if with_roll else None
    prev = q + 0.05 if with_prev else None
    r = solve_ik(p, IKTarget(target, roll_rad=roll), "3", prev)
    _check(p, chain, r.joints_rad, target)


def test_bands_narrower_than_a_step_are_found() -> None:
    """Visarm configurations with the shoulder and elbow at their upper limits: the wrist
    angles that reach some of these targets span less than the scan's 1-degree step, so the
    scan alone misses them (checked here); the solutions at the limits find them all."""
    p = PROFILES["visarm"]
    arm = pl.planar_arm(p)
    rng = np.random.default_rng(23)
    q = rng.uniform(p.lower_limits_rad, p.upper_limits_rad, (600, 5))
    q[:, 1:3] = p.upper_limits_rad[1:3]
    P = fk(arm.chain, q)[:, :3, 3]
    keep = (P[:, 2] >= p.z_min_m) & (np.hypot(P[:, 0], P[:, 1]) > 0.01)
    P = P[keep]
    q5 = pl.branch_q5(arm, None) + np.zeros((len(P), 2))
    _, on_grid, _ = _first_in_order(arm, P, q5, _scan_deltas(arm, SCAN_STEP_RAD))
    assert (~on_grid).sum() >= 3
    for Pi in P[~on_grid]:
        _check(p, arm.chain, solve_ik(p, Pi).joints_rad, Pi)


@pytest.mark.parametrize("name", ROBOTS)
@SETTINGS
@given(data=st.data(), offset=st.sampled_from([0.0, 0.015]))
def test_position_only_closest_keeps_the_previous_branch(name: str, data: st.DataObject,
                                                         offset: float) -> None:
    """A previous configuration near the one that made the target (a planner's next
    keypoint): the closest solution stays on its base branch, keeps its wrist roll, and is no
    farther from it than the solution chosen without it."""
    p = PROFILES[name]
    chain = DHChain.from_profile(p, offset)
    q = _config(data, p, chain)
    target = fk(chain, q)[:3, 3]
    noise = np.array([data.draw(st.floats(-0.05, 0.05)) for _ in range(5)])
    prev = q + noise
    t = IKTarget(target, tool_offset_m=offset)
    close = solve_ik(p, t, "3", prev).joints_rad
    _check(p, chain, close, target)
    assert _reversed(p, close, target) == _reversed(p, q, target)
    assert close[4] == pytest.approx(np.clip(prev[4], p.lower_limits_rad[4],
                                             p.upper_limits_rad[4]), abs=1e-12)
    default = solve_ik(p, t).joints_rad
    assert np.linalg.norm(close - prev) <= np.linalg.norm(default - prev) + 1e-12


@pytest.mark.parametrize("name", ROBOTS)
def test_targets_over_the_back_are_solved(name: str) -> None:
    """300 seeded configurations: a share of them reach over the back, and on the Braccio and
    the Visarm arm (wrist roll within +-90 deg) only with the roll free; every target is
    solved, the free roll at 0 without a previous configuration."""
    p = PROFILES[name]
    chain = DHChain.from_profile(p)
    q, P = _samples(p, chain, 300, seed=91)
    back = np.array([_reversed(p, qi, Pi) for qi, Pi in zip(q, P, strict=True)])
    assert back.sum() >= 30
    for Pi in P:
        r = solve_ik(p, Pi)
        _check(p, chain, r.joints_rad, Pi)
        assert r.joints_rad[4] == 0.0 and r.notes[-1] == "roll free, wrist roll at 0.0 deg"
    if name != "rx200":  # asked for roll 0, over the back q5 would be 180 deg: refused
        for Pi in P[back]:
            with pytest.raises(UnreachableError, match="joint limits"):
                solve_ik(p, IKTarget(Pi, roll_rad=0.0))


@pytest.mark.parametrize("name", ROBOTS)
@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(data=st.data(), yaw=st.floats(-math.pi, math.pi))
def test_pick_planner_reaches_position_only_targets(name: str, data: st.DataObject,
                                                    yaw: float) -> None:
    """Pick and place points from random configurations (the approach height 0, so every
    keypoint is one of the two points): the first solved without a previous configuration,
    the place closest to the pick's, both wherever the arm reaches them."""
    p = PROFILES[name]
    chain = DHChain.from_profile(p)
    pick = fk(chain, _config(data, p, chain))[:3, 3]
    place = fk(chain, _config(data, p, chain))[:3, 3]
    plan = plan_pick_place(p, pick, place, object_yaw_rad=yaw, approach_height_m=0.0)
    for k in plan.keypoints[1:]:
        assert k.ik is not None and k.target_m is not None
        _check(p, chain, k.keypoint.joints_rad, k.target_m)


def test_pick_planner_over_the_back() -> None:
    """A pick and a place the Braccio reaches only over its back, with the default approach
    height: the plan exists and its keypoints reach over the back."""
    p = PROFILES["braccio"]
    chain = DHChain.from_profile(p)
    q, P = _samples(p, chain, 400, seed=5)
    # Well behind the base and low enough that the point 50 mm above is within reach too.
    back = [i for i, (qi, Pi) in enumerate(zip(q, P, strict=True))
            if _reversed(p, qi, Pi) and Pi[0] < -0.05 and Pi[2] < 0.25]
    picked = 0
    for i, j in zip(back[::2], back[1::2], strict=False):
        plan = plan_pick_place(p, P[i], P[j])
        for k in plan.keypoints[1:-1]:
            assert k.target_m is not None
            _check(p, chain, k.keypoint.joints_rad, k.target_m)
            assert _reversed(p, k.keypoint.joints_rad, k.target_m)
        picked += 1
        if picked == 5:
            break
    assert picked == 5


def test_cli_solves_a_target_over_the_back() -> None:
    """`roboeye ik` in a real subprocess, position only, on a Visarm target that needs the
    base reversed: the servo angles it prints put the tip on the target."""
    p = PROFILES["visarm"]
    chain = DHChain.from_profile(p)
    q, P = _samples(p, chain, 200, seed=17)
    i = next(i for i in range(len(q)) if _reversed(p, q[i], P[i]) and P[i][2] > 0.03)
    xyz_mm = [f"{v:.3f}" for v in P[i] * 1000]
    run = subprocess.run([sys.executable, "-m", "roboeye.cli", "ik", "--profile", "visarm",
                          "--xyz-mm", *xyz_mm, "--json"],
                         capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout.strip().splitlines()[-1])
    assert result["method"] == "3"
    q_got = np.radians(result["joints_deg"])
    assert p.within_limits(q_got)
    tip = fk(chain, q_got)[:3, 3]
    assert np.linalg.norm(tip - np.array([float(v) for v in xyz_mm]) / 1000) < 1e-5
    assert result["servo_deg"] == pytest.approx(joints_to_servo_deg(p, q_got), abs=1e-3)
