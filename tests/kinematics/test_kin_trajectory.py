"""Trajectory interpolation, safety along the path and pick-and-place plans."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from roboeye.errors import UnreachableError
from roboeye.kinematics.dh import DHChain, fk
from roboeye.kinematics.grasp import JAW_CLEARANCE_M, grasp_point, plan_pick_place
from roboeye.kinematics.safety import UnsafePlanError, check_path
from roboeye.kinematics.trajectory import (
    PlanError,
    pointwise_trajectory,
    roboeye_path,
    servo_ranges,
    synchronised_path,
)
from roboeye.profiles import load_object_profiles, load_robot_profile, servo_deg_to_joints

BRACCIO = load_robot_profile("braccio")
OBJECTS = load_object_profiles()

servo = st.integers(20, 160)
gripper = st.integers(10, 73)
keypoint = st.tuples(servo, st.integers(20, 160), servo, servo, servo, gripper).map(
    lambda t: list(map(float, t)))


@settings(max_examples=60, deadline=None)
@given(st.lists(keypoint, min_size=2, max_size=5), st.booleans())
def test_roboeye_path_moves_one_degree_per_step_with_overshoot(kps, base_first) -> None:
    path = roboeye_path(BRACCIO, kps, base_first=base_first)
    steps = np.diff(path.servo_deg, axis=0)
    # Never more than 1 degree per joint per step; whole degrees stay whole.
    assert np.all(np.abs(steps) <= 1.0 + 1e-12)
    assert np.allclose(path.servo_deg, np.round(path.servo_deg))
    for k in range(len(kps) - 1):
        seg = path.servo_deg[np.concatenate([[False], path.segment[1:] == k])]
        a, b = np.array(kps[k]), np.array(kps[k + 1])
        end = seg[-1] if len(seg) else a
        assert np.allclose(end, b)  # reaches every keypoint exactly (no one-short stop)
        if a[0] != b[0]:
            direction = np.sign(b[0] - a[0])
            lo, hi = servo_ranges(BRACCIO)[0]
            beyond = np.clip(b[0] + 5 * direction, lo, hi)
            assert np.isclose((seg[:, 0] * direction).max(), beyond * direction)
            # The base moves alone: the others are still at a (base first) or at b.
            moving = np.flatnonzero(np.diff(np.concatenate([[a[0]], seg[:, 0]])) != 0)
            others = seg[moving][:, 1:]
            assert np.allclose(others, a[1:] if base_first else b[1:])
        # Segment length: base out and back plus the longest other joint move.
        base_travel = (abs(np.clip(b[0] + 5 * np.sign(b[0] - a[0]), 0, 180) - a[0])
                       + abs(np.clip(b[0] + 5 * np.sign(b[0] - a[0]), 0, 180) - b[0])
                       if a[0] != b[0] else 0)
        assert len(seg) == base_travel + np.max(np.abs(b[1:] - a[1:]))


def test_overshoot_is_clamped_at_the_servo_limit() -> None:
    path = roboeye_path(BRACCIO, [[170, 90, 90, 90, 90, 73], [178, 90, 90, 90, 90, 73]])
    assert path.servo_deg[:, 0].max() == 180
    assert path.servo_deg[-1, 0] == 178


def test_delta_t_bounds_and_duration() -> None:
    kps = [[90, 90, 90, 90, 90, 73], [100, 90, 90, 90, 90, 73]]
    path = roboeye_path(BRACCIO, kps, 20)
    assert path.n_steps == 20  # 15 out, 5 back
    assert path.duration_s == pytest.approx(0.4)
    with pytest.raises(PlanError, match=r"expected 10.0..30.0 ms"):
        roboeye_path(BRACCIO, kps, 5)


def test_synchronised_move_arrives_together() -> None:
    kps = [[90, 90, 90, 90, 90, 73], [120, 80, 90, 60, 90, 10]]
    path = synchronised_path(BRACCIO, kps, delta_t_ms=30, max_velocity_deg_s=30)
    # 30 degrees at 30 deg/s = 1 s = 34 steps of 30 ms (rounded up).
    assert path.n_steps == math.ceil(1000 / 30)
    assert np.allclose(path.servo_deg[-1], kps[1])
    fraction = (path.servo_deg - kps[0]) / (np.array(kps[1]) - kps[0] + 1e-300)
    moving = np.array(kps[1]) != np.array(kps[0])
    # Every moving joint is at the same fraction of its move at every step.
    assert np.allclose(fraction[:, moving], fraction[:, moving][:, :1])


def test_pointwise_respects_the_firmware_limit() -> None:
    short = synchronised_path(BRACCIO, [[90] * 5 + [73], [100] * 5 + [73]], 30)
    points = pointwise_trajectory(BRACCIO, short)
    assert np.allclose(points, np.round(points)) and len(points) <= BRACCIO.max_keypoints
    long = roboeye_path(BRACCIO, [[0, 90, 90, 90, 90, 73], [180, 90, 90, 90, 90, 73]])
    with pytest.raises(PlanError, match="at most 170"):
        pointwise_trajectory(BRACCIO, long)


def test_keypoint_outside_servo_range_refused() -> None:
    with pytest.raises(PlanError, match=r"keypoint 1, servo 1: 5\.0 deg"):
        roboeye_path(BRACCIO, [[90] * 5 + [73], [90, 5, 90, 90, 90, 73]])


def test_ground_violation_names_keypoint_and_step() -> None:
    # Lean the arm forward to the horizontal: the tip sweeps through the table.
    kps = [[90, 90, 90, 90, 90, 73], [90, 20, 20, 90, 90, 73]]
    path = roboeye_path(BRACCIO, kps)
    report = check_path(BRACCIO, path, ["home", "down"])
    assert not report.ok
    issue = report.violations[0]
    assert issue.segment == 0 and issue.segment_label == "home -> down"
    # The reported steps are really below z_min, and the step before the first is not.
    q = servo_deg_to_joints(BRACCIO, path.servo_deg[:, :5])
    z = fk(DHChain.from_profile(BRACCIO), q)[:, 2, 3]
    tips = [v for v in report.violations if v.kind == "ground"]
    assert tips and z[tips[0].first_step] < BRACCIO.z_min_m <= z[tips[0].first_step - 1]
    with pytest.raises(UnsafePlanError, match=r"segment 0 \(home -> down\), steps? \d+"):
        report.require_ok()


def test_joint_radius_violation() -> None:
    # Leaning back with the elbow folded down: the wrist joint dips below 30 mm.
    kps = [[90, 90, 90, 90, 90, 73], [90, 165, 180, 90, 90, 73]]
    report = check_path(BRACCIO, roboeye_path(BRACCIO, kps), ["a", "b"])
    kinds = {v.kind for v in report.violations}
    assert "ground" in kinds or "joint_radius" in kinds
    radius = [v for v in report.violations if v.kind == "joint_radius"]
    assert radius and "safety radius 30 mm" in radius[0].detail


def test_singularity_is_flagged_with_its_steps() -> None:
    # From a bent pose to straight up: the last steps are singular (base and roll aligned).
    kps = [[90, 60, 60, 60, 90, 73], [90, 90, 90, 90, 90, 73]]
    path = roboeye_path(BRACCIO, kps)
    report = check_path(BRACCIO, path, ["bent", "up"])
    assert report.ok
    warning = report.warnings[0]
    assert warning.kind == "singular" and warning.last_step == path.n_steps
    assert warning.first_step > 1


def test_grasp_point_offsets() -> None:
    cube = OBJECTS["aruco-cube-40"]
    p = grasp_point([0.3, 0.4, 0.04], cube)
    assert p == pytest.approx([0.3, 0.4, 0.02])
    shifted = grasp_point([0.3, 0.4, 0.04], OBJECTS["aruco-cube-40"].__class__(
        **{**cube.__dict__, "offset_r_m": 0.01}))
    assert shifted[:2] == pytest.approx([0.306, 0.408])


def test_pick_and_place_plan_braccio() -> None:
    cube = OBJECTS["aruco-cube-40"]
    plan = plan_pick_place(BRACCIO, [0.20, 0.05, 0.04], [0.05, -0.22, 0.04], cube,
                           object_yaw_rad=math.radians(30))
    assert plan.labels == ["current", "above object", "open above object", "object (open)",
                           "object (closed)", "lift", "above target", "target (closed)",
                           "target (open)", "retreat", "retreat (closed)"]
    chain = DHChain.from_profile(BRACCIO, cube.offset_ef_m)
    for k in plan.keypoints[1:]:
        assert BRACCIO.within_limits(k.keypoint.joints_rad)
        grasp = fk(chain, k.keypoint.joints_rad)[:3, 3]
        assert grasp == pytest.approx(k.target_m, abs=1e-6)
        assert k.quantisation_error_m < 0.006  # whole servo degrees
    gripper = plan.servo_keypoints[:, -1]
    # Closed in transit, open only 15 mm wider than the cube on each side (the profile's
    # 90 mm jaws, linear in the servo angle: 70 of 90 mm) where they release it level...
    g = BRACCIO.gripper.servo_for_opening_deg(cube.grasp_width_m + 2 * JAW_CLEARANCE_M)
    assert g == round(10 + (1 - (cube.grasp_width_m + 0.03) / 0.09) * 63)
    pick = gripper[2]
    assert list(gripper[1:]) == [73, pick, pick, 73, 73, 73, 73, g, g, 73]
    # ... and as wide, seen from above, where the jaw axis is tilted at the pick.
    jaw = fk(chain, plan.keypoints[3].keypoint.joints_rad)[:3, 0]
    opening_m = 0.09 * (73 - pick) / 63
    assert pick <= g
    # (to a servo degree, 1.4 mm, and the tilt of the IK seeded from the start, not the
    # keypoint before)
    assert opening_m * np.hypot(jaw[0], jaw[1]) >= cube.grasp_width_m + 0.03 - 0.003
    # The path starts at home and ends at the last keypoint, 1 degree per step.
    assert np.allclose(plan.path.servo_deg[0], BRACCIO.home_servo_deg)
    assert np.allclose(plan.path.servo_deg[-1], plan.servo_keypoints[-1])
    assert plan.safety.ok and plan.path_length_m() > 0.3
    # Jaws turned to the cube's yaw at the pick: for a 90-degree-symmetric cube the roll is
    # small. At the place the jaw axis is level (tangent to the base's circle).
    for k in plan.keypoints[1:]:
        T = fk(chain, k.keypoint.joints_rad)
        if k.keypoint.label.startswith(("above object", "open above", "object", "lift")):
            assert abs(k.keypoint.joints_rad[4]) <= math.pi / 4 + 1e-9
        elif k.keypoint.label.startswith(("target", "retreat")):
            assert abs(T[2, 0]) < 0.02, k.keypoint.label
            tangent = np.array([-T[1, 3], T[0, 3], 0.0]) / np.hypot(T[0, 3], T[1, 3])
            assert abs(T[:3, 0] @ tangent) > 0.999


def test_pick_without_place_returns_home_holding_the_object() -> None:
    plan = plan_pick_place(load_robot_profile("rx200"), [0.25, 0.0, 0.03],
                           obj=OBJECTS["block-large"])
    assert plan.labels[-1] == "return"
    assert plan.servo_keypoints[-1][-1] == plan.profile.gripper.servo_closed_deg


def test_unreachable_pick() -> None:
    with pytest.raises(UnreachableError, match="keypoint 'above object': target"):
        plan_pick_place(BRACCIO, [0.9, 0.0, 0.04], obj=OBJECTS["aruco-cube-40"])


@pytest.mark.parametrize("yaw_deg", [0.0, 20.0, -65.0])
def test_jaws_follow_the_object_yaw(yaw_deg: float) -> None:
    rx200 = load_robot_profile("rx200")
    plan = plan_pick_place(rx200, [0.22, 0.08, 0.038], obj=OBJECTS["block-large"],
                           object_yaw_rad=math.radians(yaw_deg))
    grasp = plan.keypoints[3]
    assert grasp.keypoint.label == "object (open)"
    T = fk(DHChain.from_profile(rx200), grasp.keypoint.joints_rad)
    assert abs(T[2, 2]) > 0.3  # a steep approach, where the jaw yaw is well defined
    jaw_yaw = math.degrees(math.atan2(T[1, 0], T[0, 0]))
    off = (jaw_yaw - yaw_deg) % 90.0
    assert min(off, 90.0 - off) < 1e-6


def test_with_a_travel_height_the_arm_goes_up_before_it_travels() -> None:
    """The tip rises to the travel height over where it is, travels there, and comes down
    only over the object and over the target."""
    cube = OBJECTS["aruco-cube-40"]
    low = plan_pick_place(BRACCIO, [0.2, 0.05, 0.04], [0.05, 0.25, 0.04], cube)
    plan = plan_pick_place(BRACCIO, [0.22, -0.1, 0.04], [0.15, 0.2, 0.04], cube,
                           current_servo_deg=low.servo_keypoints[-1],  # left low, retreated
                           travel_height_m=0.13)
    labels = plan.labels
    assert labels[:5] == ["current", "depart", "over object", "above object",
                          "open above object"]
    assert labels[labels.index("lift") + 1: labels.index("above target")] == [
        "up with the object", "over target"]
    by_label = {k.keypoint.label: k for k in plan.keypoints}
    for label in ("depart", "over object", "up with the object", "over target"):
        assert by_label[label].target_m[2] == pytest.approx(0.13)
    assert by_label["over object"].target_m[:2] == pytest.approx(by_label["above object"]
                                                                 .target_m[:2])
    assert plan.safety.ok


@settings(max_examples=25, deadline=None)
@given(radius_m=st.floats(0.14, 0.30), azimuth_rad=st.floats(-1.4, 1.4),
       object_yaw_rad=st.floats(-math.pi, math.pi))
def test_the_jaws_are_level_wherever_they_release(radius_m: float, azimuth_rad: float,
                                                  object_yaw_rad: float) -> None:
    """Tilted, the lower finger of a reaching release dips into the objects beside it."""
    cube = OBJECTS["aruco-cube-40"]
    place = [radius_m * math.cos(azimuth_rad), radius_m * math.sin(azimuth_rad), 0.04]
    try:
        plan = plan_pick_place(BRACCIO, [0.20, 0.05, 0.04], place, cube,
                               object_yaw_rad=object_yaw_rad)
    except UnreachableError:
        assume(False)
    chain = DHChain.from_profile(BRACCIO, cube.offset_ef_m)
    release = next(k for k in plan.keypoints if k.keypoint.label == "target (open)")
    jaw_axis = fk(chain, release.keypoint.joints_rad)[:3, 0]
    assert abs(jaw_axis[2]) < 0.02  # whole servo degrees


def test_the_jaws_open_as_wide_as_asked_or_fully() -> None:
    gripper = BRACCIO.gripper
    assert gripper.open_width_m == pytest.approx(0.09)
    assert gripper.servo_for_opening_deg(0.2) == gripper.servo_open_deg  # wider than they go
    assert gripper.servo_for_opening_deg(0.0) == gripper.servo_closed_deg
    assert gripper.servo_for_opening_deg(0.045) == round((10 + 73) / 2)
    # A profile that does not know its jaws' opening always opens them fully.
    rx200 = load_robot_profile("rx200").gripper
    assert rx200.open_width_m is None
    assert rx200.servo_for_opening_deg(0.01) == rx200.servo_open_deg
