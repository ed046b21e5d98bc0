"""`roboeye track [FILE]`: the marker tracker run offline over `roboeye detect --json` lines.

Each input line (with "t", the capture time in seconds) gives one output line
{"t", "tracks": [{"id", "state", "tvec", "rvec"}]} in the input's (camera) frame. A bad line
is reported on stderr with its number and answered with the unchanged tracks plus "error";
the exit status is then 2 at the end. Blank lines are skipped.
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
    return {
        "id": snapshot.track_id,
        "state": str(snapshot.state),
        "tvec": [round(float(v), 6) for v in tvec],
        "rvec": [round(float(v), 6) for v in rvec],
    }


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
            record = {"t": t, "tracks": [_track_json(s) for s in snapshots]}
        except UserError as error:
            bad += 1
            message = f"line {number}: {error}"
            print(f"roboeye track: {message}", file=err)
            record = {
                "t": tracker.t,
                "tracks": [_track_json(s) for s in tracker.snapshots()],
                "error": message,
            }
        out.write(json.dumps(record) + "\n")
    return bad


def run_track(args: argparse.Namespace) -> int:
    from roboeye.tracking.manager import MarkerTracker
    from roboeye.tracking.measurement import MarkerNoiseModel

    tracker = MarkerTracker(
        noise=MarkerNoiseModel(focal_px=_focal_px(args)), marker_length_m=args.marker_length
    )
    if args.file is None:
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
