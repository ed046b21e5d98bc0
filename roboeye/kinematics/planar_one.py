"""planar.py's candidate solvers for ONE target, in `math` on Python floats.

A planner asks for one pose at a time, and on 1-element arrays numpy's per-call overhead is
most of the cost (about 1 ms per solve, against tens of microseconds for the same closed form
on floats). These functions follow planar.py's formulas and its candidate order (base facing,
base reversed) x (elbow A, elbow B), so they agree with it to rounding; but they return only
the valid candidates. Why a target fails is left to planar.py's batch functions, which the
IK methods run on that (rare) path, so the reasons stay those of one implementation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

from roboeye.kinematics.dh import tip_position
from roboeye.kinematics.planar import (
    LIMIT_TOL,
    REACH_TOL,
    TIE_TOL,
    Z_TOL,
    PlanarArm,
    cached_by_identity,
)

_HALF_PI = math.pi / 2
_TWO_PI = 2.0 * math.pi
_MIRROR = (1.0, -1.0)  # radial direction of the planar u axis per base branch


class Solution(NamedTuple):
    """A valid candidate: joint variables (within the limits up to LIMIT_TOL) and the height
    of its elbow (the elbow-up preference)."""

    q: list[float]
    elbow_z: float


class _Floats(NamedTuple):
    d1: float
    a1: float
    s1: float
    s4: float
    a2: float
    a3: float
    w0: float
    w1: float
    offsets: list[float]
    lower: list[float]
    upper: list[float]
    z_min: float
    tool: float


@cached_by_identity
def _floats(arm: PlanarArm) -> _Floats:
    return _Floats(arm.d1, arm.a1, arm.s1, arm.s4, arm.a2, arm.a3, float(arm.w[0]),
                   float(arm.w[1]), arm.offsets.tolist(), arm.lower.tolist(),
                   arm.upper.tolist(), arm.z_min_m, arm.tool_offset_m)


def limits(arm: PlanarArm) -> tuple[list[float], list[float]]:
    """The joint limits (lower, upper) as floats."""
    f = _floats(arm)
    return f.lower, f.upper


def _wrap(x: float, lo: float) -> float:
    """planar._wrap on a float: the representative at or above `lo` (within LIMIT_TOL)."""
    base = lo - LIMIT_TOL
    y = x - base
    y -= _TWO_PI * math.floor(y * (0.5 / math.pi))
    return y + base


def _two_link(r2: float, toward: float, l1: float, l2: float, l2_sq: float
              ) -> tuple[tuple[float, float], ...]:
    """(shoulder, elbow) angles of both elbow solutions of a planar 2R arm reaching the point
    at squared distance r2 and angle `toward`, () if unreached (planar._two_link)."""
    c = (r2 - l1 * l1 - l2_sq) / (2.0 * l1 * l2)
    if not abs(c) <= 1.0 + REACH_TOL:
        return ()
    c = min(max(c, -1.0), 1.0)
    s = math.sqrt(1.0 - c * c)
    e1, e2 = math.atan2(s, c), math.atan2(-s, c)
    return ((toward - math.atan2(l2 * math.sin(e1), l1 + l2 * math.cos(e1)), e1),
            (toward - math.atan2(l2 * math.sin(e2), l1 + l2 * math.cos(e2)), e2))


class Branches(NamedTuple):
    """One target seen from both base branches: q1 and q5 where both are within their limits
    (None where not), the planar coordinates u per branch, v, the target height, and per
    branch the squared distance and angle of (u, v) from the shoulder."""

    ends: tuple[tuple[float, float] | None, tuple[float, float] | None]
    u: tuple[float, float]
    v: float
    z: float
    r2: tuple[float, float]
    toward: tuple[float, float]


def branches(arm: PlanarArm, position_m: Sequence[float], roll_rad: float,
             roll_symmetry_rad: float | None = None) -> Branches:
    return _branches(_floats(arm), position_m, roll_rad, roll_symmetry_rad)


def _branches(f: _Floats, position_m: Sequence[float], roll_rad: float,
              roll_symmetry_rad: float | None) -> Branches:
    x, y, z = position_m
    psi = math.atan2(y, x)
    rho = math.hypot(x, y)
    ends: list[tuple[float, float] | None] = []
    for b in (0, 1):
        q1 = _wrap(psi + math.pi * b - f.offsets[0], f.lower[0])
        q5 = roll_rad + math.pi * b
        if roll_symmetry_rad is not None:
            half = roll_symmetry_rad / 2.0
            q5 = (q5 + half) % roll_symmetry_rad - half
        q5 = _wrap(q5, f.lower[4])
        ok = q1 <= f.upper[0] + LIMIT_TOL and q5 <= f.upper[4] + LIMIT_TOL
        ends.append((q1, q5) if ok else None)
    u = (rho * _MIRROR[0] - f.a1, rho * _MIRROR[1] - f.a1)
    v = f.s1 * (z - f.d1)
    return Branches((ends[0], ends[1]), u, v, z, (u[0] * u[0] + v * v, u[1] * u[1] + v * v),
                    (math.atan2(v, u[0]), math.atan2(v, u[1])))


def _emit(f: _Floats, ends: tuple[float, float], t2: float, t3: float, q4: float,
          out: list[Solution]) -> None:
    """Appends the candidate if its shoulder and elbow are within their limits (q4 is)."""
    q2 = _wrap(t2 - f.offsets[1], f.lower[1])
    q3 = _wrap(t3 - f.offsets[2], f.lower[2])
    if q2 <= f.upper[1] + LIMIT_TOL and q3 <= f.upper[2] + LIMIT_TOL:
        out.append(Solution([ends[0], q2, q3, q4, ends[1]], f.d1 + f.s1 * f.a2 * math.sin(t2)))


def pitch_roll(arm: PlanarArm, position_m: Sequence[float], pitch_rad: float, roll_rad: float,
               roll_symmetry_rad: float | None = None) -> list[Solution]:
    """planar.candidates_pitch_roll for one target: its valid candidates, in order."""
    f = _floats(arm)
    br = _branches(f, position_m, roll_rad, roll_symmetry_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    out: list[Solution] = []
    if not br.z + f.tool * sp >= f.z_min - Z_TOL:
        return out
    dv = f.s1 * sp
    for b in (0, 1):
        ends = br.ends[b]
        if ends is None:
            continue
        phi = math.atan2(dv, cp * _MIRROR[b]) + f.s4 * math.pi / 2  # angle of x4 in the plane
        cphi, sphi = math.cos(phi), math.sin(phi)
        wu = br.u[b] - (cphi * f.w0 - sphi * f.w1)
        wv = br.v - (sphi * f.w0 + cphi * f.w1)
        for t2, t3 in _two_link(wu * wu + wv * wv, math.atan2(wv, wu), f.a2, f.a3,
                                f.a3 * f.a3):
            q4 = _wrap(phi - t2 - t3 - f.offsets[3], f.lower[3])
            if q4 <= f.upper[3] + LIMIT_TOL:
                _emit(f, ends, t2, t3, q4, out)
    return out


class WristLink(NamedTuple):
    """Method 3's elbow-to-tip as one rigid link, for one wrist angle on one base branch."""

    t4: float  # the wrist's DH angle
    q4: float  # its joint variable (within its limits)
    length: float
    length_sq: float
    angle: float  # of the link from the forearm axis


def wrist_links(arm: PlanarArm, delta_rad: float) -> tuple[WristLink | None, WristLink | None]:
    """Per base branch, the link with the wrist bent by `delta_rad` towards the ground (see
    planar.wrist_down_sign); None where q4 is outside its limits. It depends on the arm
    only, so a scan computes it once per delta."""
    f = _floats(arm)
    out: list[WristLink | None] = []
    for b in (0, 1):
        t4 = delta_rad * (-f.s1 * _MIRROR[b]) + f.offsets[3]
        q4 = _wrap(t4 - f.offsets[3], f.lower[3])
        c4, s4 = math.cos(t4), math.sin(t4)
        lu = f.a3 + c4 * f.w0 - s4 * f.w1
        lv = s4 * f.w0 + c4 * f.w1
        ok = q4 <= f.upper[3] + LIMIT_TOL
        length = math.hypot(lu, lv)
        out.append(WristLink(t4, q4, length, length * length, math.atan2(lv, lu)) if ok
                   else None)
    return out[0], out[1]


def wrist_roll(arm: PlanarArm, br: Branches,
               links: tuple[WristLink | None, WristLink | None],
               base_branches: tuple[int, ...] = (0, 1)) -> list[Solution]:
    """planar.candidates_wrist_roll for one target at one wrist angle of method 3 (`links`
    from wrist_links): its valid candidates on the given base branches (0 facing, 1
    reversed), in order."""
    f = _floats(arm)
    out: list[Solution] = []
    for b in base_branches:
        ends, link = br.ends[b], links[b]
        if ends is None or link is None:
            continue
        for t2, t3p in _two_link(br.r2[b], br.toward[b], f.a2, link.length, link.length_sq):
            t3 = t3p - link.angle
            if f.tool:
                phi_z = t2 + t3 + link.t4 - f.s4 * math.pi / 2  # approach axis in the plane
                if not br.z + f.tool * f.s1 * math.sin(phi_z) >= f.z_min - Z_TOL:
                    continue
            elif not br.z >= f.z_min - Z_TOL:
                continue
            _emit(f, ends, t2, t3, link.q4, out)
    return out


def _best(solutions: Sequence[Solution], scores: list[float]) -> list[float]:
    """planar.select on floats: the lowest score, the first of those within TIE_TOL of it."""
    top = min(scores)
    return next(s.q for s, v in zip(solutions, scores, strict=True) if v <= top + TIE_TOL)


def elbow_up(solutions: Sequence[Solution]) -> list[float]:
    """planar.select's 'elbow_up': the highest elbow."""
    return _best(solutions, [-s.elbow_z for s in solutions])


def closest(solutions: Sequence[Solution], q_prev_rad: Sequence[float]) -> list[float]:
    """planar.select's 'closest': nearest to q_prev in joint space."""
    return _best(solutions, [math.dist(s.q, q_prev_rad) for s in solutions])


def confirmed(arm: PlanarArm, solutions: Sequence[Solution], position_m: Sequence[float],
              tol_m: float) -> list[Solution]:
    """The solutions whose FK tip is within tol_m of the position (Visarm's check)."""
    return [s for s in solutions if math.dist(tip_position(arm.chain, s.q), position_m) <= tol_m]


def tool_pitch(arm: PlanarArm, q_rad: Sequence[float], position_m: Sequence[float]) -> float:
    """planar.tool_pitch_roll's pitch for a configuration whose tip is at `position_m`: the
    approach axis's angle in the arm's plane, seen from the side facing the tip."""
    f = _floats(arm)
    phi_z = sum(q + o for q, o in zip(q_rad[1:4], f.offsets[1:4], strict=True)) - f.s4 * _HALF_PI
    psi = math.atan2(position_m[1], position_m[0])
    facing = math.cos(q_rad[0] + f.offsets[0] - psi) >= 0
    return math.atan2(f.s1 * math.sin(phi_z), math.cos(phi_z) * (1.0 if facing else -1.0))


def jaw_roll(arm: PlanarArm, position_m: Sequence[float], pitch_rad: float, yaw_rad: float,
             symmetry_rad: float) -> float:
    """planar.roll_for_jaw_yaw for one target: the smallest roll aligning the jaw axis (seen
    from above) with the yaw modulo the symmetry."""
    f = _floats(arm)
    psi = math.atan2(position_m[1], position_m[0])
    cpsi, spsi = math.cos(psi), math.sin(psi)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    phi = math.atan2(f.s1 * sp, cp) + f.s4 * math.pi / 2
    cphi, sphi = math.cos(phi), math.sin(phi)
    x4 = (cphi * cpsi, cphi * spsi, f.s1 * sphi)  # R_base_4's columns x4, z4; y4 = z4 x x4
    z4 = (cp * cpsi, cp * spsi, sp)
    y40, y41 = z4[1] * x4[2] - z4[2] * x4[1], z4[2] * x4[0] - z4[0] * x4[2]
    best, best_abs = math.nan, math.inf
    for m in range(max(1, min(8, round(2 * math.pi / symmetry_rad)))):
        d = yaw_rad + m * symmetry_rad
        sd, cd = math.sin(d), math.cos(d)
        t = math.atan2(-(x4[0] * sd - x4[1] * cd), y40 * sd - y41 * cd) - f.offsets[4]
        for k in (-math.pi, 0.0, math.pi):
            r = (t + k + math.pi) % _TWO_PI - math.pi  # geometry.wrap_angle
            if abs(r) < best_abs:
                best, best_abs = r, abs(r)
    return best
