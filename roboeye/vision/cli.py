"""`roboeye detect` (markers in image files) and `roboeye markers print` (printable markers)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from roboeye.validation.arguments import float_in

EXIT_BAD_INPUT = 2


def register(subparsers: argparse._SubParsersAction) -> None:
    detect = subparsers.add_parser(
        "detect", help="detect markers in images (and their poses with --camera and a length)"
    )
    detect.add_argument("images", nargs="+", metavar="IMAGE", help="image files (PNG, JPEG)")
    detect.add_argument("--camera", metavar="FILE", help="ROS camera_info or OpenCV YAML")
    detect.add_argument(
        "--dictionary",
        required=True,
        metavar="NAME",
        help="e.g. DICT_4X4_50, DICT_APRILTAG_36h11, or a JSON dictionary file",
    )
    detect.add_argument(
        "--marker-length",
        type=float_in(1e-4, 10.0),
        metavar="M",
        help="outer black border edge in metres (all markers)",
    )
    detect.add_argument(
        "--objects",
        metavar="PATH",
        help="per-marker lengths from object profiles (file or directory); markers without "
        "a profile get no pose; overrides --marker-length",
    )
    detect.add_argument("--method", choices=("roboeye", "opencv"), default="roboeye",
                        help="RoboEye's pipeline (default) or OpenCV's ArucoDetector")
    detect.add_argument(
        "--extraction", choices=("adaptth-moore", "canny-dfs"), default="adaptth-moore",
        help="roboeye ROI extraction: adaptive threshold + boundary tracing (default), or Canny "
        "edges + connected components",
    )
    detect.add_argument("--refinement", choices=("geometric", "rdp"), default="geometric",
                        help="roboeye corner finding per ROI: extreme points (default) or "
                        "Ramer-Douglas-Peucker")
    detect.add_argument(
        "--opencv-refinement",
        choices=("none", "subpix", "contour", "apriltag"),
        default="subpix",
        help="corner refinement of --method opencv",
    )
    detect.add_argument("--json", action="store_true",
                        help='one JSON line per image, with "t", its capture time in seconds '
                        "(`roboeye track` reads these lines)")
    detect.add_argument("--fps", type=float_in(1e-3, 1e5), metavar="F",
                        help='the images are frames at F per second, in the order given: "t" '
                        "is index / F (default: each file's modification time)")
    detect.add_argument("--draw", metavar="OUT_DIR", help="write annotated images here")
    detect.set_defaults(handler=run_detect)

    markers = subparsers.add_parser("markers", help="marker utilities")
    # parser_class defaults to the type of `markers`: roboeye's one-line-error parser.
    marker_commands = markers.add_subparsers(dest="markers_command", metavar="COMMAND")
    marker_commands.required = True
    printing = marker_commands.add_parser("print", help="write printable markers (PNG or PDF)")
    printing.add_argument("--dictionary", required=True, metavar="NAME",
                          help="e.g. DICT_4X4_50, DICT_APRILTAG_36h11, or a JSON dictionary")
    printing.add_argument("--ids", required=True, help="ids and ranges, e.g. 0-3,7")
    printing.add_argument(
        "--length-mm",
        type=float_in(1.0, 2000.0),
        required=True,
        help="outer black border edge when printed at 100 %%",
    )
    printing.add_argument("--margin-mm", type=float_in(0.0, 500.0), default=5.0,
                          help="white margin around each marker (default 5)")
    printing.add_argument("--dpi", type=float_in(10.0, 1200.0), default=300.0,
                          help="raster resolution of the markers (default 300)")
    printing.add_argument(
        "--output",
        required=True,
        help="FILE.pdf (A4 pages), FILE.png (one id) or a directory of PNGs",
    )
    printing.set_defaults(handler=run_markers_print)


def _marker_json(marker: Any) -> dict[str, Any]:
    item: dict[str, Any] = {
        "id": marker.marker_id,
        "corners": [[float(u), float(v)] for u, v in marker.corners_px],
    }
    if marker.rvec is not None:
        item["rvec"] = [float(x) for x in marker.rvec]
        item["tvec"] = [float(x) for x in marker.tvec]
        item["reprojection_error_px"] = float(marker.reprojection_error_px)
    return item


def _drawing(out_dir: Path, image: str) -> Path:
    """Where --draw puts the drawing of one image."""
    return out_dir / (Path(image).stem + ".png")


def _human(path: str, result: Any) -> str:
    lines = [f"{path}: {len(result.markers)} marker(s) in {result.timing_ms['total']:.1f} ms"]
    for m in result.markers:
        centre = m.corners_px.mean(axis=0)
        line = f"  id {m.marker_id} at ({centre[0]:.1f}, {centre[1]:.1f}) px"
        if m.tvec is not None:
            t = m.tvec * 1000.0
            line += (
                f", t = ({t[0]:.1f}, {t[1]:.1f}, {t[2]:.1f}) mm, "
                f"reprojection {m.reprojection_error_px:.3f} px"
            )
        lines.append(line)
    return "\n".join(lines)


def capture_time_s(path: str, index: int, fps: float | None) -> float:
    """When image `index` was taken: index / fps for a frame sequence, else the file's
    modification time (seconds since the epoch; a camera or a copy with -p keeps it)."""
    if fps is not None:
        return round(index / fps, 6)
    return os.stat(path).st_mtime


def _read_image(path: str) -> Any:
    """BGR image, or None when the file is missing or not an image (OpenCV stays quiet)."""
    from roboeye.errors import UserError
    from roboeye.validation.images import read_image

    try:
        return read_image(path)
    except UserError:
        return None


def run_detect(args: argparse.Namespace) -> int:
    import cv2

    from roboeye.calibration.camera_file import load_camera
    from roboeye.fileio import OutputSet, check_distinct
    from roboeye.vision.detector import MarkerDetector, marker_lengths_from_profiles
    from roboeye.vision.drawing import draw_detections

    camera = load_camera(args.camera) if args.camera else None
    lengths: float | dict[int, float] | None = args.marker_length
    if args.objects:
        lengths = marker_lengths_from_profiles(args.objects)
    detector = MarkerDetector(
        args.dictionary,
        method=args.method,
        camera=camera,
        marker_length_m=lengths,
        refinement=args.opencv_refinement,
        roi_extraction_method=args.extraction,
        roi_refinement_method=args.refinement,
    )
    out_dir = Path(args.draw) if args.draw else None
    if out_dir is not None:
        # One drawing per image file (an image given twice is drawn once); two files whose
        # drawings would be one file, or a drawing over an image, are refused before any work.
        unique: dict[str, str] = {}
        for path in args.images:
            unique.setdefault(os.path.realpath(path), path)
        check_distinct({f"the drawing of {path}": _drawing(out_dir, path)
                        for path in unique.values()}, inputs=args.images)
    drawn_files: set[Path] = set()
    status = 0
    drawings = OutputSet()  # kept only if every image was read: all or nothing
    for index, path in enumerate(args.images):
        image = _read_image(path)
        if image is None:
            print(
                f"roboeye detect: {path}: cannot read image (missing or not an image file)",
                file=sys.stderr,
            )
            status = EXIT_BAD_INPUT
            continue
        if camera is not None and (image.shape[1], image.shape[0]) != (camera.width, camera.height):
            print(
                f"roboeye detect: {path}: image is {image.shape[1]}x{image.shape[0]}, "
                f"the camera file is for {camera.width}x{camera.height}",
                file=sys.stderr,
            )
            status = EXIT_BAD_INPUT
            continue
        detector.reset_stream()  # separate files are not a video stream
        result = detector.detect(image)
        if args.json:
            print(
                json.dumps(
                    {
                        "image": path,
                        "t": capture_time_s(path, index, args.fps),
                        "markers": [_marker_json(m) for m in result.markers],
                        "timing_ms": {k: round(v, 3) for k, v in result.timing_ms.items()},
                    }
                ),
                flush=True,
            )
        else:
            print(_human(path, result), flush=True)
        if out_dir is not None:
            drawn = draw_detections(image, result.markers, camera, detector.length_of)
            _, encoded = cv2.imencode(".png", drawn)
            target = _drawing(out_dir, path)
            if target not in drawn_files:
                drawings.add(target, encoded.tobytes())
                drawn_files.add(target)
    if status == 0:
        drawings.commit()
    else:
        drawings.discard()
        if out_dir is not None:
            print(f"roboeye detect: --draw {out_dir}: nothing written", file=sys.stderr)
    return status


def run_markers_print(args: argparse.Namespace) -> int:
    from roboeye.vision.dictionary import load_dictionary
    from roboeye.vision.markers_print import parse_ids, write_markers

    dictionary = load_dictionary(args.dictionary)
    ids = parse_ids(args.ids, dictionary)
    for path in write_markers(
        dictionary, ids, args.length_mm, args.output, args.margin_mm, args.dpi
    ):
        print(path)
    return 0
