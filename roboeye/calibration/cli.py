"""`roboeye calibrate intrinsics | extrinsics | robot | joint-offsets`.

Every command computes everything first and writes its files only at the end, each one
atomically, so a bad input (too few views, no pattern, a wrong pattern size) leaves nothing
half-written: a one-line message and exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from roboeye.errors import UserError
from roboeye.progress import Progress, progress
from roboeye.validation.arguments import float_in, floats_in, int_in

DEFAULT_LIVE_VIEWS = 15
#: Bound of lengths and positions given in mm (10 m: beyond any table-top robot).
MAX_MM = 10_000.0
#: A marker on the gripper is within half a metre of the gripper frame.
MAX_MOUNT_MM = 500.0
#: OpenCV's pattern detectors need a few pixels per square on a board of at least 3x3.
MIN_VIEW_SIDE_PX = 32


def register(subparsers: argparse._SubParsersAction) -> None:
    calibrate = subparsers.add_parser("calibrate", help="camera and robot calibration")
    commands = calibrate.add_subparsers(dest="calibrate_command", metavar="WHAT")
    commands.required = True

    intr = commands.add_parser("intrinsics", help="camera matrix and distortion (Zhang)")
    _pattern_arguments(intr, required=True)
    intr.add_argument("--model", default="plumb_bob",
                      choices=["plumb_bob", "rational_polynomial"],
                      help="distortion model: 5 coefficients (default) or 8 (wide-angle)")
    intr.add_argument("--format", default="ros", choices=["ros", "opencv"],
                      help="ROS camera_info YAML (default) or OpenCV FileStorage YAML")
    intr.add_argument("--report", type=Path, help="PNG report (default: OUT with .png)")
    intr.add_argument("--min-views", type=int_in(1, 1000), default=4,
                      help="fewer views with the pattern found is an error (default 4)")
    intr.add_argument("--device", metavar="DEVICE",
                      help="capture views live from a video device (/dev/video0, an index or "
                           "a video file) instead of IMAGE files")
    intr.add_argument("--views", type=int_in(1, 1000), default=DEFAULT_LIVE_VIEWS,
                      help="views to capture with --device")
    intr.add_argument("--name", default="camera", help="camera_name in the file")
    intr.add_argument("-o", "--output", type=Path, required=True,
                      help="camera file to write (e.g. calib/camera.yaml)")
    intr.add_argument("images", nargs="*", type=Path, help="views of the pattern (PNG, JPEG)")
    intr.set_defaults(handler=_intrinsics)

    extr = commands.add_parser("extrinsics", help="T_cam_world from a board or markers")
    extr.add_argument("--camera", type=Path, required=True, help="camera YAML")
    _pattern_arguments(extr, required=False)
    extr.add_argument("--markers", type=Path, help="LAYOUT.toml of markers at known poses")
    extr.add_argument("--detector", default="opencv", choices=["opencv", "roboeye"],
                      help="marker detector for --markers (default opencv)")
    extr.add_argument("-o", "--output", type=Path, required=True,
                      help="extrinsics file to write (e.g. calib/extrinsics.yaml)")
    extr.add_argument("image", type=Path, help="one view of the board or markers on the table")
    extr.set_defaults(handler=_extrinsics)

    robot = commands.add_parser("robot", help="robot <-> camera from a gripper marker")
    _robot_arguments(robot)
    _manual_arguments(robot, "RoboEye's manual method: the world origin in the robot frame "
                             "(axes aligned); needs --extrinsics, no observations")
    robot.add_argument("-o", "--output", type=Path, required=True,
                       help="robot calibration to write (e.g. calib/robot.yaml)")
    robot.set_defaults(handler=_robot)

    offsets = commands.add_parser("joint-offsets", help="joint zero offsets by least squares")
    _robot_arguments(offsets)
    _manual_arguments(offsets, "known world origin in the robot frame (with --extrinsics): "
                               "makes the base offset observable")
    offsets.add_argument("--marker-mount-mm", type=floats_in(3, -MAX_MOUNT_MM, MAX_MOUNT_MM),
                         metavar="X,Y,Z",
                         help="known T_gripper_marker translation: makes the last joint "
                              "observable")
    offsets.add_argument("--marker-mount-rpy-deg", type=floats_in(3, -360.0, 360.0),
                         default=(0.0, 0.0, 0.0), metavar="R,P,Y",
                         help="known T_gripper_marker rotation (default 0,0,0)")
    offsets.add_argument("--link-lengths", action="store_true", help="also fit DH a and d")
    offsets.add_argument("--deflection", action="store_true",
                         help="also fit a gravity-deflection gain per joint")
    offsets.add_argument("-o", "--output", type=Path, metavar="PROFILE.toml",
                         help="where the corrected copy of the robot profile goes (default: "
                              "ROBOT.toml beside the --camera file, in the calibration "
                              "directory); never one of the shipped profiles")
    offsets.add_argument("--dry-run", action="store_true", help="print, write nothing")
    offsets.set_defaults(handler=_joint_offsets)


def _pattern_arguments(parser: argparse.ArgumentParser, required: bool) -> None:
    parser.add_argument("--pattern", choices=["checkerboard", "charuco"], required=required,
                        help="calibration board type")
    parser.add_argument("--inner-corners", type=_size, metavar="COLSxROWS",
                        help="inner corners (ChArUco: squares - 1 each way)")
    parser.add_argument("--square-mm", type=float_in(0.1, MAX_MM),
                        help="board square side as printed")
    parser.add_argument("--marker-mm", type=float_in(0.1, MAX_MM), help="ChArUco marker side")
    parser.add_argument("--dictionary", default="DICT_4X4_50", help="ChArUco dictionary")


def _robot_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--camera", type=Path, required=True, help="camera YAML")
    parser.add_argument("--robot", default="braccio", help="robot profile name or path")
    parser.add_argument("--observations", type=Path, help="observations JSON (see README)")
    parser.add_argument("--extrinsics", type=Path, help="extrinsics.yaml: adds T_robot_world")
    parser.add_argument("--detector", default="opencv", choices=["opencv", "roboeye"],
                        help="marker detector for the observation images")


def _manual_arguments(parser: argparse.ArgumentParser, origin_help: str) -> None:
    parser.add_argument("--manual-origin-mm", type=floats_in(3, -MAX_MM, MAX_MM), metavar="X,Y,Z",
                        help=origin_help)
    parser.add_argument("--manual-yaw-deg", type=float_in(-360.0, 360.0), default=0.0,
                        help="world x axis turned by this yaw from the robot's x axis")


def _size(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected COLSxROWS, e.g. 9x6") from None
    if not (2 <= cols <= 100 and 2 <= rows <= 100):
        raise argparse.ArgumentTypeError(f"{text!r}: expected 2x2 to 100x100 inner corners")
    return cols, rows


def _pattern(args: argparse.Namespace):  # -> Pattern
    from roboeye.calibration.patterns import CharucoPattern, CheckerboardPattern

    if args.inner_corners is None or args.square_mm is None or args.square_mm <= 0:
        raise UserError("--pattern needs --inner-corners COLSxROWS and --square-mm > 0")
    cols, rows = args.inner_corners
    if args.pattern == "checkerboard":
        return CheckerboardPattern(cols, rows, args.square_mm / 1e3)
    if args.marker_mm is None or not 0 < args.marker_mm < args.square_mm:
        raise UserError("--pattern charuco needs --marker-mm smaller than --square-mm")
    return CharucoPattern(cols + 1, rows + 1, args.square_mm / 1e3, args.marker_mm / 1e3,
                          args.dictionary)


def _read_image(path: Path) -> np.ndarray:
    from roboeye.validation.images import read_image

    image = read_image(path)
    if min(image.shape[:2]) < MIN_VIEW_SIDE_PX:
        raise UserError(f"{path}: image is {image.shape[1]}x{image.shape[0]}, too small for "
                        f"a calibration view (at least {MIN_VIEW_SIDE_PX} px a side)")
    return image


# ----------------------------------------------------------------------------- intrinsics
def _intrinsics(args: argparse.Namespace) -> int:
    from roboeye.calibration.camera_file import camera_opencv_bytes, camera_ros_bytes
    from roboeye.calibration.intrinsics import calibrate_intrinsics
    from roboeye.calibration.reports import intrinsics_report_png
    from roboeye.fileio import OutputSet, check_distinct

    report = args.report or args.output.with_suffix(".png")
    check_distinct({"the camera file (-o)": args.output,
                    "the report (--report; default: -o with .png)": report},
                   inputs=args.images or ())
    pattern = _pattern(args)
    if args.device is not None:
        views, size = _capture_views(args.device, pattern, args.views)
    else:
        if not args.images:
            raise UserError("give IMAGE files or --device DEVICE")
        views, size = _detect_in_images(args.images, pattern)
    if all(view is None for _, view in views):
        raise UserError(
            f"{pattern.describe()} not found in any of the {len(views)} images: "
            "check --pattern, --inner-corners (inner corners, not squares) and --dictionary"
        )
    result = calibrate_intrinsics(views, size[0], size[1], args.model,
                                  min_views=args.min_views, name=args.name)
    png = intrinsics_report_png(result)
    camera_bytes = camera_opencv_bytes if args.format == "opencv" else camera_ros_bytes
    with OutputSet() as outputs:  # both files or neither
        outputs.add(args.output, camera_bytes(result.camera))
        outputs.add(report, png)
    _print_intrinsics(result, args.output, report)
    return 0


def _detect_in_images(paths: list[Path], pattern) -> tuple[list, tuple[int, int]]:
    from roboeye.vision.images import to_gray

    views, size = [], None
    unique = len({path.name for path in paths}) == len(paths)  # views are named in reports
    if len(set(paths)) != len(paths):
        twice = next(path for path in paths if paths.count(path) > 1)
        raise UserError(f"{twice}: the same view given twice")
    for path in progress(paths, "finding the pattern", piped_lines=False):
        image = _read_image(path)
        image_size = (image.shape[1], image.shape[0])
        if size is None:
            size = image_size
        elif image_size != size:
            raise UserError(
                f"{path}: image is {image_size[0]}x{image_size[1]}, the first image is "
                f"{size[0]}x{size[1]}: all views must come from one camera mode"
            )
        views.append((path.name if unique else str(path), pattern.detect(to_gray(image))))
    assert size is not None
    return views, size


def _capture_views(device: str, pattern, n_views: int) -> tuple[list, tuple[int, int]]:
    """Grab frames until `n_views` views with the pattern in distinct places are kept."""
    import cv2

    from roboeye.vision.images import to_gray

    source: int | str = int(device) if device.isdigit() else device
    capture = cv2.VideoCapture(source)
    if not capture.isOpened():
        raise UserError(f"--device {device}: cannot open the video device")
    views: list = []
    size = (0, 0)
    # Its one-line errors are stderr's only content when piped: the bar is for terminals.
    bar = Progress(n_views, "views (move the board to a new place / angle)", piped_lines=False)
    try:
        misses = 0
        while len(views) < n_views:
            ok, frame = capture.read()
            if not ok:
                misses += 1
                if misses > 100:
                    raise UserError(f"--device {device}: the device gives no frames")
                continue
            size = (frame.shape[1], frame.shape[0])
            view = pattern.detect(to_gray(frame))
            if view is None or not _is_new_view(view, [v for _, v in views], size):
                continue
            views.append((f"live_{len(views):02d}", view))
            bar.update(len(views))
    finally:
        bar.close()
        capture.release()
    return views, size


def _is_new_view(view, kept: list, size: tuple[int, int]) -> bool:
    """A view counts if its corners moved > 5 % of the image width from every kept view."""
    for other in kept:
        if len(other.image_points_px) == len(view.image_points_px):
            shift = np.mean(np.linalg.norm(other.image_points_px - view.image_points_px, axis=1))
            if shift < 0.05 * size[0]:
                return False
    return True


def _print_intrinsics(result, output: Path, report: Path) -> None:
    camera = result.camera
    print(f"camera: fx {camera.K[0, 0]:.2f} fy {camera.K[1, 1]:.2f} "
          f"cx {camera.K[0, 2]:.2f} cy {camera.K[1, 2]:.2f} px; dist {camera.dist.round(5)}")
    print(f"overall RMS reprojection error: {result.rms_px:.3f} px")
    for view in result.views:
        error = "-" if view.rms_px is None else f"{view.rms_px:.3f} px"
        status = f"REJECTED: {view.rejected}" if view.rejected else "ok"
        print(f"  {view.name:<32} {view.n_corners:4d} corners  {error:>10}  {status}")
    empty = result.empty_cells()
    if empty:
        print(f"coverage: no corners in {', '.join(empty)}: add views with the board there")
    else:
        print("coverage: every image region has corners")
    print(f"wrote {output} and {report}")


def _refuse_output_over_inputs(args: argparse.Namespace, output: Path) -> None:
    """-o is never one of the files the command reads (a camera file written over by the
    result it was needed for); refused before any work."""
    from roboeye.fileio import check_distinct

    inputs = [getattr(args, name, None) for name in ("camera", "extrinsics", "observations",
                                                     "markers", "image")]
    check_distinct({"the result (-o)": output}, inputs=[p for p in inputs if p is not None])


# ----------------------------------------------------------------------------- extrinsics
def _extrinsics(args: argparse.Namespace) -> int:
    from roboeye.calibration.calibration_dir import save_extrinsics
    from roboeye.calibration.camera_file import load_camera
    from roboeye.calibration.extrinsics import (
        Extrinsics,
        extrinsics_from_markers,
        load_marker_layout,
        solve_pnp_refined,
    )
    from roboeye.calibration.patterns import detect_markers
    from roboeye.vision.images import to_gray

    if (args.pattern is None) == (args.markers is None):
        raise UserError("give exactly one of --pattern ... or --markers LAYOUT.toml")
    _refuse_output_over_inputs(args, args.output)
    camera = load_camera(args.camera)
    image = _read_image(args.image)
    if (image.shape[1], image.shape[0]) != (camera.width, camera.height):
        raise UserError(
            f"{args.image}: image is {image.shape[1]}x{image.shape[0]}, {args.camera} is "
            f"{camera.width}x{camera.height}"
        )
    if args.markers is not None:
        layout = load_marker_layout(args.markers)
        found = detect_markers(image, layout.dictionary, args.detector, camera)
        result, used = extrinsics_from_markers(camera, layout, found)
        source = f"markers {used} of {args.markers.name}"
    else:
        pattern = _pattern(args)
        view = pattern.detect(to_gray(image))
        if view is None:
            raise UserError(f"{args.image}: {pattern.describe()} not found")
        result = solve_pnp_refined(camera, view.object_points_m, view.image_points_px)
        source = pattern.describe()
    n_points = len(result.residuals_px)
    save_extrinsics(args.output, Extrinsics(result.T_cam_world, result.rms_px, n_points,
                                            camera.width, camera.height, source))
    T_world_cam = np.linalg.inv(result.T_cam_world)
    print(f"T_cam_world from {source}: {n_points} points, RMS {result.rms_px:.3f} px")
    print(f"camera at {np.round(T_world_cam[:3, 3] * 1e3, 1)} mm in the world frame")
    print(f"wrote {args.output}")
    return 0


# ----------------------------------------------------------------------------- robot
def _load_robot_inputs(args: argparse.Namespace):
    from roboeye.calibration.calibration_dir import load_extrinsics
    from roboeye.calibration.camera_file import load_camera
    from roboeye.kinematics.dh import DHChain
    from roboeye.profiles import load_robot_profile

    camera = load_camera(args.camera)
    profile = load_robot_profile(args.robot)
    extrinsics = load_extrinsics(args.extrinsics) if args.extrinsics else None
    if extrinsics is not None and (extrinsics.image_width, extrinsics.image_height) != (
        camera.width, camera.height
    ):
        raise UserError(f"{args.extrinsics}: image size does not match {args.camera}")
    return camera, profile, DHChain.from_profile(profile), extrinsics


def _observations(args: argparse.Namespace, camera, profile):
    from roboeye.calibration.observations import load_observations
    from roboeye.calibration.patterns import detect_markers

    if args.observations is None:
        raise UserError("--observations FILE is needed (or --manual-origin-mm for robot)")
    loaded = load_observations(
        args.observations, profile, (camera.width, camera.height),
        lambda image, dictionary: detect_markers(image, dictionary, args.detector, camera),
    )
    for reason in loaded.skipped:
        print(f"skipped {reason}", file=sys.stderr)
    return loaded


def _manual_T_robot_world(args: argparse.Namespace) -> np.ndarray:
    from roboeye.calibration.robot_camera import manual_robot_world

    return manual_robot_world(np.asarray(args.manual_origin_mm) / 1e3,
                              np.radians(args.manual_yaw_deg))


def _robot(args: argparse.Namespace) -> int:
    from roboeye.calibration.calibration_dir import RobotCalibration, save_robot_calibration
    from roboeye.calibration.robot_camera import calibrate_robot_camera
    from roboeye.kinematics.dh import fk

    _refuse_output_over_inputs(args, args.output)
    camera, profile, chain, extrinsics = _load_robot_inputs(args)
    if args.manual_origin_mm is not None:
        if extrinsics is None:
            raise UserError("--manual-origin-mm needs --extrinsics (the camera's T_cam_world)")
        if args.observations is not None:
            raise UserError("--manual-origin-mm takes no --observations (the manual method "
                            "uses none)")
        T_robot_world = _manual_T_robot_world(args)
        T_robot_cam = T_robot_world @ np.linalg.inv(extrinsics.T_cam_world)
        calibration = RobotCalibration("fixed", T_robot_cam, None, None, T_robot_world,
                                       extrinsics.reprojection_error_px, 0, "manual")
    else:
        loaded = _observations(args, camera, profile)
        result = calibrate_robot_camera(camera, loaded.observations, lambda Q: fk(chain, Q),
                                        loaded.mount)
        fixed = loaded.mount == "fixed"
        T_robot_cam = np.linalg.inv(result.A) if fixed else None
        T_robot_world = (T_robot_cam @ extrinsics.T_cam_world
                         if fixed and extrinsics is not None else None)
        calibration = RobotCalibration(
            loaded.mount, T_robot_cam, None if fixed else np.linalg.inv(result.A),
            result.B if fixed else None, T_robot_world, result.rms_px,
            len(loaded.observations), "calibrateRobotWorldHandEye+LM" if fixed
            else "calibrateHandEye+LM",
        )
        print(f"{len(loaded.observations)} poses: RMS {result.initial_rms_px:.3f} px "
              f"(closed form) -> {result.rms_px:.3f} px (refined)")
    save_robot_calibration(args.output, calibration)
    if calibration.T_robot_world is not None:
        print(f"world origin at {np.round(calibration.T_robot_world[:3, 3] * 1e3, 1)} mm "
              "in the robot frame")
    print(f"wrote {args.output}")
    return 0


def _joint_offsets(args: argparse.Namespace) -> int:
    from roboeye.calibration.joint_offsets import corrected_servo_zero_deg, estimate_joint_offsets
    from roboeye.calibration.robot_camera import closed_form
    from roboeye.geometry import make_transform, rpy_to_matrix
    from roboeye.kinematics.dh import fk
    from roboeye.profiles import resolve_robot_profile_path, write_joint_zero_offsets

    source = resolve_robot_profile_path(args.robot)
    output = args.output or args.camera.parent / f"{source.stem}.toml"
    _refuse_output_over_inputs(args, output)
    camera, profile, chain, extrinsics = _load_robot_inputs(args)
    loaded = _observations(args, camera, profile)
    A, B = closed_form(camera, loaded.observations, lambda Q: fk(chain, Q), loaded.mount)
    fix_A = args.manual_origin_mm is not None
    if fix_A:
        if extrinsics is None or loaded.mount != "fixed":
            raise UserError("--manual-origin-mm needs --extrinsics and a fixed camera")
        A = extrinsics.T_cam_world @ np.linalg.inv(_manual_T_robot_world(args))
    fix_B = args.marker_mount_mm is not None
    if fix_B:
        if loaded.mount != "fixed":
            raise UserError("--marker-mount-mm is for the fixed camera (marker on the gripper)")
        B = make_transform(rpy_to_matrix(*np.radians(args.marker_mount_rpy_deg)),
                           np.asarray(args.marker_mount_mm) / 1e3)
    result = estimate_joint_offsets(
        camera, loaded.observations, chain, A, B, loaded.mount, fix_A=fix_A, fix_B=fix_B,
        link_lengths=args.link_lengths, deflection=args.deflection,
    )
    zero_deg = corrected_servo_zero_deg(profile, result.offsets_rad)
    print(f"RMS reprojection error: {result.rms_before_px:.3f} px before, "
          f"{result.rms_after_px:.3f} px after ({len(loaded.observations)} poses)")
    for index, joint in enumerate(profile.joints):
        held = "  (not observable: held at 0)" if index in result.held_joints else ""
        print(f"  {joint.name:<12} offset {np.degrees(result.offsets_rad[index]):+7.3f} deg  "
              f"servo_zero_deg {joint.servo_zero_deg:g} -> {zero_deg[index]:.3f}{held}")
    if args.link_lengths:
        print(f"  da mm {np.round(result.link_da_m * 1e3, 2)}  dd mm "
              f"{np.round(result.link_dd_m * 1e3, 2)} (not written to the profile)")
    if args.deflection:
        print(f"  deflection gains deg/m {np.degrees(result.deflection_gains_rad_per_m).round(3)}"
              " (not written to the profile)")
    if args.dry_run:
        print(f"dry run: {output} not written")
    else:
        write_joint_zero_offsets(source, [float(z) for z in zero_deg], output)
        print(f"wrote {output} ({source} with the new servo_zero_deg; use --robot {output})")
    return 0
