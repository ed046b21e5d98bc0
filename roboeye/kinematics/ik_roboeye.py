"""RoboEye's three IK methods (seed 000, section IV-B).

1. General numeric on the full pose (position + rotation): roboeye.kinematics.ik_numeric.
2. Position + pitch + roll: base and roll follow directly, the planar arm in closed form;
   of the up to four solutions (base facing/reversed x elbow) the one with the elbow highest
   above the floor.
3. Position + roll: the wrist-pitch joint q4 is scanned from 0 (wrist in line with the
   forearm) towards the ground, then the other way; at each q4 the rest is closed form; the
   first q4 with a solution wins (elbow highest). Given a previous configuration, the whole
   scan is searched for the configuration closest to it in joint space.
A target without a roll leaves it free (planar.py's docstring): both base branches are tried
with a wrist roll within its limits, so a target the arm reaches only over its back is found.
The batch functions take (N, 3) positions and return (q (N, 5), found (N,), reason (N,)).
`method2`/`method3` solve one target on floats (planar_one) with the same scan order, and run
the batch functions only to explain a failure (and for the full closest-configuration scan).
"""

from __future__ import annotations

import bisect
import math
from typing import Any, NamedTuple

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
from roboeye.kinematics.ik_numeric import solve_numeric
from roboeye.profiles import RobotProfile

Array = NDArray[np.float64]

SCAN_STEP_RAD = math.radians(1.0)
COARSE_STRIDES = (24, 5)  # coarse-to-fine scan strides, in steps, before single steps
_CHUNK_ELEMENTS = 400_000  # bounds the memory of a full scan
CLOSEST_BUDGET = 48  # wrist links a per-call search visits before the vectorised scan is cheaper


def method1(profile: RobotProfile, target: IKTarget, q_prev_rad: Array | None = None
            ) -> IKResult:
    """Full pose by numeric least squares (needs target.rotation for the full pose)."""
    return solve_numeric(profile, target, q_prev_rad=q_prev_rad, method="1")


def method2_batch(arm: pl.PlanarArm, positions_m: ArrayLike, pitch_rad: ArrayLike,
                  roll_rad: ArrayLike | None) -> tuple[Array, Array, Array]:
    """Method 2 for N targets; a roll of None is free."""
    cand = pl.candidates_pitch_roll(arm, positions_m, pitch_rad, roll_rad)
    q, found = pl.select(cand, "elbow_up")
    return np.clip(q, arm.lower, arm.upper), found, pl.failure_reason(cand.reason)


def method2(profile: RobotProfile, target: IKTarget) -> IKResult:
    check_z_min(profile, target, "2")
    pitch = -math.pi / 2 if target.pitch_rad is None else float(target.pitch_rad)
    roll = None if target.roll_rad is None else float(target.roll_rad)
    f = one.of_profile(profile, target.tool_offset_m)
    valid = one.pitch_roll(f, target.xyz, pitch, roll)
    if not valid:
        _, _, reason = method2_batch(f.arm, target.position_m[None], [pitch],
                                     None if roll is None else [roll])
        raise unreachable(profile, target, "2", reason_name(reason[0]),
                          f"at pitch {math.degrees(pitch):.1f} deg")
    return finish(profile, target, one.elbow_up(f, valid), "2", arm=f)


def _scan_deltas(arm: pl.PlanarArm, step_rad: float) -> Array:
    """How far the wrist bends towards the ground, in scan order: 0, +1, ..., +k, -1, ..., -k
    steps, covering the wrist joint's range."""
    k = math.ceil(max(abs(arm.lower[3]), abs(arm.upper[3])) / step_rad)
    steps = np.concatenate([np.arange(0, k + 1), -np.arange(1, k + 1)])
    return steps * step_rad


def _at_deltas(arm: pl.PlanarArm, P: Array, q5: Array, deltas: Array) -> pl.Candidates:
    """Candidates for targets (n,) with q5 per branch (n, 2) at per-target deltas (n, M):
    q (n, M, 4, 5)."""
    q4 = deltas[..., None] * pl.wrist_down_sign(arm)
    return pl.candidates_wrist(arm, P[:, None, :], q4, q5[:, None, :])


def _pick(cand: pl.Candidates, rows: Array, cols: Array) -> pl.Candidates:
    return pl.Candidates(q=cand.q[rows, cols], valid=cand.valid[rows, cols],
                         reason=cand.reason[rows, cols], elbow_z=cand.elbow_z[rows, cols])


def _first_in_order(arm: pl.PlanarArm, P: Array, q5: Array, deltas: Array
                    ) -> tuple[Array, Array, Array]:
    """Full fine scan (chunked): first delta with a solution, elbow highest."""
    n = len(P)
    q_out, found, reason = np.zeros((n, 5)), np.zeros(n, bool), np.zeros(n, int)
    chunk = max(1, _CHUNK_ELEMENTS // (len(deltas) * 4))
    for start in range(0, n, chunk):
        sl = slice(start, min(n, start + chunk))
        m = sl.stop - sl.start
        cand = _at_deltas(arm, P[sl], q5[sl], np.broadcast_to(deltas, (m, len(deltas))))
        any_valid = cand.valid.any(axis=-1)
        first = np.argmax(any_valid, axis=1)
        q, ok = pl.select(_pick(cand, np.arange(m), first), "elbow_up")
        q_out[sl], found[sl] = q, ok & any_valid.any(axis=1)
        reason[sl] = pl.failure_reason(cand.reason.reshape(m, -1))
    return q_out, found, reason


def _closest(arm: pl.PlanarArm, P: Array, q5: Array, deltas: Array, q_prev: Array
             ) -> tuple[Array, Array, Array]:
    n = len(P)
    q_out, found, reason = np.zeros((n, 5)), np.zeros(n, bool), np.zeros(n, int)
    chunk = max(1, _CHUNK_ELEMENTS // (len(deltas) * 4))
    for start in range(0, n, chunk):
        sl = slice(start, min(n, start + chunk))
        m = sl.stop - sl.start
        cand = _at_deltas(arm, P[sl], q5[sl], np.broadcast_to(deltas, (m, len(deltas))))
        flat = pl.Candidates(q=cand.q.reshape(m, -1, 5), valid=cand.valid.reshape(m, -1),
                             reason=cand.reason.reshape(m, -1),
                             elbow_z=cand.elbow_z.reshape(m, -1))
        q_out[sl], found[sl] = pl.select(flat, "closest", q_prev[sl, None, :])
        reason[sl] = pl.failure_reason(flat.reason)
    return q_out, found, reason


def _refine(arm: pl.PlanarArm, P: Array, q5: Array, deltas: Array, lo: Array, hi: Array,
            stride: int) -> tuple[Array, Array, pl.Candidates, Array]:
    """Scan-order indices lo..hi (hi known to have a solution) every `stride` steps, ending on
    hi: the first with a solution narrows the interval to at most `stride` indices."""
    width = int(np.max((hi - lo) // stride + 1))
    idx = np.minimum(lo[:, None] + stride * (np.arange(width) + 1) - 1, hi[:, None])
    cand = _at_deltas(arm, P, q5, deltas[idx])
    first = np.argmax(cand.valid.any(axis=-1), axis=1)
    rows = np.arange(len(P))
    new_hi = idx[rows, first]
    new_lo = np.where(first > 0, idx[rows, np.maximum(first - 1, 0)] + 1, lo)
    return new_lo, new_hi, cand, first


def _coarse_indices(n_deltas: int) -> Array:
    """Scan-order indices of the coarse pass: every COARSE_STRIDES[0] steps on each side of
    q4 = 0, and both ends."""
    k = (n_deltas - 1) // 2
    s0 = COARSE_STRIDES[0]
    return np.unique(np.concatenate([
        np.arange(0, k + 1, s0), [k], np.arange(k + s0, 2 * k + 1, s0), [2 * k]]))


def _coarse_to_fine(arm: pl.PlanarArm, P: Array, q5: Array, deltas: Array
                    ) -> tuple[Array, Array]:
    """First delta in scan order with a solution, found by strides of COARSE_STRIDES then
    single steps (exact unless a solution band is narrower than a coarse stride, in which case
    a later one may be taken; targets the coarse scan misses entirely are not found)."""
    n = len(P)
    coarse_idx = _coarse_indices(len(deltas))
    cand = _at_deltas(arm, P, q5, np.broadcast_to(deltas[coarse_idx], (n, len(coarse_idx))))
    any_valid = cand.valid.any(axis=-1)
    hit = any_valid.any(axis=1)
    j = np.argmax(any_valid, axis=1)
    hi = coarse_idx[j]
    lo = np.where(j > 0, coarse_idx[np.maximum(j - 1, 0)] + 1, hi)
    for stride in (*COARSE_STRIDES[1:], 1):
        lo, hi, cand, first = _refine(arm, P, q5, deltas, lo, hi, stride)
    q, found = pl.select(_pick(cand, np.arange(n), first), "elbow_up")
    return q, found & hit


def method3_batch(
    arm: pl.PlanarArm,
    positions_m: ArrayLike,
    roll_rad: ArrayLike | None,
    q_prev_rad: ArrayLike | None = None,
    step_rad: float = SCAN_STEP_RAD,
) -> tuple[Array, Array, Array]:
    """Method 3 for N targets (a roll of None is free). Without q_prev: q4 = 0 first, then a
    coarse-to-fine search for the first wrist angle in scan order; targets it misses get the
    full single-step scan. With q_prev: the full scan, closest configuration."""
    P = np.atleast_2d(np.asarray(positions_m, dtype=float))
    n = len(P)
    deltas = _scan_deltas(arm, step_rad)
    q_prev = (None if q_prev_rad is None
              else np.broadcast_to(np.asarray(q_prev_rad, dtype=float), (n, 5)))
    roll = None if roll_rad is None else np.broadcast_to(np.asarray(roll_rad, dtype=float), (n,))
    q5 = np.broadcast_to(pl.branch_q5(arm, roll, None if q_prev is None else q_prev[:, 4]),
                         (n, 2))
    if q_prev is not None:
        q, found, reason = _closest(arm, P, q5, deltas, q_prev)
        _at_limits(arm, P, q5, q, found, q_prev)
        return np.clip(q, arm.lower, arm.upper), found, reason
    at_zero = _at_deltas(arm, P, q5, np.zeros((n, 1)))
    q, found = pl.select(_pick(at_zero, np.arange(n), np.zeros(n, int)), "elbow_up")
    rest = np.flatnonzero(~found)
    if len(rest):
        q[rest], found[rest] = _coarse_to_fine(arm, P[rest], q5[rest], deltas)
    reason = np.zeros(n, int)
    miss = np.flatnonzero(~found)
    if len(miss):
        q[miss], found[miss], reason[miss] = _first_in_order(arm, P[miss], q5[miss], deltas)
        _at_limits(arm, P, q5, q, found)
    return np.clip(q, arm.lower, arm.upper), found, reason


def _at_limits(arm: pl.PlanarArm, P: Array, q5: Array, q: Array, found: Array,
               q_prev: Array | None = None) -> None:
    """Fills in (q, found) the targets no wrist angle of the scan reaches, from
    planar.candidates_at_limits: those whose solutions lie within less than a scan step of a
    joint limit or of the arm's full reach."""
    rest = np.flatnonzero(~found)
    if not len(rest):
        return
    cand = pl.candidates_at_limits(arm, P[rest], q5[rest])
    if q_prev is None:
        q[rest], found[rest] = pl.select(cand, "elbow_up")
    else:
        q[rest], found[rest] = pl.select(cand, "closest", q_prev[rest, None, :])


def method3(profile: RobotProfile, target: IKTarget, q_prev_rad: Array | None = None
            ) -> IKResult:
    check_z_min(profile, target, "3")
    roll = None if target.roll_rad is None else float(target.roll_rad)
    f = one.of_profile(profile, target.tool_offset_m)
    xyz = target.xyz
    prev = None if q_prev_rad is None else q_prev_rad.tolist()
    br = one.branches(f, xyz, roll, None if roll is not None else one.free_q5(f, prev))
    plan = _scan_plan(f)
    q = _scan_one(f, plan, br) if prev is None else _closest_one(f, plan, br, prev)
    if q is None:
        qs, found, reason = method3_batch(f.arm, target.position_m[None],
                                          None if roll is None else [roll], q_prev_rad)
        if not found[0]:
            raise unreachable(profile, target, "3", reason_name(reason[0]),
                              "at every wrist angle")
        q = qs[0].tolist()
    pitch = round(math.degrees(one.tool_pitch(f, q, xyz)), 1) + 0.0  # + 0.0: no "-0.0"
    notes = (f"pitch {pitch:.1f} deg",)
    if roll is None:
        notes += (f"roll free, wrist roll at {round(math.degrees(q[4]), 1) + 0.0:.1f} deg",)
    return finish(profile, target, q, "3", notes, f)


Links = tuple[one.WristLink | None, one.WristLink | None]


class _ScanPlan(NamedTuple):
    links: list[Links]  # per scan delta (method3_batch's: 0, +1, ..., +k, -1, ..., -k steps)
    coarse: list[int]  # its coarse-pass indices into them
    by_q4: tuple[list[tuple[Any, ...]], ...]  # per base branch, its links in ascending q4:
    # (q4, 2 * scan index, link, its lu, lv, length, length^2, 1 / (2 a2 length), and the
    # cosine and sine of its angle), what _closest_one reads
    q4s: tuple[list[float], ...]  # per base branch, by_q4's q4


@pl.cached_by_identity
def _scan_plan(f: one.Floats) -> _ScanPlan:
    """method3_batch's scan for the per-call paths, once per arm."""
    deltas = _scan_deltas(f.arm, SCAN_STEP_RAD)
    links = [one.wrist_links(f, d) for d in deltas.tolist()]
    by_q4 = tuple(sorted((w.q4, 2 * i, w, w.lu, w.lv, w.length, w.length_sq,
                          1.0 / w.two_a2_length, math.cos(w.angle), math.sin(w.angle))
                         for i, w in ((i, ws[b]) for i, ws in enumerate(links))
                         if w is not None)
                  for b in (0, 1))
    return _ScanPlan(links, _coarse_indices(len(deltas)).tolist(), by_q4,
                     tuple([entry[0] for entry in row] for row in by_q4))


_SLACK = 2 * pl.TIE_TOL  # on the bounds, for their rounding
_REACHED = 1.0 + 1e-9  # |cos(elbow)| beyond which a link is skipped (wider than REACH_TOL)


def _closest_one(f: one.Floats, plan: _ScanPlan, br: one.Branches, q_prev: list[float]
                 ) -> list[float] | None:
    """method3_batch's closest configuration to q_prev for one target, by branch and bound:
    per base branch (the nearer first), the wrist links in ascending distance of q4 from
    q_prev's, up to the first whose distance in q1, q4, q5 alone passes the best found; of
    those, only the ones that one.Reference's bounds on q2, q3 leave are solved. None when
    that visits more than CLOSEST_BUDGET links or finds nothing: the batch's one vectorised
    scan decides."""
    fixed = [((e[0] - q_prev[0]) ** 2 + (e[1] - q_prev[4]) ** 2, b)
             for b, e in enumerate(br.ends) if e is not None]
    fixed.sort()
    found: list[tuple[float, int, int, list[float]]] = []  # distance, pair, elbow, q
    best, limit, budget, p4 = math.inf, math.inf, CLOSEST_BUDGET, q_prev[3]
    for fx, b in fixed:
        row, q4s = plan.by_q4[b], plan.q4s[b]
        du, dv, elbow_distance, r2, a2, c3, s3, cos_num = one.reference(f, br, b, q_prev)
        right, n = bisect.bisect_left(q4s, p4), len(row)
        left = right - 1
        while left >= 0 or right < n:
            if left < 0 or (right < n and q4s[right] - p4 <= p4 - q4s[left]):  # the nearer
                q4, pair, link, lu, lv, length, length_sq, inv_den, cos_a, sin_a = row[right]
                right += 1
            else:
                q4, pair, link, lu, lv, length, length_sq, inv_den, cos_a, sin_a = row[left]
                left -= 1
            rest = limit - fx - (q4 - p4) ** 2
            if rest < 0.0:
                break
            budget -= 1
            if budget < 0:
                return None
            # one.Reference's bounds, inline: this runs for every visited link
            bound = (length - elbow_distance) / a2
            bound *= bound
            if bound > rest:
                continue
            c = (cos_num - length_sq) * inv_den
            if not abs(c) <= _REACHED:
                continue
            c = 1.0 if c > 1.0 else -1.0 if c < -1.0 else c
            c -= c3 * cos_a - s3 * sin_a
            x, y = du - lu, dv - lv
            if bound + c * c > rest or x * x + y * y > rest * (length_sq + r2):
                continue
            for e, s in enumerate(one.wrist_roll(f, br, b, link, (q_prev[1], q_prev[2], rest))):
                d = math.dist(s[0], q_prev)
                found.append((d, pair + b, e, s[0]))
                if d < best:
                    best, limit = d, (d + _SLACK) ** 2
    if not found:
        return None
    return min((pair, e, q) for d, pair, e, q in found if d <= best + pl.TIE_TOL)[2]


def _scan_one(f: one.Floats, plan: _ScanPlan, br: one.Branches) -> list[float] | None:
    """method3_batch's search without q_prev for one target, on floats, stopping at the first
    hit of each pass: q4 = 0, the coarse pass, then strides COARSE_STRIDES[1:] and 1 between
    the last coarse miss and the first coarse hit; without a coarse hit, every delta in scan
    order. None where no delta has a solution (the batch explains why). What the passes
    already know (q4 = 0 misses, `hi` hits) is not solved again."""
    links = plan.links
    valid = one.wrist_roll_both(f, br, links[0])  # q4 = 0
    if valid:
        return one.elbow_up(f, valid)
    lo, hi = 1, -1
    for i in plan.coarse[1:]:
        if one.wrist_hit(f, br, links[i]):
            hi = i
            break
        lo = i + 1
    if hi < 0:  # the coarse pass missed: method3_batch's full scan, first hit in scan order
        for wrist in links[1:]:
            valid = one.wrist_roll_both(f, br, wrist)
            if valid:
                return one.elbow_up(f, valid)
        return None
    for stride in COARSE_STRIDES[1:]:
        i = lo + stride - 1
        while i < hi and not one.wrist_hit(f, br, links[i]):
            lo, i = i + 1, i + stride
        hi = min(i, hi)
    for i in range(lo, hi + 1):
        valid = one.wrist_roll_both(f, br, links[i])
        if valid:
            break
    return one.elbow_up(f, valid)
