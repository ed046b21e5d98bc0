"""`roboeye fk`, `roboeye ik` and `roboeye plan`: kinematics from the command line.

Units on the command line and in the output are mm and degrees; `--joints-deg` are the
profile's DH joint variables, `--servo` takes servo degrees instead. Bad arguments and
unreachable targets print one line on stderr and exit with status 2.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from roboeye.errors import UserError
from roboeye.validation.arguments import finite_float, float_in

#: Bound of positions on the command line: 100 m is beyond any arm, and keeps the IK finite.
MAX_MM = 1e5
position_mm = float_in(-MAX_MM, MAX_MM)
angle_deg = float_in(-720.0, 720.0)


def _mm(values: Any, digits: int = 3) -> list[float]:
    return [round(float(v) * 1000.0, digits) + 0.0 for v in np.asarray(values).reshape(-1)]


def _deg(values: Any, digits: int = 4) -> list[float]:
    return [round(math.degrees(float(v)), digits) + 0.0 for v in np.asarray(values).reshape(-1)]


def _rows(matrix: Any, digits: int = 9) -> list[list[float]]:
    return [[round(float(v), digits) + 0.0 for v in row] for row in np.asarray(matrix)]


def register(subparsers: argparse._SubParsersAction) -> None:
    fk = subparsers.add_parser("fk", help="forward kinematics of a robot profile")
    fk.add_argument("--profile", required=True, help="robot profile name or path")
    fk.add_argument("--joints-deg", required=True, nargs="+", type=finite_float, metavar="Q",
                    help="DH joint variables in degrees (servo degrees with --servo)")
    fk.add_argument("--servo", action="store_true", help="--joints-deg are servo degrees")
    fk.add_argument("--json", action="store_true", help="one JSON object on stdout")
    fk.set_defaults(handler=run_fk)

    ik = subparsers.add_parser("ik", help="inverse kinematics of a tip position")
    ik.add_argument("--profile", required=True, help="robot profile name or path")
    ik.add_argument("--xyz-mm", required=True, nargs=3, type=position_mm,
                    metavar=("X", "Y", "Z"), help="tip position in the robot frame")
    ik.add_argument("--pitch-deg", type=angle_deg,
                    help="approach pitch: -90 points down, 0 horizontally away from the base")
    ik.add_argument("--roll-deg", type=angle_deg, help="wrist roll")
    ik.add_argument("--method", default="auto",
                    choices=["1", "2", "3", "auto", "visarm", "armlab", "numeric"],
                    help="RoboEye's method 1 (full pose), 2 (position + pitch) or 3 (position, "
                         "best pitch), Visarm's or Armlab's closed form, or numeric; auto "
                         "(default) picks 1 with a full rotation, else 2/3 on a planar arm, "
                         "else numeric")
    ik.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ik.set_defaults(handler=run_ik)

    plan = subparsers.add_parser("plan", help="plan a pick (and place) with safety checks")
    plan.add_argument("--profile", required=True, help="robot profile name or path")
    plan.add_argument("--pick", required=True, nargs=3, type=position_mm,
                      metavar=("X", "Y", "Z"), help="object reference point, mm")
    plan.add_argument("--place", nargs=3, type=position_mm, metavar=("X", "Y", "Z"),
                      help="where the object's reference point goes, mm")
    plan.add_argument("--object", help="object profile name or marker id")
    plan.add_argument("--yaw-deg", type=angle_deg, default=0.0, help="object yaw")
    plan.add_argument("--delta-t-ms", type=float_in(0.1, 10_000.0),
                      help="step delay (profile default)")
    plan.add_argument("--others-first", action="store_true",
                      help="move the other joints before the base in each segment")
    plan.add_argument("--json", action="store_true", help="one JSON object on stdout")
    plan.set_defaults(handler=run_plan)


def run_fk(args: argparse.Namespace) -> int:
    from roboeye.kinematics.dh import DHChain, joint_frames
    from roboeye.profiles import joints_to_servo_deg, load_robot_profile, servo_deg_to_joints

    profile = load_robot_profile(args.profile)
    values = np.array(args.joints_deg)
    if len(values) != profile.n_joints:
        raise UserError(f"--joints-deg: expected {profile.n_joints} values for {profile.name}, "
                        f"got {len(values)}")
    q = servo_deg_to_joints(profile, values) if args.servo else np.radians(values)
    if not profile.within_limits(q):
        lo, hi = np.degrees(profile.lower_limits_rad), np.degrees(profile.upper_limits_rad)
        i = int(np.flatnonzero((q < profile.lower_limits_rad - 1e-9)
                               | (q > profile.upper_limits_rad + 1e-9))[0])
        raise UserError(f"joint {i + 1} ({profile.joints[i].name}) at "
                        f"{math.degrees(q[i]):.3f} deg: expected {lo[i]:.3f}..{hi[i]:.3f} deg")
    frames = joint_frames(DHChain.from_profile(profile), q)
    names = ["base frame", *(j.name for j in profile.joints)]
    out = {
        "position_mm": _mm(frames[-1, :3, 3]),
        "rotation": _rows(frames[-1, :3, :3]),
        "frames": [{"after": name, "position_mm": _mm(T[:3, 3]), "rotation": _rows(T[:3, :3])}
                   for name, T in zip(names, frames, strict=True)],
        "servo_deg": [round(float(v), 4) for v in joints_to_servo_deg(profile, q)],
        "joints_deg": _deg(q),
    }
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"{profile.name}: tip at {out['position_mm']} mm")
    print(f"{'frame':>14} {'x mm':>10} {'y mm':>10} {'z mm':>10}")
    for frame in out["frames"]:
        x, y, z = frame["position_mm"]
        print(f"{frame['after']:>14} {x:10.3f} {y:10.3f} {z:10.3f}")
    print(f"joints_deg {out['joints_deg']}\nservo_deg  {out['servo_deg']}")
    return 0


def run_ik(args: argparse.Namespace) -> int:
    from roboeye.kinematics import planar as pl
    from roboeye.kinematics.ik import solve_ik
    from roboeye.kinematics.ik_common import IKTarget
    from roboeye.profiles import joints_to_servo_deg, load_robot_profile

    profile = load_robot_profile(args.profile)
    position = np.array(args.xyz_mm) / 1000.0
    pitch = None if args.pitch_deg is None else math.radians(args.pitch_deg)
    roll = None if args.roll_deg is None else math.radians(args.roll_deg)
    rotation = None
    if args.method == "1" and pitch is not None and pl.is_planar(profile):
        rotation = pl.tool_rotation(pl.planar_arm(profile), position, pitch, roll or 0.0)
    result = solve_ik(profile, IKTarget(position, pitch_rad=pitch, roll_rad=roll,
                                        rotation=rotation), args.method)
    out = {
        "joints_deg": _deg(result.joints_rad),
        "servo_deg": [round(float(v), 4) for v in joints_to_servo_deg(profile,
                                                                     result.joints_rad)],
        "method": result.method,
        "position_error_mm": result.position_error_m * 1000.0,
        "notes": list(result.notes),
    }
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"{profile.name}, method {out['method']}: joints_deg {out['joints_deg']}")
    print(f"servo_deg {out['servo_deg']}, position error {out['position_error_mm']:.2e} mm")
    for note in out["notes"]:
        print(f"note: {note}")
    return 0


def plan_to_dict(plan: Any) -> dict[str, Any]:
    """The JSON form of a roboeye.kinematics.grasp.Plan."""
    return {
        "profile": plan.profile.name,
        "object": plan.object_name,
        "delta_t_ms": plan.path.delta_t_ms,
        "keypoints": [
            {
                "label": k.keypoint.label,
                "servo_deg": [float(v) for v in k.servo_deg],
                "joints_deg": _deg(k.keypoint.joints_rad),
                "target_mm": None if k.target_m is None else _mm(k.target_m),
                "method": None if k.ik is None else k.ik.method,
                "notes": [] if k.ik is None else list(k.ik.notes),
                "quantisation_error_mm": round(k.quantisation_error_m * 1000.0, 3),
            }
            for k in plan.keypoints
        ],
        "path": {
            "steps": plan.path.n_steps,
            "duration_s": plan.path.duration_s,
            "length_mm": round(plan.path_length_m() * 1000.0, 1),
            "servo_deg": [[float(v) for v in row] for row in plan.path.servo_deg],
            "segment": plan.path.segment.tolist(),
            "step": plan.path.step.tolist(),
        },
        "safety": plan.safety.as_dict(),
    }


def format_plan(plan: Any) -> str:
    """A readable table of a plan: keypoints in servo degrees, path and safety."""
    names = [j.name for j in plan.profile.joints] + ["gripper"]
    width = max(len(k.keypoint.label) for k in plan.keypoints)
    lines = [f"{plan.profile.name}: pick-and-place"
             + (f" of {plan.object_name}" if plan.object_name else ""),
             f"{'#':>2} {'keypoint':<{width}} " + " ".join(f"{n[:11]:>11}" for n in names)
             + "  target mm"]
    for i, k in enumerate(plan.keypoints):
        target = "" if k.target_m is None else " ".join(f"{v:6.1f}" for v in _mm(k.target_m))
        lines.append(f"{i:>2} {k.keypoint.label:<{width}} "
                     + " ".join(f"{v:11.0f}" for v in k.servo_deg) + f"  {target}")
    lines.append(f"path: {plan.path.n_steps} steps of {plan.path.delta_t_ms:g} ms = "
                 f"{plan.path.duration_s:.2f} s, tip travels {plan.path_length_m() * 1000:.0f}"
                 f" mm, lowest tip {plan.safety.min_tip_z_m * 1000:.1f} mm")
    worst = max(k.quantisation_error_m for k in plan.keypoints)
    lines.append(f"servo rounding moves a keypoint's tip by at most {worst * 1000:.1f} mm")
    lines.append("safety: " + ("ok" if plan.safety.ok else "REFUSED"))
    lines += [f"  violation: {v.describe()}" for v in plan.safety.violations]
    lines += [f"  warning: {w.describe()}" for w in plan.safety.warnings]
    notes = [f"  note ({k.keypoint.label}): {n}" for k in plan.keypoints if k.ik
             for n in k.ik.notes]
    return "\n".join(lines + notes)


def build_plan(profile_name: str, pick_mm: Sequence[float], place_mm: Sequence[float] | None,
               object_name: str | None, yaw_deg: float = 0.0, delta_t_ms: float | None = None,
               base_first: bool = True) -> Any:
    from roboeye.kinematics.grasp import plan_pick_place
    from roboeye.profiles import find_object, load_object_profiles, load_robot_profile

    profile = load_robot_profile(profile_name)
    obj = None if object_name is None else find_object(load_object_profiles(), object_name)
    return plan_pick_place(
        profile, np.array(pick_mm) / 1000.0,
        None if place_mm is None else np.array(place_mm) / 1000.0, obj,
        object_yaw_rad=math.radians(yaw_deg), delta_t_ms=delta_t_ms, base_first=base_first)


def run_plan(args: argparse.Namespace) -> int:
    plan = build_plan(args.profile, args.pick, args.place, args.object, args.yaw_deg,
                      args.delta_t_ms, not args.others_first)
    plan.safety.require_ok()
    print(json.dumps(plan_to_dict(plan)) if args.json else format_plan(plan))
    return 0
