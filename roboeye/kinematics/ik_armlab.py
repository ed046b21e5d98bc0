"""Armlab's geometric IK for the RX200 (seed 001, II-B), usable on any planar profile.

Inputs are the position, the wrist angle psi (the approach axis's angle below the horizontal:
psi = 90 deg grasps vertically, as Armlab always asks) and the block's yaw. The wrist roll
turns the jaws to the block's yaw with the smallest wrist turn, modulo the block's 90 deg
symmetry (for a vertical grasp, Armlab's +-90 deg rule when the base passes +-45 deg).
Armlab solved the planar part with fsolve and retried with slightly different targets; here
it is closed form, and when psi is not reachable the nearest reachable pitch is used (searched
outward in PSI_STEP steps) and the result says so. One target per call at the requested
pitch runs on floats (planar_one); the batch does the pitch fallback and explains a failure.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from roboeye.kinematics import planar as pl
from roboeye.kinematics import planar_one as one
from roboeye.kinematics.ik_common import (
    IKResult,
    IKTarget,
    check_z_min,
    finish,
    reason_name,
    unreachable,
)
from roboeye.profiles import RobotProfile

Array = NDArray[np.float64]

PSI_STEP_RAD = math.radians(1.0)
BLOCK_SYMMETRY_RAD = math.pi / 2
JAW_SYMMETRY_RAD = math.pi  # a parallel-jaw gripper looks the same after a half turn


def armlab_batch(arm: pl.PlanarArm, positions_m: ArrayLike, psi_rad: ArrayLike,
                 block_yaw_rad: ArrayLike = 0.0) -> tuple[Array, Array, Array, Array]:
    """(q (N, 5), found (N,), reason (N,), pitch used (N,)) with the nearest-pitch fallback."""
    P = np.atleast_2d(np.asarray(positions_m, dtype=float))
    n = len(P)
    pitch = np.broadcast_to(-np.asarray(psi_rad, dtype=float), (n,)).copy()
    yaw = np.broadcast_to(np.asarray(block_yaw_rad, dtype=float), (n,))
    roll = pl.roll_for_jaw_yaw(arm, P, pitch, yaw, BLOCK_SYMMETRY_RAD)
    cand = pl.candidates_pitch_roll(arm, P, pitch, roll, JAW_SYMMETRY_RAD)
    q, found = pl.select(cand, "elbow_up")
    reason = pl.failure_reason(cand.reason)
    miss = np.flatnonzero(~found)
    if len(miss):
        # Offsets 0, +1, -1, +2, -2, ... steps: the nearest reachable pitch first.
        k = np.arange(1, int(math.pi / PSI_STEP_RAD) + 1)
        offsets = np.stack([k, -k], axis=1).reshape(-1) * PSI_STEP_RAD
        tried = pitch[miss, None] + offsets
        r = pl.roll_for_jaw_yaw(arm, P[miss, None, :], tried, yaw[miss, None],
                                BLOCK_SYMMETRY_RAD)
        alt = pl.candidates_pitch_roll(arm, P[miss, None, :], tried, r, JAW_SYMMETRY_RAD)
        ok_any = alt.valid.any(axis=-1)
        first = np.argmax(ok_any, axis=1)
        rows = np.arange(len(miss))
        sub = pl.Candidates(q=alt.q[rows, first], valid=alt.valid[rows, first],
                            reason=alt.reason[rows, first], elbow_z=alt.elbow_z[rows, first])
        q_alt, f_alt = pl.select(sub, "elbow_up")
        q[miss], found[miss] = q_alt, f_alt & ok_any.any(axis=1)
        pitch[miss] = np.where(found[miss], tried[rows, first], pitch[miss])
    return np.clip(q, arm.lower, arm.upper), found, reason, pitch


def solve_armlab(profile: RobotProfile, target: IKTarget) -> IKResult:
    """target.pitch_rad (default -90 deg, i.e. psi = 90 deg) and target.block_yaw_rad."""
    check_z_min(profile, target, "armlab")
    pitch = -math.pi / 2 if target.pitch_rad is None else float(target.pitch_rad)
    yaw = 0.0 if target.block_yaw_rad is None else float(target.block_yaw_rad)
    f = one.of_profile(profile, target.tool_offset_m)
    xyz = target.xyz
    roll = one.jaw_roll(f, xyz, pitch, yaw, BLOCK_SYMMETRY_RAD)
    valid = one.pitch_roll(f, xyz, pitch, roll, JAW_SYMMETRY_RAD)
    if valid:
        return finish(profile, target, one.elbow_up(f, valid), "armlab", arm=f)
    q, found, reason, used = armlab_batch(f.arm, target.position_m[None], [-pitch], [yaw])
    if not found[0]:
        raise unreachable(profile, target, "armlab", reason_name(reason[0]),
                          "at every pitch")
    notes: tuple[str, ...] = ()
    if abs(used[0] - pitch) > 1e-12:
        notes = (f"pitch fallback: requested {math.degrees(pitch):.1f} deg, "
                 f"used {math.degrees(used[0]):.1f} deg",)
    return finish(profile, target, q[0], "armlab", notes, f)
