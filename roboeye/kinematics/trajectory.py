"""Joint-space trajectories between keypoints, as the firmware will execute them.

Keypoints and paths are in servo degrees (one column per joint, then the gripper), because the
firmware interpolates in whole servo degrees: the path computed here is the one the arm
follows, so the safety checks see what the arm will do.

- `roboeye_path`: RoboEye IV-C. Per segment: the base alone, 1 degree per delta_t, overshooting
  its target by 5 degrees and coming back (against the base's backlash); then every other
  joint (and the gripper) 1 degree per delta_t together until each reaches its target. The two
  phases can be swapped.
- `synchronised_path`: Armlab. Every joint moves linearly and all arrive together; the moving
  time is the largest displacement over the maximum joint velocity.
- `pointwise_trajectory`: a path sampled as explicit points for the firmware's pointwise mode,
  within its point limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from roboeye.errors import UserError
from roboeye.profiles import RobotProfile, joints_to_servo_deg

Array = NDArray[np.float64]

OVERSHOOT_DEG = 5.0
STEP_DEG = 1.0


class PlanError(UserError):
    """A trajectory that cannot be built or executed as asked."""


@dataclass(frozen=True)
class Keypoint:
    """A joint-space keypoint: DH joint variables (radians) and the gripper servo angle."""

    label: str
    joints_rad: Array
    gripper_servo_deg: float


@dataclass(frozen=True)
class Path:
    """Servo degrees at every step, the start included: (S, n + 1). `segment[s]` is the index
    of the keypoint step s moves away from (the start is step 0 of segment 0) and `step[s]`
    its 1-based step number within that segment (0 for the start)."""

    servo_deg: Array
    segment: Array
    step: Array
    delta_t_ms: float

    @property
    def n_steps(self) -> int:
        return len(self.servo_deg) - 1

    @property
    def duration_s(self) -> float:
        return self.n_steps * self.delta_t_ms / 1000.0


def servo_ranges(profile: RobotProfile) -> Array:
    """(n + 1, 2) servo-degree ranges a path may use: each joint's limits through its servo
    mapping, then the gripper's servo limits."""
    lo = joints_to_servo_deg(profile, profile.lower_limits_rad)
    hi = joints_to_servo_deg(profile, profile.upper_limits_rad)
    joints = np.sort(np.stack([lo, hi], axis=1), axis=1)
    return np.vstack([joints, [profile.gripper.servo_limits_deg]])


def keypoint_servo_deg(profile: RobotProfile, keypoint: Keypoint) -> Array:
    """The keypoint in servo degrees, quantised to the servo resolution and kept in range."""
    servo = np.append(joints_to_servo_deg(profile, keypoint.joints_rad),
                      keypoint.gripper_servo_deg)
    step = profile.servo_step_deg
    quantised = np.round(servo / step) * step
    ranges = servo_ranges(profile)
    # Rounding must not leave the range: step inward instead.
    quantised = np.where(quantised < ranges[:, 0] - 1e-9, quantised + step, quantised)
    quantised = np.where(quantised > ranges[:, 1] + 1e-9, quantised - step, quantised)
    return quantised


def check_delta_t(profile: RobotProfile, delta_t_ms: float | None) -> float:
    dt = profile.step_delay_ms_default if delta_t_ms is None else float(delta_t_ms)
    if not profile.step_delay_ms_min <= dt <= profile.step_delay_ms_max:
        raise PlanError(
            f"delta_t {dt} ms: expected {profile.step_delay_ms_min}..{profile.step_delay_ms_max}"
            f" ms for {profile.name} (motion.step_delay_ms in {profile.path})"
        )
    return dt


def _ramp(start: Array, end: Array, step_deg: float) -> Array:
    """Steps from start to end, each joint moving at most step_deg per step (its last step may
    be shorter), all starting together: (m, n) without the start row."""
    delta = end - start
    m = math.ceil(np.max(np.abs(delta)) / step_deg - 1e-9) if delta.size else 0
    if m == 0:
        return np.empty((0, len(start)))
    travel = np.minimum(np.arange(1, m + 1)[:, None] * step_deg, np.abs(delta))
    return start + np.sign(delta) * travel


def _base_moves(start: Array, end: Array, overshoot_deg: float, base_range: Array,
                step_deg: float) -> Array:
    target = end[0]
    if target == start[0]:
        return np.empty((0, len(start)))
    direction = math.copysign(1.0, target - start[0])
    beyond = float(np.clip(target + direction * overshoot_deg, base_range[0], base_range[1]))
    out = _ramp(start[:1], np.array([beyond]), step_deg)
    back = _ramp(out[-1], np.array([target]), step_deg)
    base = np.concatenate([out, back])[:, 0]
    rows = np.repeat(start[None, :], len(base), axis=0)
    rows[:, 0] = base
    return rows


def roboeye_path(
    profile: RobotProfile,
    keypoints_servo_deg: ArrayLike,
    delta_t_ms: float | None = None,
    *,
    base_first: bool = True,
    overshoot_deg: float = OVERSHOOT_DEG,
    step_deg: float = STEP_DEG,
) -> Path:
    """RoboEye's keypoint interpolation (see the module docstring)."""
    kp = np.asarray(keypoints_servo_deg, dtype=float)
    dt = check_delta_t(profile, delta_t_ms)
    _check_keypoints(profile, kp)
    base_range = servo_ranges(profile)[0]
    rows, segment, step = [kp[0][None, :]], [0], [0]
    for k in range(len(kp) - 1):
        a, b = kp[k], kp[k + 1]
        if base_first:
            base = _base_moves(a, b, overshoot_deg, base_range, step_deg)
            mid = base[-1] if len(base) else a
            rest = _ramp(mid[1:], b[1:], step_deg)
            others = np.column_stack([np.full(len(rest), mid[0]), rest])
            moves = np.concatenate([base, others])
        else:
            rest = _ramp(a[1:], b[1:], step_deg)
            others = np.column_stack([np.full(len(rest), a[0]), rest])
            mid = others[-1] if len(others) else a
            moves = np.concatenate([others, _base_moves(mid, b, overshoot_deg, base_range,
                                                        step_deg)])
        rows.append(moves)
        segment += [k] * len(moves)
        step += list(range(1, len(moves) + 1))
    return Path(np.concatenate(rows), np.array(segment), np.array(step), dt)


def synchronised_path(
    profile: RobotProfile,
    keypoints_servo_deg: ArrayLike,
    delta_t_ms: float | None = None,
    max_velocity_deg_s: float | None = None,
) -> Path:
    """Armlab's synchronised move: per segment, moving time = max displacement / max velocity,
    every joint linear in time, sampled every delta_t."""
    kp = np.asarray(keypoints_servo_deg, dtype=float)
    dt = check_delta_t(profile, delta_t_ms)
    _check_keypoints(profile, kp)
    v = (math.degrees(profile.max_joint_velocity_rad_s) if max_velocity_deg_s is None
         else float(max_velocity_deg_s))
    if v <= 0:
        raise PlanError(f"max velocity {v} deg/s: expected > 0")
    rows, segment, step = [kp[0][None, :]], [0], [0]
    for k in range(len(kp) - 1):
        a, b = kp[k], kp[k + 1]
        moving_time_s = float(np.max(np.abs(b[:-1] - a[:-1]), initial=0.0)) / v
        m = max(1, math.ceil(moving_time_s * 1000.0 / dt - 1e-9)) if np.any(a != b) else 0
        s = np.arange(1, m + 1)[:, None] / max(m, 1)
        rows.append(a + (b - a) * s)
        segment += [k] * m
        step += list(range(1, m + 1))
    return Path(np.concatenate(rows), np.array(segment), np.array(step), dt)


def pointwise_trajectory(profile: RobotProfile, path: Path) -> Array:
    """The path's points for the firmware's pointwise mode, quantised to the servo step;
    PlanError if there are more than the firmware holds."""
    if len(path.servo_deg) > profile.max_keypoints:
        raise PlanError(
            f"pointwise trajectory of {len(path.servo_deg)} points: expected at most "
            f"{profile.max_keypoints} for {profile.name} (motion.max_keypoints); use keypoints "
            f"or a longer delta_t"
        )
    step = profile.servo_step_deg
    return np.round(path.servo_deg / step) * step


def _check_keypoints(profile: RobotProfile, kp: Array) -> None:
    if kp.ndim != 2 or kp.shape[1] != profile.n_joints + 1 or len(kp) < 1:
        raise PlanError(f"keypoints: expected shape (kp, {profile.n_joints + 1}), got {kp.shape}")
    if len(kp) > profile.max_keypoints:
        raise PlanError(f"{len(kp)} keypoints: expected at most {profile.max_keypoints} for "
                        f"{profile.name} (motion.max_keypoints)")
    ranges = servo_ranges(profile)
    bad = (kp < ranges[:, 0] - 1e-9) | (kp > ranges[:, 1] + 1e-9)
    if bad.any():
        k, j = map(int, np.argwhere(bad)[0])
        raise PlanError(f"keypoint {k}, servo {j}: {kp[k, j]} deg outside "
                        f"[{ranges[j, 0]}, {ranges[j, 1]}]")
