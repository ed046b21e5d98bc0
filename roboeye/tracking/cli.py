"""`roboeye track [FILE]`: the marker tracker run offline over `roboeye detect --json` lines.

Each input line (with "t", the capture time in seconds) gives one output line
{"t", "frame", "tracks": [{"id", "state", "tvec", "rvec", "nis", "nis_mean", "noise_scale"}]}:
poses in the robot frame ("frame": "robot") when a calibration directory with a fixed
camera's robot.yaml is given, else in the input's camera frame ("frame": "camera"). "nis" is
the normalised innovation squared of the track's latest accepted measurement and "nis_mean"
its running mean (6 when the filter is consistent); "noise_scale" is the learnt real / stated
noise (position, rotation). A bad line is reported on stderr with its number and answered
with the unchanged tracks plus "error"; the exit status is then 2 at the end. Blank lines are
skipped.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import IO, Any

from roboeye.errors import UserError
from roboeye.validation.arguments import float_in

DEFAULT_FOCAL_PX = 1000.0


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "track",
        help="filter marker poses over time (Kalman tracks) from detection JSON lines",
        description=__doc__.splitlines()[0],
    )
    parser.add_argument("file", nargs="?", help="detection lines (default: stdin)")
    parser.add_argument(
        "--camera", help="camera file (ROS or OpenCV YAML): its focal length sets lateral noise"
    )
    parser.add_argument(
        "--calibration",
        metavar="DIR",
        help="calibration directory (camera.yaml, robot.yaml of a fixed camera): tracks in the "
        "robot frame, focal length from camera.yaml",
    )
    parser.add_argument(
        "--focal-px",
        type=float_in(1.0, 1e6),
        default=None,
        help=f"focal length in pixels when no --camera is given (default {DEFAULT_FOCAL_PX:g})",
    )
    parser.add_argument(
        "--marker-length",
        type=float_in(1e-4, 10.0),
        default=None,
        help="marker side in metres (default: from the corners and the focal length)",
    )
    parser.set_defaults(handler=run_track)


def _track_json(snapshot: Any) -> dict[str, Any]:
    from roboeye.geometry import transform_to_rvec_tvec

    rvec, tvec = transform_to_rvec_tvec(snapshot.T_frame_object)

    def number(value: float | None) -> float | None:
        return None if value is None else round(float(value), 3)

    return {
        "id": snapshot.track_id,
        "state": str(snapshot.state),
        "tvec": [round(float(v), 6) for v in tvec],
        "rvec": [round(float(v), 6) for v in rvec],
        "nis": number(snapshot.nis),
        "nis_mean": number(snapshot.nis_mean),
        "noise_scale": [number(v) for v in snapshot.noise_scale],
    }


def _robot_calibration(directory: str) -> tuple[float, Any]:
    """(focal length in pixels, T_robot_cam) of a calibration directory with a fixed camera."""
    from roboeye.calibration.calibration_dir import ROBOT_FILE, load_calibration_dir

    calibration = load_calibration_dir(directory)
    camera, robot = calibration.camera, calibration.robot
    if robot is None:
        raise UserError(
            f"{directory}: no {ROBOT_FILE}: robot-frame tracks need T_robot_cam "
            "(roboeye calibrate robot)"
        )
    if robot.T_robot_cam is None:
        raise UserError(
            f"{directory}/{ROBOT_FILE}: mount {robot.mount}: a wrist camera's T_robot_cam "
            "changes with the arm's pose, which detection lines do not carry (expected mount "
            "fixed)"
        )
    return float((camera.K[0, 0] + camera.K[1, 1]) / 2.0), robot.T_robot_cam


def _focal_px(args: argparse.Namespace) -> float:
    if args.camera:
        from roboeye.calibration.camera_file import load_camera

        camera = load_camera(args.camera)
        return float((camera.K[0, 0] + camera.K[1, 1]) / 2.0)
    return DEFAULT_FOCAL_PX if args.focal_px is None else args.focal_px


def track_stream(lines: IO[str], out: IO[str], err: IO[str], tracker: Any) -> int:
    """Run the tracker over a stream of lines; returns the number of bad lines."""
    from roboeye.tracking.detection_lines import parse_detection_line
    from roboeye.validation.documents import MAX_LINE_CHARS, bounded_lines

    frame = "camera" if tracker.T_robot_cam is None else "robot"
    bad = 0
    for number, line in bounded_lines(lines):
        if line is not None and not line.strip():
            continue
        record: dict[str, Any]
        try:
            if line is None:
                raise UserError(f"longer than {MAX_LINE_CHARS} characters")
            t, markers = parse_detection_line(line)
            if tracker.t is not None and t < tracker.t:
                raise UserError(f'"t" = {t} is before the previous line\'s {tracker.t}')
            snapshots = tracker.update_detections(t, markers)
            record = {"t": t, "frame": frame, "tracks": [_track_json(s) for s in snapshots]}
        except UserError as error:
            bad += 1
            message = f"line {number}: {error}"
            print(f"roboeye track: {message}", file=err)
            record = {
                "t": tracker.t,
                "frame": frame,
                "tracks": [_track_json(s) for s in tracker.snapshots()],
                "error": message,
            }
        out.write(json.dumps(record) + "\n")
    return bad


def run_track(args: argparse.Namespace) -> int:
    from roboeye.tracking.manager import MarkerTracker
    from roboeye.tracking.measurement import MarkerNoiseModel

    if args.calibration and (args.camera or args.focal_px is not None):
        raise UserError(
            "--calibration: its camera.yaml sets the focal length; drop --camera/--focal-px"
        )
    T_robot_cam = None
    if args.calibration:
        focal_px, T_robot_cam = _robot_calibration(args.calibration)
    else:
        focal_px = _focal_px(args)
    tracker = MarkerTracker(
        noise=MarkerNoiseModel(focal_px=focal_px),
        T_robot_cam=T_robot_cam,
        marker_length_m=args.marker_length,
    )
    if args.file is None:
        if sys.stdin is None:  # started with `<&-`
            raise UserError("stdin is closed: give the detection lines as FILE or on stdin")
        sys.stdin.reconfigure(errors="replace")  # type: ignore[union-attr]
        bad = track_stream(sys.stdin, sys.stdout, sys.stderr, tracker)
    else:
        try:
            handle = open(args.file, encoding="utf-8", errors="replace")  # noqa: SIM115 - closed below
        except OSError as error:
            raise UserError(f"{args.file}: cannot read ({error.strerror})") from None
        with handle:
            bad = track_stream(handle, sys.stdout, sys.stderr, tracker)
    return 2 if bad else 0
