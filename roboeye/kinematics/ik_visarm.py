"""Visarm's closed-form IK (seed 003, III-C): position + pitch, joint 5 fixed.

Base from atan2 (facing the target, or reversed), the planar 2R sub-problem for both elbows,
the wrist from the pitch; without a roll, joint 5 stays at planar.branch_q5's free roll (the
previous configuration's, or 0) on both base branches. Every candidate is checked by forward
kinematics and the joint limits, as Visarm does; the first valid one in candidate order is
used, or the one closest to a previous configuration. One target per call runs on floats
(planar_one); the batch here explains a failure.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from roboeye.kinematics import planar as pl
from roboeye.kinematics import planar_one as one
from roboeye.kinematics.dh import fk
from roboeye.kinematics.ik_common import (
    POSITION_TOL_M,
    IKResult,
    IKTarget,
    check_z_min,
    finish,
    reason_name,
    unreachable,
)
from roboeye.profiles import RobotProfile

Array = NDArray[np.float64]


def visarm_candidates(arm: pl.PlanarArm, positions_m: ArrayLike, pitch_rad: ArrayLike,
                      roll_rad: ArrayLike | None = None, free_q5_rad: ArrayLike | None = None
                      ) -> pl.Candidates:
    """All four candidates per target, `valid` only where FK confirms the position too; a
    roll of None is free."""
    P = np.asarray(positions_m, dtype=float)
    roll = None if roll_rad is None else np.broadcast_to(roll_rad, P.shape[:-1])
    cand = pl.candidates_pitch_roll(arm, P, pitch_rad, roll, free_q5_rad=free_q5_rad)
    tips = fk(arm.chain, cand.q)[..., :3, 3]
    confirmed = np.linalg.norm(tips - P[..., None, :], axis=-1) <= POSITION_TOL_M
    cand.reason = np.where(cand.valid & ~confirmed, pl.OUT_OF_REACH, cand.reason)
    cand.valid = cand.valid & confirmed
    return cand


def visarm_batch(arm: pl.PlanarArm, positions_m: ArrayLike, pitch_rad: ArrayLike,
                 roll_rad: ArrayLike | None = None, q_prev_rad: ArrayLike | None = None
                 ) -> tuple[Array, Array, Array]:
    prev = None if q_prev_rad is None else np.asarray(q_prev_rad, dtype=float)[..., None, :]
    cand = visarm_candidates(arm, positions_m, pitch_rad, roll_rad,
                             None if prev is None else prev[..., 0, 4])
    policy = "first" if q_prev_rad is None else "closest"
    q, found = pl.select(cand, policy, prev)
    return np.clip(q, arm.lower, arm.upper), found, pl.failure_reason(cand.reason)


def solve_visarm(profile: RobotProfile, target: IKTarget, q_prev_rad: Array | None = None
                 ) -> IKResult:
    check_z_min(profile, target, "visarm")
    pitch = -math.pi / 2 if target.pitch_rad is None else float(target.pitch_rad)
    roll = None if target.roll_rad is None else float(target.roll_rad)
    f = one.of_profile(profile, target.tool_offset_m)
    xyz = target.xyz
    prev = None if q_prev_rad is None else q_prev_rad.tolist()
    candidates = one.pitch_roll(f, xyz, pitch, roll, None,
                                None if roll is not None else one.free_q5(f, prev))
    if prev is None:
        first = one.first_confirmed(f, candidates, xyz, POSITION_TOL_M)
        q = None if first is None else first[0]
    else:
        valid = one.confirmed(f, candidates, xyz, POSITION_TOL_M)
        q = one.closest(valid, prev) if valid else None
    if q is None:
        _, _, reason = visarm_batch(f.arm, target.position_m[None], [pitch],
                                    None if roll is None else [roll])
        raise unreachable(profile, target, "visarm", reason_name(reason[0]),
                          f"at pitch {math.degrees(pitch):.1f} deg")
    return finish(profile, target, q, "visarm", arm=f)
