"""Closed-form core shared by the analytic IK methods (RoboEye 2/3, Visarm, Armlab).

All three arms have the same structure: a base yaw joint, three parallel pitch joints
(shoulder, elbow, wrist pitch) working in the vertical plane through the base axis, and a wrist
roll about the approach axis with the tip on it. `planar_arm` reads that structure from any DH
table that has it (alpha = +-90, 0, 0, +-90; no d offsets on joints 2-4; a5 = 0).

Tool orientation convention (world referenced, independent of the chosen branch):
- pitch: elevation of the approach axis (tip frame z, the wrist-roll axis) above the horizontal,
  measured towards the target's radial direction: -90 deg points straight down, 0 points
  horizontally away from the base, +90 straight up.
- roll: the wrist-roll joint variable q5 of the configuration whose base faces the target; a
  configuration reaching over its back (base turned by 180 deg) uses q5 = roll + 180 deg, which
  gives the same tool rotation.
- free roll (roll None, a target that asks for none): the roll does not constrain the solve,
  so every base branch is tried with a wrist roll within its limits: `PlanarArm.free_q5`
  (the jaws at roll 0 up to their half-turn symmetry, of the smallest magnitude: 0 on every
  shipped profile), or the previous configuration's q5 for a closest-configuration search.

Every solver here works on batches: positions (N, 3) and per-target angles (N,), and returns
candidates with validity masks. Candidate axis order: (base facing, base reversed) x (elbow A,
elbow B).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import wraps
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from roboeye.errors import ProfileError
from roboeye.geometry import wrap_angle
from roboeye.kinematics.dh import DHChain, joint_frames
from roboeye.profiles import RobotProfile

Array = NDArray[np.float64]

#: Reasons an analytic solve fails, in the order they are reported.
OK, OUT_OF_REACH, JOINT_LIMITS, BELOW_Z_MIN = 0, 1, 2, 3
REASONS = {OUT_OF_REACH: "out_of_reach", JOINT_LIMITS: "joint_limits", BELOW_Z_MIN: "below_z_min"}

LIMIT_TOL = 1e-9  # joint limits, radians
REACH_TOL = 1e-12  # |cos(elbow)| beyond 1 still taken as reached
Z_TOL = 1e-9  # tip height below z_min still taken as above it, metres
TIE_TOL = 1e-12  # candidate scores (elbow height, joint distance) this close are a tie
_MIRROR = np.array([1.0, -1.0])  # radial direction of the planar u axis per base branch


@dataclass(frozen=True)
class PlanarArm:
    """The planar model of a yaw-pitch-pitch-pitch-roll arm (metres, radians)."""

    chain: DHChain
    d1: float
    a1: float
    s1: float  # +1 if the planar v axis points up (alpha1 = +90), -1 if down
    s4: float  # sign of alpha4
    a2: float
    a3: float
    w: Array  # wrist-pitch frame to tip, in the frame-4 planar coordinates
    offsets: Array
    lower: Array
    upper: Array
    z_min_m: float
    tool_offset_m: float
    free_q5: float  # the wrist roll of a free-roll solve (module docstring)


def _close(value: float, target: float) -> bool:
    return abs(value - target) < 1e-9


V = TypeVar("V")


def cached_by_identity(build: Callable[..., V]) -> Callable[..., V]:
    """Memoises build(obj, *args) on the identity of obj (which the cache keeps alive) and the
    args: for objects that are costly to hash (a profile hashes its whole table, a share of a
    per-call IK solve) or cannot be hashed (PlanarArm holds arrays)."""
    cache: dict[tuple[Any, ...], tuple[object, V]] = {}

    @wraps(build)
    def get(obj: object, *args: Any) -> V:
        key = (id(obj), *args)
        hit = cache.get(key)
        if hit is not None and hit[0] is obj:
            return hit[1]
        value = build(obj, *args)
        if len(cache) >= 256:
            cache.clear()
        cache[key] = (obj, value)
        return value

    return get


@cached_by_identity
def planar_arm(profile: RobotProfile, tool_offset_m: float = 0.0) -> PlanarArm:
    """The planar model of `profile`; ProfileError if its DH table lacks the structure."""
    j = profile.joints

    def need(ok: bool, key: str, expected: str) -> None:
        if not ok:
            raise ProfileError(f"{profile.path}: key '{key}': expected {expected} for the "
                               f"analytic IK (use the numeric method)")

    need(len(j) == 5, "joints", "5 joints")
    need(_close(abs(j[0].alpha_rad), math.pi / 2), "joints[0].alpha_deg", "+-90")
    need(_close(j[1].alpha_rad, 0) and _close(j[2].alpha_rad, 0), "joints[1..2].alpha_deg", "0")
    need(_close(abs(j[3].alpha_rad), math.pi / 2), "joints[3].alpha_deg", "+-90")
    need(all(_close(j[i].d_m, 0) for i in (1, 2, 3)), "joints[1..3].d_mm", "0")
    need(_close(j[4].a_m, 0), "joints[4].a_mm", "0")
    s4 = math.copysign(1.0, j[3].alpha_rad)
    d5 = j[4].d_m - tool_offset_m
    return PlanarArm(
        chain=DHChain.from_profile(profile, tool_offset_m),
        d1=j[0].d_m,
        a1=j[0].a_m,
        s1=math.copysign(1.0, j[0].alpha_rad),
        s4=s4,
        a2=j[1].a_m,
        a3=j[2].a_m,
        w=np.array([j[3].a_m, -s4 * d5]),
        offsets=np.array([x.theta_offset_rad for x in j]),
        lower=profile.lower_limits_rad,
        upper=profile.upper_limits_rad,
        z_min_m=profile.z_min_m,
        tool_offset_m=tool_offset_m,
        free_q5=_free_q5(*j[4].limits_rad),
    )


def _free_q5(lo: float, hi: float) -> float:
    """The wrist roll of a free-roll solve: of the multiples of a half turn (roll 0's jaws,
    which look the same after a half turn) within [lo, hi], the smallest; else the limit
    nearer to one."""
    options = [k * math.pi for k in range(-2, 3) if lo - LIMIT_TOL <= k * math.pi <= hi + LIMIT_TOL]
    if options:
        return min(max(min(options, key=abs), lo), hi)
    return min((lo, hi), key=lambda x: abs(math.remainder(x, math.pi)))


def branch_q5(arm: PlanarArm, roll_rad: ArrayLike | None,
              free_q5_rad: ArrayLike | None = None) -> Array:
    """q5 per base branch, shape (..., 2): roll and roll + 180 deg; for a free roll (None)
    the same on both, `free_q5_rad` (a previous configuration's, moved into the limits) or
    arm.free_q5."""
    if roll_rad is not None:
        return np.asarray(roll_rad, dtype=float)[..., None] + math.pi * np.array([0.0, 1.0])
    q5 = (np.float64(arm.free_q5) if free_q5_rad is None
          else np.clip(np.asarray(free_q5_rad, dtype=float), arm.lower[4], arm.upper[4]))
    return np.stack([q5, q5], axis=-1)


def is_planar(profile: RobotProfile) -> bool:
    try:
        planar_arm(profile)
    except ProfileError:
        return False
    return True


def _two_link(wu: Array, wv: Array, l1: float, l2: Array | float) -> tuple[Array, Array, Array]:
    """Both elbow solutions of a planar 2R arm reaching (wu, wv): angles with a new last axis
    of size 2, and the reach mask."""
    c = (wu**2 + wv**2 - l1**2 - l2**2) / (2.0 * l1 * l2)
    reach = np.abs(c) <= 1.0 + REACH_TOL
    c = np.clip(c, -1.0, 1.0)
    s = np.sqrt(1.0 - c**2)
    t2 = np.stack([np.arctan2(s, c), np.arctan2(-s, c)], axis=-1)
    l2e = np.asarray(l2)[..., None]
    t1 = np.arctan2(wv, wu)[..., None] - np.arctan2(l2e * np.sin(t2), l1 + l2e * np.cos(t2))
    return t1, t2, reach


@dataclass
class Candidates:
    """IK candidates: q (..., 4, 5) within limits where `valid`; `reason` per candidate."""

    q: Array
    valid: Array
    reason: Array
    elbow_z: Array


def _base(arm: PlanarArm, P: Array) -> tuple[Array, Array, Array, Array]:
    x, y, z = P[..., 0], P[..., 1], P[..., 2]
    psi = np.arctan2(y, x)
    rho = np.hypot(x, y)
    theta1 = psi[..., None] + math.pi * np.array([0.0, 1.0])
    u = rho[..., None] * _MIRROR - arm.a1
    v = np.broadcast_to((arm.s1 * (z - arm.d1))[..., None], u.shape)
    return theta1, u, v, z


def _wrap(x: Array, lo: float) -> Array:
    """Angles moved by whole turns to the representative at or above `lo` (within a small
    tolerance); validity is then `x <= upper`."""
    y = x - (lo - LIMIT_TOL)
    y -= (2.0 * math.pi) * np.floor(y * (0.5 / math.pi))
    return y + (lo - LIMIT_TOL)


def _assemble(
    arm: PlanarArm, theta1: Array, t2: Array, t3: Array, t4: Array, q5: Array,
    reach: Array, tip_z: Array, roll_symmetry_rad: float | None = None,
) -> Candidates:
    """Joint vectors from DH angles (branch axis 2, elbow axis 2) with validity and reasons.
    `theta1`, `q5` (branch_q5) and `reach` have the branch axis last; `tip_z` (the full
    tool's tip height) broadcasts to the (..., 2, 2) candidate shape. With a roll symmetry
    (a symmetric object), q5 is the equivalent roll of smallest magnitude."""
    lo, up, off = arm.lower, arm.upper, arm.offsets
    shape = np.broadcast_shapes(t2.shape, t4.shape)
    q1 = _wrap(theta1 - off[0], lo[0])
    if roll_symmetry_rad is not None:
        half = roll_symmetry_rad / 2.0
        q5 = np.mod(q5 + half, roll_symmetry_rad) - half
    q5 = _wrap(q5, lo[4])
    ok15 = (q1 <= up[0] + LIMIT_TOL) & (q5 <= up[4] + LIMIT_TOL)
    q2 = _wrap(t2 - off[1], lo[1])
    q3 = _wrap(t3 - off[2], lo[2])
    q4 = _wrap(t4 - off[3], lo[3])
    in_limits = (ok15[..., None] & (q2 <= up[1] + LIMIT_TOL) & (q3 <= up[2] + LIMIT_TOL)
                 & (q4 <= up[3] + LIMIT_TOL))
    reach4 = reach[..., None]
    above = tip_z >= arm.z_min_m - Z_TOL
    reason = np.where(~reach4, OUT_OF_REACH,
                      np.where(~in_limits, JOINT_LIMITS, np.where(~above, BELOW_Z_MIN, OK)))
    reason = np.broadcast_to(reason, shape)
    q = np.stack([np.broadcast_to(q1[..., None], shape), np.broadcast_to(q2, shape),
                  np.broadcast_to(q3, shape), np.broadcast_to(q4, shape),
                  np.broadcast_to(q5[..., None], shape)], axis=-1)
    flat = (*shape[:-2], 4)
    elbow_z = np.broadcast_to(arm.d1 + arm.s1 * arm.a2 * np.sin(t2), shape)
    return Candidates(
        q=q.reshape(*flat, 5),
        valid=(reason == OK).reshape(flat),
        reason=reason.reshape(flat),
        elbow_z=elbow_z.reshape(flat),
    )


def candidates_pitch_roll(
    arm: PlanarArm, positions_m: ArrayLike, pitch_rad: ArrayLike, roll_rad: ArrayLike | None,
    roll_symmetry_rad: float | None = None, free_q5_rad: ArrayLike | None = None,
) -> Candidates:
    """Every base/elbow solution for tip positions with a given pitch and roll: q (..., 4, 5).
    `roll_symmetry_rad`: the roll only matters modulo this (a symmetric object's yaw); a roll
    of None is free (branch_q5)."""
    P = np.asarray(positions_m, dtype=float)
    pitch = np.asarray(pitch_rad, dtype=float)
    theta1, u, v, z = _base(arm, P)
    du = np.cos(pitch)[..., None] * _MIRROR
    dv = np.broadcast_to((arm.s1 * np.sin(pitch))[..., None], du.shape)
    phi = np.arctan2(dv, du) + arm.s4 * math.pi / 2  # angle of x4 in the plane
    cphi, sphi = np.cos(phi), np.sin(phi)
    wu = u - (cphi * arm.w[0] - sphi * arm.w[1])
    wv = v - (sphi * arm.w[0] + cphi * arm.w[1])
    t2, t3, reach = _two_link(wu, wv, arm.a2, arm.a3)
    t4 = phi[..., None] - t2 - t3
    tip_z = z + arm.tool_offset_m * np.sin(pitch)
    return _assemble(arm, theta1, t2, t3, t4, branch_q5(arm, roll_rad, free_q5_rad), reach,
                     tip_z[..., None, None], roll_symmetry_rad)


def candidates_wrist(
    arm: PlanarArm, positions_m: ArrayLike, wrist_rad: ArrayLike, q5_rad: ArrayLike
) -> Candidates:
    """Every base/elbow solution with the wrist-pitch joint variable fixed per base branch:
    `wrist_rad` and `q5_rad` (branch_q5) have shape (..., 2), one per branch. Used by
    RoboEye's method 3."""
    P = np.asarray(positions_m, dtype=float)
    theta1, u, v, z = _base(arm, P)
    t4 = np.asarray(wrist_rad, dtype=float) + arm.offsets[3]
    # Elbow-to-tip as one rigid link when q4 is fixed: L = (a3, 0) + R(t4) w.
    Lu = arm.a3 + np.cos(t4) * arm.w[0] - np.sin(t4) * arm.w[1]
    Lv = np.sin(t4) * arm.w[0] + np.cos(t4) * arm.w[1]
    ell = np.hypot(Lu, Lv)
    gamma = np.arctan2(Lv, Lu)
    t2, t3p, reach = _two_link(u, v, arm.a2, ell)
    t3 = t3p - gamma[..., None]
    t4e = t4[..., None]
    if arm.tool_offset_m:
        phi_z = t2 + t3 + t4e - arm.s4 * math.pi / 2  # approach axis angle in the plane
        tip_z = z[..., None, None] + arm.tool_offset_m * arm.s1 * np.sin(phi_z)
    else:
        tip_z = z[..., None, None]
    return _assemble(arm, theta1, t2, t3, t4e, np.asarray(q5_rad, dtype=float), reach, tip_z)


def candidates_at_limits(arm: PlanarArm, positions_m: ArrayLike, q5_rad: ArrayLike
                         ) -> Candidates:
    """The solutions a wrist scan on a grid can miss, for targets (n, 3) with q5 per branch
    (n, 2): q (n, 32, 5). With the wrist free, a target's solutions form curves in (q2, q3,
    q4); a piece of curve within the limits narrower than a grid step ends where q2, q3 or q4
    meets a limit, or (a piece bounded by the reach alone) spans the wrist angle where the
    elbow-to-tip link is longest or shortest. So: q4 at each limit and at those two angles,
    and q2 or q3 at each limit with the other two joints solved as a planar 2R arm. (A piece
    ended by a tool's tip meeting z_min is not covered.)"""
    P = np.asarray(positions_m, dtype=float)
    q5 = np.asarray(q5_rad, dtype=float)
    theta1, u, v, z = _base(arm, P)
    off, lo, up = arm.offsets, arm.lower, arm.upper
    w_len, omega = math.hypot(*arm.w), math.atan2(arm.w[1], arm.w[0])
    q4 = np.array([lo[3], up[3], -omega - off[3], math.pi - omega - off[3]])
    parts = [candidates_wrist(arm, P[:, None, :], np.stack([q4, q4], axis=-1)[None],
                              q5[:, None, :])]
    for t2 in (lo[1] + off[1], up[1] + off[1]):  # the elbow fixed: elbow to tip is a 2R arm
        t23, rel, reach = _two_link(u - arm.a2 * math.cos(t2), v - arm.a2 * math.sin(t2),
                                    arm.a3, w_len)
        parts.append(_pinned(arm, theta1, z, np.full_like(t23, t2), t23 - t2, rel - omega,
                             q5, reach))
    for t3 in (lo[2] + off[2], up[2] + off[2]):  # shoulder to wrist rigid: a 2R arm again
        mu = math.atan2(arm.a3 * math.sin(t3), arm.a2 + arm.a3 * math.cos(t3))
        m_len = math.hypot(arm.a2 + arm.a3 * math.cos(t3), arm.a3 * math.sin(t3))
        alpha, beta, reach = _two_link(u, v, m_len, w_len)
        parts.append(_pinned(arm, theta1, z, alpha - mu, np.full_like(alpha, t3),
                             beta + mu - t3 - omega, q5, reach))
    n = len(P)
    return Candidates(q=np.concatenate([c.q.reshape(n, -1, 5) for c in parts], axis=1),
                      valid=np.concatenate([c.valid.reshape(n, -1) for c in parts], axis=1),
                      reason=np.concatenate([c.reason.reshape(n, -1) for c in parts], axis=1),
                      elbow_z=np.concatenate([c.elbow_z.reshape(n, -1) for c in parts], axis=1))


def _pinned(arm: PlanarArm, theta1: Array, z: Array, t2: Array, t3: Array, t4: Array,
            q5: Array, reach: Array) -> Candidates:
    """_assemble for DH angles (n, 2, 2) of candidates_at_limits, with the tool's tip height."""
    tip_z = z[..., None, None] + arm.tool_offset_m * arm.s1 * np.sin(
        t2 + t3 + t4 - arm.s4 * math.pi / 2)
    return _assemble(arm, theta1, t2, t3, t4, q5, reach, tip_z)


def wrist_down_sign(arm: PlanarArm) -> Array:
    """Per base branch, the sign of q4 that turns the approach axis towards the ground."""
    return -arm.s1 * _MIRROR


def failure_reason(reason: Array) -> Array:
    """Per target (last axis = candidates), the most telling reason no candidate is valid:
    below z_min if a candidate only failed that, else joint limits if the geometry reaches,
    else out of reach."""
    r = np.asarray(reason)
    return np.where(np.any(r == OK, axis=-1), OK,
                    np.where(np.any(r == BELOW_Z_MIN, axis=-1), BELOW_Z_MIN,
                             np.where(np.any(r == JOINT_LIMITS, axis=-1), JOINT_LIMITS,
                                      OUT_OF_REACH)))


def select(cand: Candidates, policy: str, q_prev: Array | None = None) -> tuple[Array, Array]:
    """One candidate per target over the last candidate axis: 'elbow_up' (highest elbow),
    'first' (candidate order) or 'closest' (to q_prev); of scores within TIE_TOL, the first.
    Returns (q (..., 5), found (...))."""
    if policy == "closest" and q_prev is not None:
        score = np.linalg.norm(cand.q - q_prev, axis=-1)
    elif policy == "elbow_up":
        score = -cand.elbow_z
    else:
        score = np.broadcast_to(np.arange(cand.valid.shape[-1], dtype=float), cand.valid.shape)
    score = np.where(cand.valid, score, np.inf)
    # Scores equal to rounding (mirror-image configurations) count as equal: the first wins.
    best = np.argmax(score <= np.min(score, axis=-1, keepdims=True) + TIE_TOL, axis=-1)
    q = np.take_along_axis(cand.q, best[..., None, None], axis=-2)[..., 0, :]
    return q, np.any(cand.valid, axis=-1)


def tool_pitch_roll(arm: PlanarArm, q_rad: ArrayLike) -> tuple[Array, Array]:
    """(pitch, roll) of configurations in this module's convention."""
    frames = joint_frames(arm.chain, q_rad)
    tip = frames[..., -1, :3, 3]
    z4 = frames[..., 4, :3, 2]
    psi = np.arctan2(tip[..., 1], tip[..., 0])
    radial = np.stack([np.cos(psi), np.sin(psi)], axis=-1)
    pitch = np.arctan2(z4[..., 2], np.sum(z4[..., :2] * radial, axis=-1))
    q = np.asarray(q_rad, dtype=float)
    facing = np.cos(q[..., 0] + arm.offsets[0] - psi) >= 0
    roll = np.where(facing, q[..., 4], q[..., 4] - math.pi)
    return pitch, wrap_angle(roll)


def _frame4(arm: PlanarArm, positions_m: ArrayLike, pitch_rad: ArrayLike) -> Array:
    """R_base_4 (the wrist-pitch frame, z = approach axis) for the given pitch: (..., 3, 3)."""
    P = np.asarray(positions_m, dtype=float)
    pitch = np.asarray(pitch_rad, dtype=float)
    psi = np.arctan2(P[..., 1], P[..., 0])
    zeros = np.zeros_like(psi)
    radial = np.stack([np.cos(psi), np.sin(psi), zeros], axis=-1)
    up = np.stack([zeros, zeros, np.ones_like(psi)], axis=-1)
    z4 = np.cos(pitch)[..., None] * radial + np.sin(pitch)[..., None] * up
    phi = np.arctan2(arm.s1 * np.sin(pitch), np.cos(pitch)) + arm.s4 * math.pi / 2
    x4 = np.cos(phi)[..., None] * radial + (arm.s1 * np.sin(phi))[..., None] * up
    return np.stack([x4, np.cross(z4, x4), z4], axis=-1)


def tool_rotation(arm: PlanarArm, positions_m: ArrayLike, pitch_rad: ArrayLike,
                  roll_rad: ArrayLike) -> Array:
    """R_base_tip of tips at `positions_m` (..., 3) with the given pitch and roll: (..., 3, 3)."""
    R4 = _frame4(arm, positions_m, pitch_rad)
    t5 = np.asarray(roll_rad, dtype=float) + arm.offsets[4]
    alpha5 = arm.chain.alpha_rad[4]
    c, s = np.cos(t5), np.sin(t5)
    ca, sa = math.cos(alpha5), math.sin(alpha5)
    R45 = np.zeros((*t5.shape, 3, 3))
    R45[..., 0, 0], R45[..., 0, 1], R45[..., 0, 2] = c, -s * ca, s * sa
    R45[..., 1, 0], R45[..., 1, 1], R45[..., 1, 2] = s, c * ca, -c * sa
    R45[..., 2, 1], R45[..., 2, 2] = sa, ca
    return R4 @ R45


def yaw_turns(symmetry_rad: float) -> int:
    """How many yaws roll_for_jaw_yaw tries: yaw + m * symmetry for m below this. Turns a
    half turn apart give the same roll (the jaws' own symmetry), so of a symmetry that
    divides a full turn an even number of times only the first half is tried."""
    turns = max(1, min(8, round(2 * math.pi / symmetry_rad)))
    if turns % 2 == 0 and abs(turns * symmetry_rad - 2 * math.pi) < 1e-9:
        return turns // 2
    return turns


def roll_for_jaw_yaw(arm: PlanarArm, positions_m: ArrayLike, pitch_rad: ArrayLike,
                     yaw_rad: ArrayLike, symmetry_rad: float) -> Array:
    """The smallest roll that makes the jaw axis (tip frame x), seen from above, parallel to
    the object's yaw or to the yaw turned by a multiple of its symmetry (a parallel-jaw
    gripper is symmetric under a half turn).

    For a square block (90 deg symmetry) and a vertical approach this is Armlab's rule of
    turning the wrist by 90 deg when the base passes +-45 deg. For a tilted approach the
    projection of the jaw axis is aligned exactly; a horizontal approach cannot turn it."""
    pitch = np.asarray(pitch_rad, dtype=float)
    R4 = _frame4(arm, positions_m, pitch)
    # Jaw axis at roll r: cos(t) x4 + sin(t) y4 with t = r + theta_offset_5 (R45's first column).
    a, b = R4[..., :, 0], R4[..., :, 1]
    yaw = np.asarray(yaw_rad, dtype=float)
    turns = yaw_turns(symmetry_rad)
    best = None
    for m in range(turns):
        d = yaw + m * symmetry_rad
        A = a[..., 0] * np.sin(d) - a[..., 1] * np.cos(d)
        B = b[..., 0] * np.sin(d) - b[..., 1] * np.cos(d)
        t = np.arctan2(-A, B) - arm.offsets[4]
        r = np.mod(t + math.pi / 2, math.pi) - math.pi / 2  # the jaw's half-turn symmetry
        # Equal magnitudes (to rounding, e.g. a vertical approach): the first turn wins.
        best = r if best is None else np.where(np.abs(r) < np.abs(best) - TIE_TOL, r, best)
    assert best is not None
    return best
