"""planar.py's candidate solvers for ONE target, in `math` on Python floats.

A planner asks for one pose at a time, and on 1-element arrays numpy's per-call overhead is
most of the cost (about 1 ms per solve, against tens of microseconds for the same closed form
on floats). These functions follow planar.py's formulas and its candidate order (base facing,
base reversed) x (elbow A, elbow B), so they agree with it to rounding; but they return only
the valid candidates. Why a target fails is left to planar.py's batch functions, which the
IK methods run on that (rare) path, so the reasons stay those of one implementation.

Everything takes the arm as `Floats` (`of_profile` or `floats`), looked up once per solve:
the per-candidate code then reads plain floats, with the wrap origins and limit bounds of
planar._wrap precomputed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

from roboeye.kinematics.dh import DHChain, tip_position
from roboeye.kinematics.planar import (
    LIMIT_TOL,
    REACH_TOL,
    TIE_TOL,
    Z_TOL,
    PlanarArm,
    cached_by_identity,
    planar_arm,
    yaw_turns,
)
from roboeye.profiles import RobotProfile

_HALF_PI = math.pi / 2
_TWO_PI = 2.0 * math.pi
_INV_TWO_PI = 0.5 / math.pi
_MIRROR = (1.0, -1.0)  # radial direction of the planar u axis per base branch

#: A valid candidate: joint variables (within the limits up to LIMIT_TOL) and its shoulder's
#: DH angle t2, which gives its elbow's height d1 + s1 a2 sin(t2) (the elbow-up preference)
#: when a choice needs it. Plain tuples: thousands are built per second.
Solution = tuple[list[float], float]
#: Per base branch, (q1, q5) where both are within their limits, else None.
Ends = tuple[tuple[float, float] | None, tuple[float, float] | None]


class Floats(NamedTuple):
    """A PlanarArm as Python floats, plus what every candidate needs precomputed."""

    arm: PlanarArm
    chain: DHChain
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
    base: list[float]  # planar._wrap's origin per joint: lower - LIMIT_TOL
    top: list[float]  # the validity bound per joint: upper + LIMIT_TOL
    z_floor: float  # z_min - Z_TOL
    tool: float
    tool_s1: float  # tool * s1, the tool's height per sine of the approach angle
    s4_half_pi: float  # s4 * pi / 2, the approach axis's angle from x4
    s1_a2: float  # s1 * a2, the elbow's height per sine of the shoulder angle
    a2_sq: float
    elbow: tuple[float, ...]  # what _emit reads, unpacked at once: offset, wrap origin and
    # validity bound of q2, the same of q3
    wrist: tuple[float, ...]  # offset, wrap origin and validity bound of q4
    ends: tuple[float, ...]  # _ends's: offset, wrap origin and validity bound of q1, and the
    # wrap origin and validity bound of q5
    links: tuple[float, ...]  # pitch_roll's: a1, a2, a2^2, a3, a3^2, 2 a2 a3, w0, w1
    free_q5: float  # PlanarArm.free_q5


@cached_by_identity
def floats(arm: PlanarArm) -> Floats:
    """The arm's Floats, built once per PlanarArm."""
    off, lower, upper = arm.offsets.tolist(), arm.lower.tolist(), arm.upper.tolist()
    base, top = [lo - LIMIT_TOL for lo in lower], [up + LIMIT_TOL for up in upper]
    s1_a2 = arm.s1 * arm.a2
    return Floats(arm, arm.chain, arm.d1, arm.a1, arm.s1, arm.s4, arm.a2, arm.a3,
                  float(arm.w[0]), float(arm.w[1]), off, lower, upper, base, top,
                  arm.z_min_m - Z_TOL, arm.tool_offset_m, arm.tool_offset_m * arm.s1,
                  arm.s4 * math.pi / 2, s1_a2, arm.a2 * arm.a2,
                  (off[1], base[1], top[1], off[2], base[2], top[2]),
                  (off[3], base[3], top[3]), (off[0], base[0], top[0], base[4], top[4]),
                  (arm.a1, arm.a2, arm.a2 * arm.a2, arm.a3, arm.a3 * arm.a3,
                   2.0 * arm.a2 * arm.a3, float(arm.w[0]), float(arm.w[1])), arm.free_q5)


@cached_by_identity
def of_profile(profile: RobotProfile, tool_offset_m: float = 0.0) -> Floats:
    """floats(planar_arm(profile, tool_offset_m)) in one cache lookup."""
    return floats(planar_arm(profile, tool_offset_m))


def _wrap(x: float, base: float) -> float:
    """planar._wrap on a float, `base` = lower - LIMIT_TOL: the representative at or above
    it, which is valid if it is at most upper + LIMIT_TOL."""
    y = x - base
    return y - _TWO_PI * math.floor(y * _INV_TWO_PI) + base


def _elbows(r2: float, l1: float, l1_sq: float, l2: float, l2_sq: float, two_l1_l2: float
            ) -> tuple[float, float] | None:
    """planar._two_link for a planar 2R arm reaching a point at squared distance r2: (e, g)
    with the solutions (shoulder, elbow) = (toward - g, e) and (toward + g, -e), `toward`
    the point's angle; None if unreached. atan2 is odd in y, so elbow B mirrors elbow A."""
    c = (r2 - l1_sq - l2_sq) / two_l1_l2
    if not abs(c) <= 1.0 + REACH_TOL:
        return None
    c = 1.0 if c > 1.0 else -1.0 if c < -1.0 else c
    s = math.sqrt(1.0 - c * c)
    return math.atan2(s, c), math.atan2(l2 * s, l1 + l2 * c)


def free_q5(f: Floats, q_prev_rad: Sequence[float] | None) -> float:
    """planar.branch_q5's q5 of a free roll: the previous configuration's, moved into the
    limits, or the arm's."""
    if q_prev_rad is None:
        return f.free_q5
    return min(max(q_prev_rad[4], f.lower[4]), f.upper[4])


def _ends(f: Floats, psi: float, roll_rad: float | None, roll_symmetry_rad: float | None,
          free_q5_rad: float | None = None) -> Ends:
    """Per base branch, q1 (facing the target's azimuth psi, or reversed) and q5 (planar.
    branch_q5: a roll of None is free, q5 = free_q5_rad or the arm's on both)."""
    off1, base1, top1, base5, top5 = f.ends
    q1a, q1b = _wrap(psi - off1, base1), _wrap(psi + math.pi - off1, base1)
    if roll_rad is None:
        q5a = q5b = f.free_q5 if free_q5_rad is None else free_q5_rad
    else:
        q5a, q5b = roll_rad, roll_rad + math.pi
    if roll_symmetry_rad is not None:
        half = roll_symmetry_rad / 2.0
        q5a, q5b = (q5a + half) % roll_symmetry_rad - half, (q5b + half) % roll_symmetry_rad - half
    q5a, q5b = _wrap(q5a, base5), _wrap(q5b, base5)
    return ((q1a, q5a) if q1a <= top1 and q5a <= top5 else None,
            (q1b, q5b) if q1b <= top1 and q5b <= top5 else None)


def _emit(elbow: tuple[float, ...], ends: tuple[float, float], t2: float, t3: float,
          q4: float, out: list[Solution]) -> None:
    """Appends the candidate if its shoulder and elbow are within their limits (q4 is);
    `elbow` is Floats.elbow."""
    off2, base2, top2, off3, base3, top3 = elbow
    q2 = _wrap(t2 - off2, base2)
    if q2 <= top2:
        q3 = _wrap(t3 - off3, base3)
        if q3 <= top3:
            out.append(([ends[0], q2, q3, q4, ends[1]], t2))


def pitch_roll(f: Floats, position_m: Sequence[float], pitch_rad: float,
               roll_rad: float | None, roll_symmetry_rad: float | None = None,
               free_q5_rad: float | None = None) -> list[Solution]:
    """planar.candidates_pitch_roll for one target: its valid candidates, in order (a roll of
    None is free, see _ends)."""
    x, y, z = position_m
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    out: list[Solution] = []
    if not z + f.tool * sp >= f.z_floor:
        return out
    ends = _ends(f, math.atan2(y, x), roll_rad, roll_symmetry_rad, free_q5_rad)
    rho = math.hypot(x, y)
    a1, a2, a2_sq, a3, a3_sq, two_a2_a3, w0, w1 = f.links
    v = f.s1 * (z - f.d1)
    dv = f.s1 * sp
    off4, base4, top4 = f.wrist
    for b in (0, 1):
        end = ends[b]
        if end is None:
            continue
        phi = math.atan2(dv, cp * _MIRROR[b]) + f.s4_half_pi  # angle of x4 in the plane
        cphi, sphi = math.cos(phi), math.sin(phi)
        wu = rho * _MIRROR[b] - a1 - (cphi * w0 - sphi * w1)
        wv = v - (sphi * w0 + cphi * w1)
        elbows = _elbows(wu * wu + wv * wv, a2, a2_sq, a3, a3_sq, two_a2_a3)
        if elbows is None:
            continue
        e, g = elbows
        toward = math.atan2(wv, wu)
        for t2, t3 in ((toward - g, e), (toward + g, -e)):
            q4 = _wrap(phi - t2 - t3 - off4, base4)
            if q4 <= top4:
                _emit(f.elbow, end, t2, t3, q4, out)
    return out


class Branches(NamedTuple):
    """Method 3's target seen from both base branches: their (q1, q5), the target height,
    and per branch its coordinates (u, v) in the arm's plane from the shoulder, their
    squared length and their angle."""

    ends: Ends
    z: float
    u: tuple[float, float]
    v: float
    r2: tuple[float, float]
    toward: tuple[float, float]


def branches(f: Floats, position_m: Sequence[float], roll_rad: float | None,
             free_q5_rad: float | None = None) -> Branches:
    """Method 3's view of one target: what every wrist link's solve shares (a roll of None
    is free, see _ends)."""
    x, y, z = position_m
    rho = math.hypot(x, y)
    u0, u1 = rho * _MIRROR[0] - f.a1, rho * _MIRROR[1] - f.a1
    v = f.s1 * (z - f.d1)
    return Branches(_ends(f, math.atan2(y, x), roll_rad, None, free_q5_rad), z, (u0, u1), v,
                    (u0 * u0 + v * v, u1 * u1 + v * v), (math.atan2(v, u0), math.atan2(v, u1)))


class WristLink(NamedTuple):
    """Method 3's elbow-to-tip as one rigid link, for one wrist angle on one base branch."""

    t4: float  # the wrist's DH angle
    q4: float  # its joint variable (within its limits)
    lu: float  # the link in the forearm's frame (u along it)
    lv: float
    length: float
    length_sq: float
    two_a2_length: float  # planar._two_link's denominator
    angle: float  # of the link from the forearm axis


def wrist_links(f: Floats, delta_rad: float) -> tuple[WristLink | None, WristLink | None]:
    """Per base branch, the link with the wrist bent by `delta_rad` towards the ground (see
    planar.wrist_down_sign); None where q4 is outside its limits. It depends on the arm
    only, so a scan computes it once per delta."""
    out: list[WristLink | None] = []
    for b in (0, 1):
        t4 = delta_rad * (-f.s1 * _MIRROR[b]) + f.offsets[3]
        q4 = _wrap(t4 - f.offsets[3], f.base[3])
        c4, s4 = math.cos(t4), math.sin(t4)
        lu = f.a3 + c4 * f.w0 - s4 * f.w1
        lv = s4 * f.w0 + c4 * f.w1
        length = math.hypot(lu, lv)
        out.append(WristLink(t4, q4, lu, lv, length, length * length, 2.0 * f.a2 * length,
                             math.atan2(lv, lu)) if q4 <= f.top[3] else None)
    return out[0], out[1]


def wrist_roll(f: Floats, br: Branches, b: int, link: WristLink | None,
               near: tuple[float, float, float] | None = None) -> list[Solution]:
    """planar.candidates_wrist_roll for one target at one wrist angle of method 3 (`link`
    from wrist_links) on base branch b (0 facing, 1 reversed): its valid candidates, in
    order. near = (p2, p3, rest): only those with (q2 - p2)^2 + (q3 - p3)^2 <= rest (the
    ones a closest-configuration search can still use)."""
    out: list[Solution] = []
    ends = br.ends[b]
    if ends is None or link is None or not (f.tool or br.z >= f.z_floor):
        return out
    t4, q4, _, _, length, length_sq, two_a2_length, angle = link
    c = (br.r2[b] - f.a2_sq - length_sq) / two_a2_length  # _elbows, inline: the inner loop
    if not abs(c) <= 1.0 + REACH_TOL:
        return out
    c = 1.0 if c > 1.0 else -1.0 if c < -1.0 else c
    s = math.sqrt(1.0 - c * c)
    e, g = math.atan2(s, c), math.atan2(length * s, f.a2 + length * c)
    toward = br.toward[b]
    off2, base2, top2, off3, base3, top3 = f.elbow
    p2, p3, rest = (0.0, 0.0, math.inf) if near is None else near
    for t2, t3 in ((toward - g, e - angle), (toward + g, -e - angle)):
        # With a tool, the tip's height depends on the approach axis's angle.
        if f.tool and not br.z + f.tool_s1 * math.sin(t2 + t3 + t4 - f.s4_half_pi) >= f.z_floor:
            continue
        y = t2 - off2 - base2  # _emit, inline: this is method 3's inner loop
        q2 = y - _TWO_PI * math.floor(y * _INV_TWO_PI) + base2
        y = t3 - off3 - base3
        q3 = y - _TWO_PI * math.floor(y * _INV_TWO_PI) + base3
        if q2 <= top2 and q3 <= top3 and (q2 - p2) ** 2 + (q3 - p3) ** 2 <= rest:
            out.append(([ends[0], q2, q3, q4, ends[1]], t2))
    return out


def wrist_roll_both(f: Floats, br: Branches,
                    links: tuple[WristLink | None, WristLink | None]) -> list[Solution]:
    """wrist_roll on both base branches, in candidate order."""
    return wrist_roll(f, br, 0, links[0]) + wrist_roll(f, br, 1, links[1])


def wrist_hit(f: Floats, br: Branches,
              links: tuple[WristLink | None, WristLink | None]) -> bool:
    """Whether wrist_roll_both has a candidate (the reversed base is solved only if needed)."""
    return bool(wrist_roll(f, br, 0, links[0])) or bool(wrist_roll(f, br, 1, links[1]))


class Reference(NamedTuple):
    """A previous configuration p seen from a target on one base branch, for lower bounds of
    (q2 - p2)^2 + (q3 - p3)^2 over the candidates with a given wrist link (method 3's
    closest-configuration search). With the link fixed, the shoulder S, elbow E and target
    T form a triangle with sides a2, the link's length and r = |T - S|, so:
    - the elbow moves at most a2 per radian of q2, and |T - E| must become the link's
      length: |dq2| >= | length - |T - E_p| | / a2;
    - the elbow's angle is +-e with cos e fixed by the three sides (planar._two_link), and
      |dq3| >= |cos(t3_p + link angle) - cos e| (acos is at least 1-Lipschitz);
    - the tip of p's shoulder and elbow with this link moves at most r |dq2| + length |dq3|
      on the way to T: |dq2, dq3|^2 >= |T - that tip|^2 / (r^2 + length^2)."""

    du: float  # T - E_p in p's forearm frame
    dv: float
    elbow_distance: float  # |T - E_p|
    r2: float  # r^2
    a2: float
    c3: float  # cos, sin of p's elbow DH angle
    s3: float
    cos_num: float  # r^2 - a2^2, the elbow cosine's numerator less the link's length^2


def reference(f: Floats, br: Branches, b: int, q_prev_rad: Sequence[float]) -> Reference:
    """q_prev_rad's Reference for the target `br` on base branch b."""
    t2 = q_prev_rad[1] + f.offsets[1]
    t3 = q_prev_rad[2] + f.offsets[2]
    du, dv = br.u[b] - f.a2 * math.cos(t2), br.v - f.a2 * math.sin(t2)
    c, s = math.cos(t2 + t3), math.sin(t2 + t3)
    r2 = br.r2[b]
    return Reference(c * du + s * dv, c * dv - s * du, math.hypot(du, dv), r2, f.a2,
                     math.cos(t3), math.sin(t3), r2 - f.a2_sq)


def _best(solutions: Sequence[Solution], scores: list[float]) -> list[float]:
    """planar.select on floats: the lowest score, the first of those within TIE_TOL of it."""
    top = min(scores) + TIE_TOL
    for s, v in zip(solutions, scores, strict=True):
        if v <= top:
            return s[0]
    raise ValueError("no candidate scores")  # unreachable: min(scores) is among them


def elbow_up(f: Floats, solutions: Sequence[Solution]) -> list[float]:
    """planar.select's 'elbow_up': the highest elbow."""
    if len(solutions) == 1:
        return solutions[0][0]
    return _best(solutions, [-(f.d1 + f.s1_a2 * math.sin(s[1])) for s in solutions])


def closest(solutions: Sequence[Solution], q_prev_rad: Sequence[float]) -> list[float]:
    """planar.select's 'closest': nearest to q_prev in joint space."""
    return _best(solutions, [math.dist(s[0], q_prev_rad) for s in solutions])


def _fk_ok(f: Floats, s: Solution, position_m: Sequence[float], tol_m: float) -> bool:
    return math.dist(tip_position(f.chain, s[0]), position_m) <= tol_m


def confirmed(f: Floats, solutions: Sequence[Solution], position_m: Sequence[float],
              tol_m: float) -> list[Solution]:
    """The solutions whose FK tip is within tol_m of the position (Visarm's check)."""
    return [s for s in solutions if _fk_ok(f, s, position_m, tol_m)]


def first_confirmed(f: Floats, solutions: Sequence[Solution], position_m: Sequence[float],
                    tol_m: float) -> Solution | None:
    """confirmed(...)[0], checking only up to it (None if none is)."""
    return next((s for s in solutions if _fk_ok(f, s, position_m, tol_m)), None)


def tool_pitch(f: Floats, q_rad: Sequence[float], position_m: Sequence[float]) -> float:
    """planar.tool_pitch_roll's pitch for a configuration whose tip is at `position_m`: the
    approach axis's angle in the arm's plane, seen from the side facing the tip."""
    off = f.offsets
    phi_z = (q_rad[1] + off[1]) + (q_rad[2] + off[2]) + (q_rad[3] + off[3]) - f.s4_half_pi
    psi = math.atan2(position_m[1], position_m[0])
    facing = math.cos(q_rad[0] + off[0] - psi) >= 0
    return math.atan2(f.s1 * math.sin(phi_z), math.cos(phi_z) * (1.0 if facing else -1.0))


def jaw_roll(f: Floats, position_m: Sequence[float], pitch_rad: float, yaw_rad: float,
             symmetry_rad: float) -> float:
    """planar.roll_for_jaw_yaw for one target: the smallest roll aligning the jaw axis (seen
    from above) with the yaw modulo the symmetry."""
    psi = math.atan2(position_m[1], position_m[0])
    cpsi, spsi = math.cos(psi), math.sin(psi)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    phi = math.atan2(f.s1 * sp, cp) + f.s4_half_pi
    cphi, sphi = math.cos(phi), math.sin(phi)
    x40, x41, x42 = cphi * cpsi, cphi * spsi, f.s1 * sphi  # R_base_4's x4, z4; y4 = z4 x x4
    z40, z41 = cp * cpsi, cp * spsi
    y40, y41 = z41 * x42 - sp * x41, sp * x40 - z40 * x42
    best, best_abs = math.nan, math.inf
    for m in range(yaw_turns(symmetry_rad)):
        d = yaw_rad + m * symmetry_rad
        sd, cd = math.sin(d), math.cos(d)
        t = math.atan2(-(x40 * sd - x41 * cd), y40 * sd - y41 * cd) - f.offsets[4]
        r = (t + _HALF_PI) % math.pi - _HALF_PI  # the jaw's half-turn symmetry
        if abs(r) < best_abs - TIE_TOL:  # planar.roll_for_jaw_yaw's tie rule
            best, best_abs = r, abs(r)
    return best
