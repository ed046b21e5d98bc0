"""Safety of a whole interpolated path (RoboEye IV-E/F), step by step.

- Ground: the tip must stay at or above z_min, and every joint's origin (the origin of DH
  frame i - 1, on joint i's axis) at least its safety_radius above the table. A violation
  refuses the plan.
- Singularities: the geometric Jacobian losing rank (smallest singular value of the
  length-scaled Jacobian below SINGULAR_TOL) is a warning.
Issues name the keypoint segment ("home -> above object") and the step range within it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from roboeye.errors import UserError
from roboeye.kinematics.dh import DHChain, joint_frames, singular_values
from roboeye.kinematics.trajectory import Path
from roboeye.profiles import RobotProfile, servo_deg_to_joints

Array = NDArray[np.float64]

SINGULAR_TOL = 1e-3


class UnsafePlanError(UserError):
    """A plan whose path would hit the ground (or a joint's safety radius)."""


@dataclass(frozen=True)
class Issue:
    kind: str  # "ground", "joint_radius", "singular"
    segment: int
    segment_label: str
    first_step: int
    last_step: int
    detail: str

    def describe(self) -> str:
        steps = (f"step {self.first_step}" if self.first_step == self.last_step
                 else f"steps {self.first_step}-{self.last_step}")
        return f"{self.kind} in segment {self.segment} ({self.segment_label}), {steps}: " \
               f"{self.detail}"


@dataclass
class SafetyReport:
    violations: list[Issue] = field(default_factory=list)
    warnings: list[Issue] = field(default_factory=list)
    min_tip_z_m: float = float("inf")
    min_sigma: float = float("inf")
    #: The least margin along the path: tip above z_min, or a joint's origin above its safety
    #: radius (metres; negative where a check is broken).
    min_clearance_m: float = float("inf")

    @property
    def ok(self) -> bool:
        return not self.violations

    def as_dict(self) -> dict[str, object]:
        return {
            "ok": self.ok,
            "violations": [i.describe() for i in self.violations],
            "warnings": [i.describe() for i in self.warnings],
            "min_tip_z_mm": round(self.min_tip_z_m * 1000.0, 3),
            "min_singular_value": self.min_sigma,
        }

    def require_ok(self) -> None:
        if self.violations:
            extra = f" (and {len(self.violations) - 1} more)" if len(self.violations) > 1 else ""
            raise UnsafePlanError(f"plan refused: {self.violations[0].describe()}{extra}")


def characteristic_length_m(profile: RobotProfile) -> float:
    """Scale for the Jacobian's linear rows: the arm's reach beyond the shoulder."""
    return float(sum(abs(j.a_m) + abs(j.d_m) for j in profile.joints[1:]))


def _runs(mask: Array) -> list[tuple[int, int]]:
    """(first, last) index of each run of True."""
    idx = np.flatnonzero(mask)
    if not len(idx):
        return []
    breaks = np.flatnonzero(np.diff(idx) > 1)
    starts = np.concatenate([[idx[0]], idx[breaks + 1]])
    ends = np.concatenate([idx[breaks], [idx[-1]]])
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def check_path(profile: RobotProfile, path: Path, labels: Sequence[str]) -> SafetyReport:
    """Check every step of `path`; `labels` names the keypoints (len = segments + 1)."""
    q = servo_deg_to_joints(profile, path.servo_deg[:, : profile.n_joints])
    chain = DHChain.from_profile(profile)
    frames = joint_frames(chain, q)
    origins_z = frames[:, :-1, 2, 3]  # joint i's origin is frame i - 1
    tip_z = frames[:, -1, 2, 3]
    radii = np.array([j.safety_radius_m for j in profile.joints])
    sigma = singular_values(chain, q, characteristic_length_m(profile))[:, -1]
    clearance = min(float((tip_z - profile.z_min_m).min()), float((origins_z - radii).min()))
    report = SafetyReport(min_tip_z_m=float(tip_z.min()), min_sigma=float(sigma.min()),
                          min_clearance_m=clearance)

    def add(target: list[Issue], kind: str, mask: Array,
            detail: Callable[[int, int], str]) -> None:
        for seg in np.unique(path.segment[mask]):
            in_seg = mask & (path.segment == seg)
            for first, last in _runs(in_seg):
                target.append(Issue(kind, int(seg), f"{labels[seg]} -> {labels[seg + 1]}"
                                    if seg + 1 < len(labels) else labels[seg],
                                    int(path.step[first]), int(path.step[last]),
                                    detail(first, last)))

    low_tip = tip_z < profile.z_min_m - 1e-9
    add(report.violations, "ground", low_tip, lambda a, b: (
        f"tip at {tip_z[a:b + 1].min() * 1000:.1f} mm, below z_min "
        f"{profile.z_min_m * 1000:.1f} mm"))
    for i, joint in enumerate(profile.joints):
        low = origins_z[:, i] < radii[i] - 1e-9
        add(report.violations, "joint_radius", low, lambda a, b, i=i, joint=joint: (
            f"joint {i + 1} ({joint.name}) origin at {origins_z[a:b + 1, i].min() * 1000:.1f}"
            f" mm, within its safety radius {radii[i] * 1000:.0f} mm of the ground"))
    add(report.warnings, "singular", sigma < SINGULAR_TOL, lambda a, b: (
        f"Jacobian rank deficient (smallest scaled singular value "
        f"{sigma[a:b + 1].min():.1e} < {SINGULAR_TOL:g})"))
    return report
