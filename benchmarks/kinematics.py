"""IK speed and success on reachable targets, against roboticstoolbox's ikine_LM and ikpy.

Targets: FK of random in-limit configurations (uniform, seeded) whose tip is at or above the
profile's z_min and more than 10 mm from the base axis. Every method gets the same targets; a
solve succeeds when the FK of its answer is within 0.01 mm of the target, inside the joint
limits, and matches the orientation the method is asked for (full rotation within 1e-4 rad for
methods 1, 2, visarm, ikine_LM and ikpy; the roll for method 3; position for armlab, numeric).
"Position only" rows ask for the position alone (no pitch, no roll: the roll is free, every base
branch is tried), what `roboeye ik --xyz-mm` asks: per call through `solve_ik`'s default method
(3), batched, and closest to q_prev (the pick planner's call); "ikine_LM position" is the peer
on the same task (mask 1 1 1 0 0 0), on the first IKPY_TARGETS targets.

Analytic methods are timed twice: batched (one vectorised call for all targets, what a
planner sampling many targets uses) and per call through `solve_ik` (one target at a time, as
the CLI and the pick planner call it). "3 per call, q_prev" is the pick planner's own call:
method 3 asked for the configuration closest to a previous one, here the target's sampled
configuration moved by N(0, PREV_NOISE_RAD) per joint (a nearby keypoint). The numeric
methods run on the first NUMERIC_TARGETS targets and ikpy on the first IKPY_TARGETS (they take
tens of ms each); ikine_LM on all. Rates are per second of this process's CPU time.
Usage: python benchmarks/kinematics.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from roboeye.errors import UnreachableError
from roboeye.geometry import matrix_to_rpy, wrap_angle
from roboeye.kinematics import planar as pl
from roboeye.kinematics.dh import DHChain, fk
from roboeye.kinematics.ik import solve_ik
from roboeye.kinematics.ik_armlab import armlab_batch
from roboeye.kinematics.ik_common import IKTarget
from roboeye.kinematics.ik_roboeye import method2_batch, method3_batch
from roboeye.kinematics.ik_visarm import visarm_batch
from roboeye.profiles import RobotProfile, load_robot_profile
from roboeye.progress import progress

POS_TOL_M = 1e-5
ROT_TOL_RAD = 1e-4
NUMERIC_TARGETS = 1000
IKPY_TARGETS = 2000
PREV_NOISE_RAD = 0.05
ANALYTIC_PER_CALL = ("2 per call", "3 per call", "3 per call, q_prev", "visarm per call",
                     "armlab per call", "position only per call", "position only, q_prev")
POSITION_MASK = [1, 1, 1, 0, 0, 0]


def sample_targets(profile: RobotProfile, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    chain = DHChain.from_profile(profile)
    rng = np.random.default_rng(seed)
    qs, Ts = [], []
    while sum(len(q) for q in qs) < n:
        q = rng.uniform(profile.lower_limits_rad, profile.upper_limits_rad, (2 * n, 5))
        T = fk(chain, q)
        keep = (T[:, 2, 3] >= profile.z_min_m) & (np.hypot(T[:, 0, 3], T[:, 1, 3]) > 0.01)
        qs.append(q[keep])
        Ts.append(T[keep])
    return np.concatenate(qs)[:n], np.concatenate(Ts)[:n]


def evaluate(profile: RobotProfile, q: np.ndarray, found: np.ndarray, T_target: np.ndarray,
             check: str, roll: np.ndarray | None = None) -> dict[str, Any]:
    chain = DHChain.from_profile(profile)
    T = fk(chain, q)
    pos_ok = np.linalg.norm(T[:, :3, 3] - T_target[:, :3, 3], axis=1) <= POS_TOL_M
    lo, hi = profile.lower_limits_rad, profile.upper_limits_rad
    inside = np.all((q >= lo - 1e-9) & (q <= hi + 1e-9), axis=1)
    ok = found & pos_ok & inside
    if check == "rotation":
        R_err = np.einsum("nji,njk->nik", T[:, :3, :3], T_target[:, :3, :3])
        angle = np.arccos(np.clip((np.trace(R_err, axis1=1, axis2=2) - 1) / 2, -1, 1))
        ok &= angle <= ROT_TOL_RAD
    elif check == "roll":
        _, got = pl.tool_pitch_roll(pl.planar_arm(profile), q)
        ok &= np.abs(wrap_angle(got - roll)) <= 1e-6
    return {"success": int(ok.sum()), "outside_limits": int((found & ~inside).sum())}


def timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    """fn's result and the CPU time this process spent on it: on a machine shared with other
    jobs, wall time measures the neighbours as much as the code."""
    start = time.process_time()
    out = fn()
    return out, time.process_time() - start


def per_call(profile: RobotProfile, targets: list[IKTarget], method: str,
             q_prev: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    q = np.zeros((len(targets), 5))
    found = np.zeros(len(targets), bool)
    for i, t in enumerate(targets):
        try:
            q[i] = solve_ik(profile, t, method, None if q_prev is None else q_prev[i]).joints_rad
            found[i] = True
        except UnreachableError:
            pass
    return q, found


def rtb_robot(profile: RobotProfile) -> Any:
    import roboticstoolbox as rtb

    return rtb.DHRobot([rtb.RevoluteDH(a=j.a_m, d=j.d_m, alpha=j.alpha_rad,
                                       offset=j.theta_offset_rad, qlim=j.limits_rad)
                        for j in profile.joints])


def run_ikine_lm(profile: RobotProfile, T: np.ndarray, mask: list[int] | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """ikine_LM on each pose; `mask` (its own argument) weighs the pose's 6 components."""
    robot = rtb_robot(profile)
    q0 = np.clip(profile.home_joints_rad + 0.1, profile.lower_limits_rad,
                 profile.upper_limits_rad)  # off the Braccio's straight-up singularity
    q = np.zeros((len(T), 5))
    found = np.zeros(len(T), bool)
    for i, Ti in enumerate(T):
        sol = robot.ikine_LM(Ti, q0=q0, joint_limits=True, tol=1e-12,  # default 1e-6 ~ 1 mm
                             mask=mask)
        q[i], found[i] = sol.q, bool(sol.success)
    return q, found


def ikpy_chain(profile: RobotProfile) -> Any:
    """An ikpy chain equal to the DH table: joint i turns about z after the fixed transform
    Tz(d) Tx(a) Rx(alpha) of link i - 1 and Rz(theta_offset_i)."""
    from ikpy.chain import Chain
    from ikpy.link import OriginLink, URDFLink

    def fixed(j: Any) -> np.ndarray:
        ca, sa = math.cos(j.alpha_rad), math.sin(j.alpha_rad)
        return np.array([[1, 0, 0, j.a_m], [0, ca, -sa, 0], [0, sa, ca, j.d_m], [0, 0, 0, 1.0]])

    def rz(t: float) -> np.ndarray:
        c, s = math.cos(t), math.sin(t)
        return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])

    links: list[Any] = [OriginLink()]
    before = np.eye(4)
    for i, j in enumerate(profile.joints):
        G = before @ rz(j.theta_offset_rad)
        links.append(URDFLink(f"j{i + 1}", origin_translation=G[:3, 3],
                              origin_orientation=np.array(matrix_to_rpy(G[:3, :3])),
                              rotation=np.array([0, 0, 1.0]), bounds=j.limits_rad))
        before = fixed(j)
    links.append(URDFLink("tip", origin_translation=before[:3, 3],
                          origin_orientation=np.array(matrix_to_rpy(before[:3, :3])),
                          joint_type="fixed"))
    return Chain(links, active_links_mask=[False, *[True] * 5, False])


def run_ikpy(profile: RobotProfile, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    chain = ikpy_chain(profile)
    q0 = np.concatenate([[0.0], np.clip(profile.home_joints_rad + 0.1, profile.lower_limits_rad,
                                        profile.upper_limits_rad), [0.0]])
    q = np.zeros((len(T), 5))
    for i, Ti in enumerate(T):
        q[i] = chain.inverse_kinematics(Ti[:3, 3], Ti[:3, :3], orientation_mode="all",
                                        initial_position=q0)[1:6]
    return q, np.ones(len(T), bool)


def bench_profile(profile: RobotProfile, n: int, n_numeric: int, n_ikpy: int, seed: int
                  ) -> dict[str, Any]:
    q_true, T = sample_targets(profile, n, seed)
    P = T[:, :3, 3]
    arm = pl.planar_arm(profile)
    pitch, roll = pl.tool_pitch_roll(arm, q_true)
    results: dict[str, Any] = {}

    def record(name: str, out: tuple[np.ndarray, np.ndarray], seconds: float, count: int,
               check: str) -> None:
        q, found = out
        stats = evaluate(profile, q, found, T[:count], check, roll[:count])
        results[name] = {"targets": count, "solves_per_s": count / seconds,
                         "success_rate": stats["success"] / count,
                         "outside_limits": stats["outside_limits"]}

    batch = {
        "2 batch": (lambda: method2_batch(arm, P, pitch, roll)[:2], "rotation"),
        "3 batch": (lambda: method3_batch(arm, P, roll)[:2], "roll"),
        "position only batch": (lambda: method3_batch(arm, P, None)[:2], "position"),
        "visarm batch": (lambda: visarm_batch(arm, P, pitch, roll)[:2], "rotation"),
        "armlab batch": (lambda: armlab_batch(arm, P, -pitch, 0.0)[:2], "position"),
    }
    for name, (fn, check) in batch.items():
        fn()  # warm-up (planar model cache, numpy)
        out, seconds = timed(fn)
        record(name, out, seconds, n, check)
    rng = np.random.default_rng(seed + 1)
    q_prev = np.clip(q_true + rng.normal(0.0, PREV_NOISE_RAD, q_true.shape),
                     profile.lower_limits_rad, profile.upper_limits_rad)
    pitch_roll = [IKTarget(P[i], pitch_rad=pitch[i], roll_rad=roll[i]) for i in range(n)]
    roll_only = [IKTarget(P[i], roll_rad=roll[i]) for i in range(n)]
    position_only = [IKTarget(P[i]) for i in range(n)]
    calls = {
        "2 per call": ("2", pitch_roll, None, "rotation", n),
        "3 per call": ("3", roll_only, None, "roll", n),
        "3 per call, q_prev": ("3", roll_only, q_prev, "roll", n),
        "visarm per call": ("visarm", pitch_roll, None, "rotation", n),
        "armlab per call": ("armlab", [IKTarget(P[i], pitch_rad=pitch[i]) for i in range(n)],
                            None, "position", n),
        "position only per call": ("auto", position_only, None, "position", n),
        "position only, q_prev": ("3", position_only, q_prev, "position", n),
        "1 numeric": ("1", [IKTarget(P[i], rotation=T[i, :3, :3]) for i in range(n_numeric)],
                      None, "rotation", n_numeric),
        "numeric position": ("numeric", position_only[:n_numeric], None,
                             "position", n_numeric),
    }
    for name, (method, targets, prev, check, count) in calls.items():
        out, seconds = timed(lambda m=method, t=targets, qp=prev: per_call(profile, t, m, qp))
        record(name, out, seconds, count, check)
    out, seconds = timed(lambda: run_ikine_lm(profile, T))
    record("ikine_LM", out, seconds, n, "rotation")
    out, seconds = timed(lambda: run_ikine_lm(profile, T[:n_ikpy], POSITION_MASK))
    record("ikine_LM position", out, seconds, n_ikpy, "position")
    out, seconds = timed(lambda: run_ikpy(profile, T[:n_ikpy]))
    record("ikpy", out, seconds, n_ikpy, "rotation")
    reference = results["ikine_LM"]["solves_per_s"]
    for stats in results.values():
        stats["speedup_vs_ikine_LM"] = stats["solves_per_s"] / reference
    return results


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer targets, under a minute")
    parser.add_argument("--targets", type=int, help="targets per profile (default 10000)")
    parser.add_argument("--profiles", nargs="+", default=["braccio", "visarm", "rx200"])
    parser.add_argument("--seed", type=int, default=2026)
    args = parser.parse_args()
    n = args.targets or (200 if args.quick else 10_000)
    n_numeric = min(n, 50 if args.quick else NUMERIC_TARGETS)
    n_ikpy = min(n, IKPY_TARGETS)
    report: dict[str, Any] = {"benchmark": "kinematics", "targets": n,
                              "numeric_targets": n_numeric, "ikpy_targets": n_ikpy,
                              "nproc": os.cpu_count(),
                              "cpu": cpu_model(), "profiles": {}}
    print(f"kinematics: {n} reachable targets per profile (numeric methods: first "
          f"{n_numeric}, ikpy: first {n_ikpy})")
    print(f"{'profile':<8} {'method':<23} {'targets':>7} {'solves/s':>11} {'x ikine_LM':>10} "
          f"{'success':>8} {'outside':>7}")
    for name in progress(args.profiles, "kinematics: profiles"):
        results = bench_profile(load_robot_profile(name), n, n_numeric, n_ikpy, args.seed)
        report["profiles"][name] = results
        report.setdefault("min_per_call_speedup_vs_ikine_LM", {})[name] = min(
            results[m]["speedup_vs_ikine_LM"] for m in ANALYTIC_PER_CALL)
        for method, s in results.items():
            print(f"{name:<8} {method:<23} {s['targets']:>7} {s['solves_per_s']:>11.0f} "
                  f"{s['speedup_vs_ikine_LM']:>10.2f} {100 * s['success_rate']:>7.2f}% "
                  f"{s['outside_limits']:>7}")
    print(json.dumps(report))


if __name__ == "__main__":
    main()
