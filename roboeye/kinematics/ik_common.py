"""What every IK method takes and returns, and the one way they report failure."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from roboeye.errors import UnreachableError
from roboeye.kinematics.dh import DHChain, tip_position
from roboeye.kinematics.planar import REASONS
from roboeye.kinematics.planar_one import Floats
from roboeye.profiles import RobotProfile

Array = NDArray[np.float64]

#: Position tolerance a returned solution must meet (FK of the result vs the target).
POSITION_TOL_M = 1e-6

_EXPLAIN = {
    "out_of_reach": "no configuration of the arm's links reaches it",
    "joint_limits": "the arm reaches it only outside its joint limits",
    "below_z_min": "the tip would go below z_min",
}


V = TypeVar("V")


class _cached(Generic[V]):
    """functools.cached_property without its lock (Python 3.11 takes one on each first read,
    a share of a per-call solve): the value goes into the instance's __dict__, which then
    shadows this non-data descriptor."""

    def __init__(self, build: Callable[[Any], V]) -> None:
        self.build = build
        self.name = build.__name__
        self.__doc__ = build.__doc__

    def __get__(self, obj: object, owner: type | None = None) -> V:
        if obj is None:  # looked up on the class
            return self  # type: ignore[return-value]
        value = self.build(obj)
        obj.__dict__[self.name] = value
        return value


@dataclass(frozen=True)
class IKTarget:
    """A tip target in the robot frame (metres, radians).

    pitch/roll follow roboeye.kinematics.planar's convention (no roll: free, every base branch
    tried with a wrist roll within its limits; no pitch: method 3 scans it); `rotation`
    (R_base_tip) is a full orientation for the general methods; `tool_offset_m` moves the
    point that must reach the target back along the approach axis (RoboEye's offset_ef);
    `block_yaw_rad` asks for the roll that aligns the jaws with an object's yaw (Armlab)."""

    position_m: Array
    pitch_rad: float | None = None
    roll_rad: float | None = None
    rotation: Array | None = None
    tool_offset_m: float = 0.0
    block_yaw_rad: float | None = None

    @classmethod
    def of(cls, target: IKTarget | ArrayLike) -> IKTarget:
        if isinstance(target, IKTarget):
            return target
        return cls(position_m=np.asarray(target, dtype=float).reshape(3))

    @_cached
    def xyz(self) -> list[float]:
        """The position as three floats (the per-call paths' input; do not modify)."""
        p = self.position_m
        if type(p) is np.ndarray and p.shape == (3,) and p.dtype == np.float64:
            return p.tolist()  # the common case, without asarray's and reshape's copies
        return np.asarray(p, dtype=float).reshape(3).tolist()


@dataclass(frozen=True)
class IKResult:
    joints_rad: Array
    method: str
    position_error_m: float
    notes: tuple[str, ...] = field(default_factory=tuple)


def describe(position_m: ArrayLike) -> str:
    x, y, z = (1000.0 * float(v) for v in np.asarray(position_m).reshape(3))
    return f"({x:.1f}, {y:.1f}, {z:.1f}) mm"


def unreachable(profile: RobotProfile, target: IKTarget, method: str, reason: str,
                detail: str = "") -> UnreachableError:
    extra = f"; {detail}" if detail else ""
    return UnreachableError(
        f"target {describe(target.position_m)} is unreachable for {profile.name} "
        f"(method {method}): {reason.replace('_', ' ')}, {_EXPLAIN[reason]}{extra}",
        reason,
    )


def reason_name(code: int) -> str:
    return REASONS[int(code)]


def check_z_min(profile: RobotProfile, target: IKTarget, method: str) -> None:
    if target.xyz[2] < profile.z_min_m - 1e-12:
        raise unreachable(profile, target, method, "below_z_min",
                          f"z_min is {profile.z_min_m * 1000:.1f} mm")


def finish(profile: RobotProfile, target: IKTarget, q_rad: ArrayLike, method: str,
           notes: tuple[str, ...] = (), arm: Floats | None = None) -> IKResult:
    """The result after the checks every method shares: limits and FK position error. `arm`:
    the profile's planar model for this target's tool offset, when the method has it (its
    chain and limits are already built). Plain floats: this runs on every per-call solve."""
    if arm is None:
        chain = DHChain.from_profile(profile, target.tool_offset_m)
        lo, hi = profile.lower_limits_rad.tolist(), profile.upper_limits_rad.tolist()
    else:
        chain, lo, hi = arm.chain, arm.lower, arm.upper
    q_in = q_rad if isinstance(q_rad, list) else np.asarray(q_rad, dtype=float).tolist()
    q = [a if v < a else b if v > b else v for v, a, b in zip(q_in, lo, hi, strict=False)]
    error = math.dist(tip_position(chain, q), target.xyz)
    if not error <= POSITION_TOL_M:  # also catches NaN
        raise unreachable(profile, target, method, "out_of_reach",
                          f"best solution misses by {error * 1000:.3f} mm")
    return IKResult(np.array(q), method, error, notes)
