"""Generic numeric IK for any DH profile: bounded least squares (scipy) from several seeds.

Position only, or position and full orientation (RoboEye's method 1). The bounds are the joint
limits, so a result is never outside them. Orientation residuals are rotation vectors scaled
by `orientation_weight_m` (metres per radian) so both halves weigh alike.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from roboeye.geometry import matrix_to_rvec
from roboeye.kinematics.dh import DHChain, jacobian, joint_frames
from roboeye.kinematics.ik_common import (
    POSITION_TOL_M,
    IKResult,
    IKTarget,
    check_z_min,
    finish,
    unreachable,
)
from roboeye.profiles import RobotProfile

Array = NDArray[np.float64]

ORIENTATION_TOL_RAD = 1e-6
BOUND_SLACK_RAD = 1e-7


def _seeds(profile: RobotProfile, q_prev: Array | None, n_random: int) -> list[Array]:
    lo, hi = profile.lower_limits_rad, profile.upper_limits_rad
    seeds = [] if q_prev is None else [np.clip(q_prev, lo, hi)]
    seeds += [np.clip(profile.home_joints_rad, lo, hi), (lo + hi) / 2.0 + 0.1]
    rng = np.random.default_rng(12345)
    seeds += list(rng.uniform(lo, hi, size=(n_random, profile.n_joints)))
    return seeds


def solve_numeric(
    profile: RobotProfile,
    target: IKTarget,
    *,
    q_prev_rad: Array | None = None,
    method: str = "numeric",
    n_random_seeds: int = 24,
    orientation_weight_m: float = 0.1,
) -> IKResult:
    """Least-squares IK within the limits; the first seed that converges wins (q_prev first).

    24 random seeds: with 8, about 1 % of reachable full poses of the RX200 (near the base,
    folded) found no converging seed; the extra seeds cost time only when the first fail."""
    check_z_min(profile, target, method)
    chain = DHChain.from_profile(profile, target.tool_offset_m)
    p_target = np.asarray(target.position_m, dtype=float)
    R_target = None if target.rotation is None else np.asarray(target.rotation, dtype=float)
    w = orientation_weight_m

    def residual(q: Array) -> Array:
        T = joint_frames(chain, q)[-1]
        r = T[:3, 3] - p_target
        if R_target is None:
            return r
        return np.concatenate([r, w * matrix_to_rvec(R_target.T @ T[:3, :3])])

    def jac(q: Array) -> Array:
        J = jacobian(chain, q)
        if R_target is None:
            return J[:3]
        return np.vstack([J[:3], w * (R_target.T @ J[3:])])

    lo, hi = profile.lower_limits_rad, profile.upper_limits_rad
    # The solver's iterates stay strictly inside its bounds, so it only creeps towards a
    # solution on a limit: a short unbounded polish follows, kept if it stays within the
    # limits (up to BOUND_SLACK_RAD, then clipped). Full-turn joints are wrapped.
    full_turn = hi - lo >= 2 * np.pi - 1e-9

    def into_limits(x: Array) -> Array | None:
        x = np.where(full_turn, lo + np.mod(x - lo + 1e-12, 2 * np.pi) - 1e-12, x)
        if np.any(x < lo - BOUND_SLACK_RAD) or np.any(x > hi + BOUND_SLACK_RAD):
            return None
        return np.clip(x, lo, hi)

    best_q, best_cost, best_pos_err = None, np.inf, np.inf
    for seed in _seeds(profile, q_prev_rad, n_random_seeds):
        sol = least_squares(residual, seed, jac=jac, bounds=(lo, hi), method="trf",
                            xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=100)
        polish = least_squares(residual, sol.x, jac=jac, method="trf", xtol=1e-15,
                               ftol=1e-15, gtol=1e-15, max_nfev=20)
        polished = into_limits(polish.x)
        sol.x = polished if polished is not None else sol.x
        r = residual(sol.x)
        pos_err = float(np.linalg.norm(r[:3]))
        rot_err = float(np.linalg.norm(r[3:]) / w) if R_target is not None else 0.0
        if pos_err < POSITION_TOL_M and rot_err < ORIENTATION_TOL_RAD:
            tip_z = joint_frames(DHChain.from_profile(profile), sol.x)[-1, 2, 3]
            if tip_z >= profile.z_min_m - 1e-9:
                return finish(profile, target, sol.x, method)
        if sol.cost < best_cost:
            best_q, best_cost, best_pos_err = sol.x, sol.cost, pos_err
    reach = _max_reach(profile) + target.tool_offset_m
    distance = np.linalg.norm(p_target - joint_frames(chain, best_q)[1, :3, 3])
    reason = "out_of_reach" if distance > reach else "joint_limits"
    raise unreachable(profile, target, method, reason,
                      f"no seed converged (best misses by {best_pos_err * 1000:.3f} mm)")


def _max_reach(profile: RobotProfile) -> float:
    """Upper bound of the distance from the shoulder (frame 1 origin) to the tip."""
    return float(sum(abs(j.a_m) + abs(j.d_m) for j in profile.joints[1:]))
