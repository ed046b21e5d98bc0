"""Pick-and-place plans: keypoints from object and target positions, the interpolated path and
its safety report.

Keypoints: current -> above object (open) -> object (open) -> object (closed) -> lift (closed)
-> above target (closed) -> target (closed) -> target (open) -> retreat (open); without a
target, the plan lifts the object and returns to the current pose. Object positions are the
detected reference point (the marker, the top-face centre of a block) in the robot frame; the
grasp point adds the object's offset_r (radially, away from the base) and offset_z, and the
gripper closes offset_ef behind its tip (RoboEye IV-D). The wrist roll turns the jaws (tip
frame x) to the object's yaw, modulo its symmetry, at the pick; at the place it keeps the jaw
axis level (tangent to the base's circle) unless a place yaw is asked for.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from roboeye.errors import UnreachableError
from roboeye.kinematics import planar as pl
from roboeye.kinematics.dh import DHChain, fk
from roboeye.kinematics.ik import solve_ik
from roboeye.kinematics.ik_common import IKResult, IKTarget
from roboeye.kinematics.safety import SafetyReport, check_path
from roboeye.kinematics.trajectory import Keypoint, Path, keypoint_servo_deg, roboeye_path
from roboeye.profiles import ObjectProfile, RobotProfile, servo_deg_to_joints

Array = NDArray[np.float64]

APPROACH_HEIGHT_M = 0.05
#: How far each open jaw clears the object's sides: the jaws open only this much wider than
#: the object (when the profile knows the gripper's opening), so the fingers that come down
#: beside a block or release one stay off its neighbours (fully open, a Braccio's reach 45 mm
#: to each side, into a bin's or a slot's neighbour).
JAW_CLEARANCE_M = 0.015


@dataclass(frozen=True)
class PlannedKeypoint:
    keypoint: Keypoint
    servo_deg: Array  # quantised, what the firmware receives
    target_m: Array | None  # the point IK aimed at (grasp point), None for the start
    ik: IKResult | None
    quantisation_error_m: float  # tip moved by rounding to whole servo steps


@dataclass(frozen=True)
class Plan:
    profile: RobotProfile
    object_name: str | None
    keypoints: list[PlannedKeypoint]
    path: Path
    safety: SafetyReport

    @property
    def labels(self) -> list[str]:
        return [k.keypoint.label for k in self.keypoints]

    @property
    def servo_keypoints(self) -> Array:
        return np.array([k.servo_deg for k in self.keypoints])

    def tip_path_m(self) -> Array:
        q = servo_deg_to_joints(self.profile, self.path.servo_deg[:, : self.profile.n_joints])
        return fk(DHChain.from_profile(self.profile), q)[:, :3, 3]

    def path_length_m(self) -> float:
        return float(np.linalg.norm(np.diff(self.tip_path_m(), axis=0), axis=1).sum())


def grasp_point(position_m: ArrayLike, obj: ObjectProfile | None) -> Array:
    """The reference point moved by the object's offset_r (radially) and offset_z."""
    p = np.asarray(position_m, dtype=float).reshape(3).copy()
    if obj is None:
        return p
    rho = math.hypot(p[0], p[1])
    if rho > 1e-9:
        p[:2] += obj.offset_r_m * p[:2] / rho
    p[2] += obj.offset_z_m
    return p


def _align_roll(profile: RobotProfile, q: Array, tool_offset_m: float, yaw_rad: float,
                symmetry_rad: float) -> tuple[Array, str | None]:
    """q with the wrist roll turning the jaws to yaw (modulo symmetry), if within limits."""
    arm = pl.planar_arm(profile, tool_offset_m)
    tip = fk(arm.chain, q)[:3, 3]
    pitch, _ = pl.tool_pitch_roll(arm, q)
    roll = float(pl.roll_for_jaw_yaw(arm, tip, pitch, yaw_rad, symmetry_rad))
    psi = math.atan2(tip[1], tip[0])
    facing = math.cos(q[0] + arm.offsets[0] - psi) >= 0
    q5 = roll if facing else roll + math.pi
    # The jaws look the same after a half turn: take the smallest such roll within the limits.
    options = q5 + np.arange(-2, 3) * math.pi
    lo, hi = profile.joints[4].limits_rad
    options = options[(options >= lo - 1e-9) & (options <= hi + 1e-9)]
    if not len(options):
        return q, f"roll for yaw {math.degrees(yaw_rad):.0f} deg outside the wrist's limits"
    out = q.copy()
    out[4] = float(np.clip(options[np.argmin(np.abs(options))], lo, hi))
    return out, None


@dataclass(frozen=True)
class JawYaw:
    """Where the wrist roll turns the jaw axis: parallel (seen from above) to yaw_rad or to it
    turned by a multiple of symmetry_rad (None: the object's own symmetry)."""

    yaw_rad: float
    symmetry_rad: float | None = None

    @classmethod
    def level_at(cls, position_m: Array) -> JawYaw:
        """The jaw axis tangent to the base's circle through position_m: level whatever the
        approach's tilt, so neither finger dips below the jaws' centre (tilted, the lower one
        of a reaching grasp goes 25-40 mm down, into the objects beside a placed one)."""
        return cls(math.atan2(position_m[1], position_m[0]) + math.pi / 2, math.pi)


def _solve(profile: RobotProfile, target_m: Array, obj: ObjectProfile | None, jaw: JawYaw,
           q_prev: Array | None, method: str) -> IKResult:
    offset = obj.offset_ef_m if obj is not None else 0.0
    result = solve_ik(profile, IKTarget(target_m, tool_offset_m=offset), method, q_prev)
    if not pl.is_planar(profile):
        return result
    symmetry = jaw.symmetry_rad or (obj.yaw_symmetry_rad if obj is not None else 2 * math.pi)
    q, note = _align_roll(profile, result.joints_rad, offset, jaw.yaw_rad, symmetry)
    notes = result.notes + ((note,) if note else ())
    return IKResult(q, result.method, result.position_error_m, notes)


def _opening_servo(profile: RobotProfile, chain: DHChain, obj: ObjectProfile | None,
                   pick_m: Array | None = None, jaw: JawYaw | None = None,
                   q_prev: Array | None = None, method: str = "auto") -> float:
    """The gripper servo that opens the jaws JAW_CLEARANCE_M wider than the object on each
    side, seen from above: at a pick (`pick_m`) the jaw axis may be tilted (a reaching grasp
    keeps it along the object's faces), which narrows that view by its cosine; at the place
    the jaws are level. Fully open without an object or when the pick is out of reach."""
    if obj is None:
        return profile.gripper.servo_open_deg
    level = 1.0
    if pick_m is not None and jaw is not None:
        try:
            ik = _solve(profile, pick_m, obj, jaw, q_prev, method)
        except UnreachableError:
            return profile.gripper.servo_open_deg
        jaw_axis = fk(chain, ik.joints_rad)[:3, 0]
        level = max(math.hypot(jaw_axis[0], jaw_axis[1]), 0.1)
    return profile.gripper.servo_for_opening_deg(
        (obj.grasp_width_m + 2 * JAW_CLEARANCE_M) / level)


def _add_retreat(add, released: PlannedKeypoint, chain: DHChain, distance_m: float,
                 g_open: float, g_closed: float, yaw: JawYaw, back_out: bool) -> None:
    """Back out along the approach axis with the jaws open, then close them: straight up, a
    reaching grasp's tilted jaws would drag the lower finger through a released object that
    sits a few mm off their centre. Straight up when the way back is out of reach."""
    assert released.ik is not None and released.target_m is not None
    approach = fk(chain, released.ik.joints_rad)[:3, 2]
    up = np.add(released.target_m, [0.0, 0.0, distance_m])
    # Backing out rises at least half the distance: a near-horizontal approach would not clear
    # the object's top (or would go down to the table) on its way back.
    back = ([released.target_m - distance_m * approach] if back_out and approach[2] <= -0.5
            else [])
    for target in (*back, up):
        try:
            add("retreat", target, g_open, yaw)
        except UnreachableError:
            continue
        add("retreat (closed)", target, g_closed, yaw)
        return
    raise UnreachableError(f"keypoint 'retreat': no way back from {released.target_m} m",
                           "out of reach")


def plan_pick_place(
    profile: RobotProfile,
    pick_m: ArrayLike,
    place_m: ArrayLike | None = None,
    obj: ObjectProfile | None = None,
    *,
    object_yaw_rad: float = 0.0,
    place_yaw_rad: float | None = None,
    current_servo_deg: ArrayLike | None = None,
    approach_height_m: float = APPROACH_HEIGHT_M,
    delta_t_ms: float | None = None,
    base_first: bool = True,
    method: str = "auto",
    travel_height_m: float | None = None,
    back_out: bool = True,
) -> Plan:
    """The keypoints, RoboEye-interpolated path and safety report of a pick (and place).

    With `travel_height_m` (above the table), the arm goes up to it before it travels and
    travels at it, down to the approach only over the object or the target: a joint-space
    move between two low poses can pass through what stands between them. A travel keypoint
    out of reach is left out (the move is then the direct one). After the release the jaws back
    out along the approach axis (`back_out`), or straight up when that path is not safe. At the
    place the wrist keeps the jaw axis level (`JawYaw.level_at`): the object lands square to
    the base's circle unless `place_yaw_rad` asks for its yaw there.

    IK: the first keypoint by the method's own preference, every later one closest to the one
    before (RoboEye's method 3 with a previous configuration). UnreachableError if a keypoint
    cannot be reached; the safety report flags the path (call `plan.safety.require_ok()`)."""
    current = np.asarray(profile.home_servo_deg if current_servo_deg is None
                         else current_servo_deg, dtype=float)
    start = Keypoint("current", servo_deg_to_joints(profile, current[: profile.n_joints]),
                     float(current[profile.n_joints]))
    g_closed = profile.gripper.servo_closed_deg
    up = np.array([0.0, 0.0, approach_height_m])
    pick = grasp_point(pick_m, obj)
    chain = DHChain.from_profile(profile)
    at_pick = JawYaw(object_yaw_rad)
    g_open, g_release = (_opening_servo(profile, chain, obj, pick, at_pick, start.joints_rad,
                                        method), _opening_servo(profile, chain, obj))
    # The jaws travel closed and open only at rest above the object: open, a reaching grasp's
    # tilted jaw axis puts the lower fingertip 30 mm below the jaws' centre, low enough to
    # sweep into the objects it passes over.
    wanted: list[tuple[str, Array, float, JawYaw]] = [
        ("above object", pick + up, g_closed, at_pick),
        ("open above object", pick + up, g_open, at_pick),
        ("object (open)", pick, g_open, at_pick),
        ("object (closed)", pick, g_closed, at_pick),
        ("lift", pick + up, g_closed, at_pick),
    ]
    if place_m is not None:
        place = grasp_point(place_m, obj)
        yaw = JawYaw.level_at(place) if place_yaw_rad is None else JawYaw(place_yaw_rad)
        wanted += [
            ("above target", place + up, g_closed, yaw),
            ("target (closed)", place, g_closed, yaw),
            ("target (open)", place, g_release, yaw),
        ]
    planned = [PlannedKeypoint(start, keypoint_servo_deg(profile, start), None, None, 0.0)]

    def add(label: str, target: Array, gripper: float, yaw: JawYaw) -> None:
        previous = planned[-1]
        if previous.target_m is not None and np.allclose(previous.target_m, target):
            ik = previous.ik  # only the gripper changes
            assert ik is not None
        else:
            try:
                ik = _solve(profile, target, obj, yaw, previous.ik.joints_rad
                            if previous.ik is not None else None, method)
            except UnreachableError as error:
                raise UnreachableError(f"keypoint '{label}': {error}", error.reason) from error
        kp = Keypoint(label, ik.joints_rad, gripper)
        servo = keypoint_servo_deg(profile, kp)
        q_sent = servo_deg_to_joints(profile, servo[: profile.n_joints])
        err = float(np.linalg.norm(fk(chain, q_sent)[:3, 3] - fk(chain, ik.joints_rad)[:3, 3]))
        planned.append(PlannedKeypoint(kp, servo, target, ik, err))

    def travel(label: str, xy_from: Array, gripper: float, yaw: JawYaw) -> None:
        if travel_height_m is None or xy_from[2] >= travel_height_m:
            return
        with contextlib.suppress(UnreachableError):
            add(label, np.array([xy_from[0], xy_from[1], travel_height_m]), gripper, yaw)

    tip_now = fk(DHChain.from_profile(profile, obj.offset_ef_m if obj else 0.0),
                 start.joints_rad)[:3, 3]
    for label, target, gripper, yaw in wanted:
        if label == "above object":
            travel("depart", tip_now, float(current[profile.n_joints]), yaw)
            travel("over object", target, gripper, yaw)
        elif label == "above target":
            travel("up with the object", planned[-1].target_m, gripper, yaw)
            travel("over target", target, gripper, yaw)
        add(label, target, gripper, yaw)
    if place_m is not None:
        _add_retreat(add, planned[-1], chain, approach_height_m, g_release, g_closed, yaw,
                     back_out)
    if place_m is None:
        planned.append(PlannedKeypoint(Keypoint("return", start.joints_rad, g_closed),
                                       np.append(planned[0].servo_deg[:-1], g_closed),
                                       None, None, 0.0))
    servo_keypoints = np.array([k.servo_deg for k in planned])
    path = roboeye_path(profile, servo_keypoints, delta_t_ms, base_first=base_first)
    labels = [k.keypoint.label for k in planned]
    safety = check_path(profile, path, labels)
    if back_out and any(v.segment_label.endswith("-> retreat") for v in safety.violations):
        return plan_pick_place(
            profile, pick_m, place_m, obj, object_yaw_rad=object_yaw_rad,
            place_yaw_rad=place_yaw_rad, current_servo_deg=current_servo_deg,
            approach_height_m=approach_height_m, delta_t_ms=delta_t_ms, base_first=base_first,
            method=method, travel_height_m=travel_height_m, back_out=False)
    return Plan(profile, obj.name if obj else None, planned, path, safety)
