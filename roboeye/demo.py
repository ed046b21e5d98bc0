"""`roboeye demo`: the simulated end-to-end job, on the code paths real hardware uses.

A webcam frame of a simulated table is rendered; the RoboEye pipeline finds the marker cubes
and their poses; each cube is planned (IK, RoboEye interpolation, safety) to a bin and the
keypoints go through the FSM mirror over a real pseudo-terminal to the firmware emulator
(or, with `--port`, to any firmware: the real one in simavr or on an Uno), which runs them.
The simulated cubes follow the gripper, and a last frame checks by vision where they landed.
`--plan-only` prints one plan and stops.
"""

from __future__ import annotations

import argparse
import asyncio
import math
from dataclasses import dataclass

import numpy as np

from roboeye.validation.arguments import int_in, port_url

#: The plan-only scene, robot frame, mm: a 40 mm ArUco cube, turned by 30 degrees, carried to
#: a spot on the other side of the base.
DEMO_OBJECT = "aruco-cube-40"
DEMO_PICK_MM = (200.0, 50.0, 40.0)
DEMO_PLACE_MM = (50.0, -220.0, 40.0)
DEMO_YAW_DEG = 30.0
#: Where the cubes go, by marker id: bins on the right of the base (robot frame, mm).
BIN_XY_MM = {1: (120.0, -170.0), 2: (30.0, -210.0), 3: (190.0, -110.0)}
CUBES = ("aruco-cube-30", "aruco-cube-40", "aruco-cube-50")


def register(subparsers: argparse._SubParsersAction) -> None:
    demo = subparsers.add_parser(
        "demo", help="simulated end-to-end pick-and-place (camera, vision, planning, firmware)")
    demo.add_argument("--profile", default="braccio", help="robot profile name or path")
    demo.add_argument("--seed", type=int_in(0, 2**32 - 1), default=7,
                      help="seed of the simulated table")
    demo.add_argument("--step-ms", type=int_in(1, 1000), default=None,
                      help="firmware step delay per degree (default: the profile's minimum)")
    demo.add_argument("--port", metavar="URL", type=port_url,
                      help="drive this firmware instead of the built-in emulator: a serial "
                           "port, a pty of `firmware/sim/run` (the real firmware in simavr) "
                           "or socket://host:port")
    demo.add_argument("--plan-only", action="store_true",
                      help="only plan and print one pick-and-place, no simulation")
    demo.set_defaults(handler=run_demo)


def run_demo(args: argparse.Namespace) -> int:
    if args.plan_only:
        return _print_plan(args.profile)
    return asyncio.run(_simulate(args))


def _print_plan(profile_name: str) -> int:
    from roboeye.kinematics.cli import build_plan, format_plan

    plan = build_plan(profile_name, DEMO_PICK_MM, DEMO_PLACE_MM, DEMO_OBJECT, DEMO_YAW_DEG)
    print(f"demo: pick {DEMO_OBJECT} at {DEMO_PICK_MM} mm (yaw {DEMO_YAW_DEG:g} deg), "
          f"place at {DEMO_PLACE_MM} mm")
    print(format_plan(plan))
    plan.safety.require_ok()
    return 0


@dataclass(frozen=True)
class SeenCube:
    """A cube as the camera found it: the marker's centre and yaw in the robot frame."""

    marker_id: int
    marker_centre_world_m: np.ndarray
    yaw_rad: float


def _locate_cubes(world, detector) -> dict[int, SeenCube]:
    from roboeye.geometry import invert_transform
    from roboeye.vision.pose import marker_pose_world

    result = detector.detect(world.render())
    T_world_cam = invert_transform(world.T_cam_world)
    seen: dict[int, SeenCube] = {}
    for marker in result.markers:
        if marker.rvec is None or marker.tvec is None:
            continue
        T_world_marker = marker_pose_world(T_world_cam, marker.rvec, marker.tvec)
        yaw = math.atan2(T_world_marker[1, 0], T_world_marker[0, 0])
        seen[marker.marker_id] = SeenCube(marker.marker_id, T_world_marker[:3, 3], yaw)
    return seen


def _mm(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{1000 * x:6.1f}" for x in v) + ")"


async def _simulate(args: argparse.Namespace) -> int:
    from roboeye.control.frames import State
    from roboeye.control.mirror import FirmwareMirror
    from roboeye.control.transport import serial_factory
    from roboeye.kinematics.grasp import plan_pick_place
    from roboeye.profiles import find_object, load_object_profiles, load_robot_profile
    from roboeye.sim.emulator import FirmwareEmulator
    from roboeye.sim.pty_link import PtyFirmware
    from roboeye.sim.tabletop import DICTIONARY, Tabletop, firmware_config
    from roboeye.vision.detector import MarkerDetector

    profile = load_robot_profile(args.profile)
    objects = load_object_profiles()
    cubes = [find_object(objects, name) for name in CUBES]
    world = Tabletop.random(profile, cubes, np.random.default_rng(args.seed))
    lengths = {o.marker_id: o.marker_length_m for o in cubes}
    detector = MarkerDetector(DICTIONARY, camera=world.camera, marker_length_m=lengths)
    step_ms = args.step_ms or int(profile.step_delay_ms_min)

    print(f"roboeye demo: {profile.name} arm, simulated {world.camera.width}x"
          f"{world.camera.height} webcam, {len(cubes)} marker cubes (seed {args.seed})")
    seen = await asyncio.to_thread(_locate_cubes, world, detector)
    print(f"\n1. camera frame: {len(seen)} of {len(cubes)} cubes found")
    print("   id  seen at (mm)                 truth (mm)                   error mm  yaw err deg")
    for cube in world.cubes:
        found = seen.get(cube.obj.marker_id)
        truth = cube.marker_centre_world_m
        if found is None:
            print(f"   {cube.obj.marker_id:2d}  not found                    {_mm(truth)}")
            continue
        error_mm = 1000 * np.linalg.norm(found.marker_centre_world_m - truth)
        yaw_err = math.degrees((found.yaw_rad - cube.yaw_rad + math.pi / 4) % (math.pi / 2)
                               - math.pi / 4)
        print(f"   {cube.obj.marker_id:2d}  {_mm(found.marker_centre_world_m)}  {_mm(truth)}"
              f"  {error_mm:8.2f}  {yaw_err:11.2f}")

    emulated = None
    if args.port is None:
        emulated = PtyFirmware(lambda send: FirmwareEmulator(send, firmware_config(profile)))
        print(f"\n2. firmware emulator on {emulated.pty_name}; FSM mirror connects over it")
    else:
        print(f"\n2. firmware on {args.port}; FSM mirror connects over it")
    port = args.port or emulated.path
    failures = 0
    try:
        async with FirmwareMirror(serial_factory(port)) as mirror:
            status = await mirror.initialize()
            print(f"   initialize -> {State(status.state).name}, servos {list(status.joints)}")
            current = np.array(status.joints, dtype=float)
            for marker_id, found in sorted(seen.items()):
                obj = find_object(objects, marker_id)
                bin_xy = np.array(BIN_XY_MM[marker_id]) / 1000.0
                place = np.array([*bin_xy, obj.grasp_width_m])
                plan = plan_pick_place(profile, found.marker_centre_world_m, place, obj,
                                       object_yaw_rad=found.yaw_rad,
                                       current_servo_deg=current, delta_t_ms=step_ms)
                plan.safety.require_ok()
                keypoints = [[int(v) for v in np.rint(k)] for k in plan.servo_keypoints[1:]]
                # The arm in the simulated world: the gripper closes and opens at keypoints.
                labels = plan.labels[1:]
                closed = keypoints[labels.index("object (closed)")]
                opened = keypoints[labels.index("target (open)")]
                result = await mirror.execute_keypoints(keypoints, step_ms)
                held = world.gripper_closes(np.array(closed, float))
                if held is not None:
                    world.gripper_opens(held, np.array(closed, float), np.array(opened, float))
                current = np.array(keypoints[-1], dtype=float)
                ok = held is not None and held.obj.marker_id == marker_id
                failures += not ok
                print(f"   cube {marker_id}: {len(keypoints)} keypoints, "
                      f"{len(plan.path.servo_deg)} steps of {step_ms} ms, trajectory "
                      f"{result.traj_id} confirmed; {'grasped' if ok else 'MISSED'}, "
                      f"placed in bin {_mm(place)}")
            status = await mirror.home()
            print(f"   home -> {State(status.state).name}, servos {list(status.joints)}")
    finally:
        if emulated is not None:
            emulated.close()

    final = await asyncio.to_thread(_locate_cubes, world, detector)
    print("\n3. final frame: where the camera sees the cubes")
    print("   id  seen at (mm)                 bin (mm)                     off bin mm")
    for marker_id, bin_mm in sorted(BIN_XY_MM.items()):
        obj = find_object(objects, marker_id)
        target = np.array([*bin_mm, 1000 * obj.grasp_width_m]) / 1000.0
        found = final.get(marker_id)
        if found is None:
            failures += 1
            print(f"   {marker_id:2d}  not found                    {_mm(target)}")
            continue
        off_mm = 1000 * np.linalg.norm(found.marker_centre_world_m[:2] - target[:2])
        failures += off_mm > 10.0
        print(f"   {marker_id:2d}  {_mm(found.marker_centre_world_m)}  {_mm(target)}"
              f"  {off_mm:10.2f}")
    print(f"\n{'all cubes sorted' if failures == 0 else f'{failures} problem(s)'}")
    return 0 if failures == 0 else 1
