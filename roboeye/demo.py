"""`roboeye demo`: the most complete job available without hardware.

For now: plan a simulated pick-and-place for a robot profile (the Braccio by default) and print
its keypoints in servo degrees, the interpolated path and the safety report. `run_demo` is kept
small so the end-to-end simulation can extend it.
"""

from __future__ import annotations

import argparse

#: The demo scene, robot frame, mm: a 40 mm ArUco cube on the table, turned by 30 degrees,
#: carried to a spot on the other side of the base.
DEMO_OBJECT = "aruco-cube-40"
DEMO_PICK_MM = (200.0, 50.0, 40.0)
DEMO_PLACE_MM = (50.0, -220.0, 40.0)
DEMO_YAW_DEG = 30.0


def register(subparsers: argparse._SubParsersAction) -> None:
    demo = subparsers.add_parser("demo", help="plan and print a simulated pick-and-place")
    demo.add_argument("--profile", default="braccio", help="robot profile name or path")
    demo.set_defaults(handler=run_demo)


def run_demo(args: argparse.Namespace) -> int:
    from roboeye.kinematics.cli import build_plan, format_plan

    plan = build_plan(args.profile, DEMO_PICK_MM, DEMO_PLACE_MM, DEMO_OBJECT, DEMO_YAW_DEG)
    print(f"demo: pick {DEMO_OBJECT} at {DEMO_PICK_MM} mm (yaw {DEMO_YAW_DEG:g} deg), "
          f"place at {DEMO_PLACE_MM} mm")
    print(format_plan(plan))
    plan.safety.require_ok()
    return 0
