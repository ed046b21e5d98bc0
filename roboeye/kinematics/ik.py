"""One entry point for every IK method: `solve_ik(profile, target, method=...)`.

Methods: "1", "2", "3" (RoboEye), "visarm", "armlab", "numeric" (any profile), "auto":
a full rotation -> 1; else on an arm with the planar structure a pitch -> 2, no pitch -> 3;
else numeric. Every result is within the joint limits and its FK matches the target to
POSITION_TOL_M; anything else raises UnreachableError with its reason.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from roboeye.errors import UserError
from roboeye.kinematics.ik_armlab import solve_armlab
from roboeye.kinematics.ik_common import IKResult, IKTarget
from roboeye.kinematics.ik_numeric import solve_numeric
from roboeye.kinematics.ik_roboeye import method1, method2, method3
from roboeye.kinematics.ik_visarm import solve_visarm
from roboeye.kinematics.planar import is_planar
from roboeye.profiles import RobotProfile

Array = NDArray[np.float64]

METHODS = ("auto", "1", "2", "3", "visarm", "armlab", "numeric")


def choose_method(profile: RobotProfile, target: IKTarget) -> str:
    if target.rotation is not None:
        return "1"
    if not is_planar(profile):
        return "numeric"
    return "3" if target.pitch_rad is None else "2"


def solve_ik(
    profile: RobotProfile,
    target: IKTarget | ArrayLike,
    method: str = "auto",
    q_prev_rad: ArrayLike | None = None,
) -> IKResult:
    """Joint variables (radians) putting the tip on `target` (a position in metres, robot
    frame, or an IKTarget)."""
    t = IKTarget.of(target)
    if method not in METHODS:
        raise UserError(f"IK method '{method}': expected one of {', '.join(METHODS)}")
    chosen = choose_method(profile, t) if method == "auto" else method
    prev = None if q_prev_rad is None else np.asarray(q_prev_rad, dtype=float)
    if chosen in ("2", "3", "visarm", "armlab") and not is_planar(profile):
        raise UserError(f"IK method {chosen}: profile {profile.name} lacks the "
                        f"yaw-pitch-pitch-pitch-roll structure; use numeric or 1")
    match chosen:
        case "1":
            return method1(profile, t, prev)
        case "2":
            return method2(profile, t)
        case "3":
            return method3(profile, t, prev)
        case "visarm":
            return solve_visarm(profile, t, prev)
        case "armlab":
            return solve_armlab(profile, t)
        case _:
            return solve_numeric(profile, t, q_prev_rad=prev)
