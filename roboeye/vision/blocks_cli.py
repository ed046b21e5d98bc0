"""`roboeye blocks tune IMAGE` (propose colour ranges) and `roboeye blocks detect IMAGE...`."""

from __future__ import annotations

import argparse
import io
import json
import sys
from pathlib import Path
from typing import Any

from roboeye.errors import UserError
from roboeye.validation.arguments import int_in

#: More hue clusters than this cannot be told apart in OpenCV's 180 hue steps.
MAX_CLUSTERS = 24
MAX_DEPTH_BYTES = 512 * 1024 * 1024
#: Largest depth a depth image may hold: a 16-bit PNG of millimetres reaches 65.535 m, far
#: beyond what a table-top depth camera measures.
MAX_DEPTH_M = 65.535


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("blocks", help="colour blocks: tune colour ranges, detect")
    commands = parser.add_subparsers(dest="blocks_command", metavar="COMMAND")
    commands.required = True

    tune = commands.add_parser(
        "tune", help="propose HSV ranges from a region (--roi) or by clustering, and save them"
    )
    tune.add_argument("image", help="a frame of the blocks on the table")
    tune.add_argument(
        "--profile",
        default="default",
        help="colour profile to start from: a name in profiles/colours or a path",
    )
    tune.add_argument("--out", help="where to write the profile (default: over --profile, "
                                    "unless that is a shipped profile)")
    tune.add_argument("--roi", help="x,y,w,h of a region of one colour (pixels)")
    tune.add_argument("--name", type=_colour_name,
                      help="the colour name of the --roi region: a letter, then up to 31 "
                           "letters, digits, '_' or '-'")
    tune.add_argument(
        "--clusters",
        type=int_in(1, MAX_CLUSTERS),
        default=6,
        help="without --roi: the number of block colours to find (default 6)",
    )
    tune.set_defaults(handler=run_tune)

    detect = commands.add_parser("detect", help="detect colour blocks in images")
    detect.add_argument("images", nargs="+", metavar="IMAGE", help="frames to search")
    detect.add_argument(
        "--calibration", required=True, help="calibration directory (camera.yaml + extrinsics.yaml)"
    )
    detect.add_argument("--profile", default="default", help="colour profile name or path")
    detect.add_argument(
        "--depth",
        nargs="*",
        default=None,
        help="depth images, one per IMAGE (.npy metres or 16-bit .png mm; 0 = no reading)",
    )
    detect.add_argument("--json", action="store_true", help="one JSON line per image")
    detect.set_defaults(handler=run_detect)


def _colour_name(text: str) -> str:
    """A colour name that is a TOML bare key, so the profile written reads back as itself."""
    from roboeye.vision.blocks_profile import COLOUR_NAME

    if not COLOUR_NAME.fullmatch(text):
        raise argparse.ArgumentTypeError(
            f"{text[:40]!r}: expected a letter, then up to 31 letters, digits, '_' or '-'")
    return text


def _read_image(path: str) -> Any:
    from roboeye.validation.images import read_image

    return read_image(path)


def _parse_roi(text: str) -> tuple[int, int, int, int]:
    try:
        x, y, w, h = (int(v) for v in text.split(","))
    except ValueError:
        raise UserError(f"--roi {text!r}: expected four integers x,y,w,h") from None
    return x, y, w, h


def run_tune(args: argparse.Namespace) -> int:
    from roboeye.fileio import check_distinct
    from roboeye.profiles import refuse_shipped_target
    from roboeye.vision.blocks_profile import (
        load_colour_profile,
        resolve_colour_profile_path,
        save_colour_profile,
    )
    from roboeye.vision.blocks_tune import tune_by_clustering, tune_from_roi

    out = Path(args.out) if args.out else resolve_colour_profile_path(args.profile)
    check_distinct({"the profile (--out)": out}, inputs=[args.image])
    profile = load_colour_profile(args.profile)
    image = _read_image(args.image)
    if args.roi:
        if not args.name:
            raise UserError("--roi needs --name (the colour of the region)")
        tuned = tune_from_roi(image, profile, args.name, _parse_roi(args.roi))
        how = f"region {args.roi} of {args.image} as {args.name!r}"
    else:
        if args.name:
            raise UserError("--name only goes with --roi")
        tuned = tune_by_clustering(image, profile, args.clusters)
        how = f"{args.clusters} hue clusters of {args.image}"
    refuse_shipped_target(out, "name your own file with --out FILE.toml")
    save_colour_profile(out, tuned, comment=f"Proposed by roboeye blocks tune from {how}.")
    for colour in tuned.colours:
        print(
            f"{colour.name:>8}: h {colour.h[0]:3d}-{colour.h[1]:3d}  s {colour.s[0]:3d}-255"
            f"  v {colour.v[0]:3d}-255"
        )
    print(f"wrote {out}")
    return 0


def _read_depth(path: str) -> Any:
    """A depth image in metres with NaN where it has no reading (0 in the file). A .npy of
    metres holds 0 for no reading, like the PNG of millimetres; NaN, infinite, negative or
    larger than MAX_DEPTH_M depths are no depths a camera gives, and refused."""
    import cv2
    import numpy as np

    from roboeye.validation.documents import read_bytes
    from roboeye.validation.images import read_image

    if path.endswith(".npy"):
        data = read_bytes(path, ".npy depth image", max_bytes=MAX_DEPTH_BYTES)
        try:
            depth = np.load(io.BytesIO(data), allow_pickle=False)
        except (OSError, ValueError, TypeError, EOFError) as error:
            raise UserError(f"{path}: not a readable .npy depth image ({error})") from None
        if not isinstance(depth, np.ndarray) or depth.dtype.kind not in "iuf" or depth.ndim != 2:
            raise UserError(f"{path}: expected a 2-D array of real depths in metres, got "
                            f"{getattr(depth, 'dtype', type(depth).__name__)} of shape "
                            f"{getattr(depth, 'shape', '?')}")
        metres = depth.astype(float)
        _check_depths(path, metres)
    else:
        depth = read_image(path, cv2.IMREAD_UNCHANGED)
        if depth.dtype != np.uint16 or depth.ndim != 2:
            raise UserError(f"{path}: expected a 16-bit single-channel PNG of millimetres")
        metres = depth.astype(float) / 1000.0
    metres[metres == 0] = np.nan
    return metres


def _check_depths(path: str, metres: Any) -> None:
    import numpy as np

    for bad, what in ((np.isnan(metres), "NaN"), (np.isinf(metres), "infinite"),
                      (metres < 0, "negative"), (metres > MAX_DEPTH_M, f"beyond {MAX_DEPTH_M} m")):
        if bad.any():
            row, column = (int(i) for i in np.argwhere(bad)[0])
            raise UserError(
                f"{path}: {int(bad.sum())} depths are {what} (the first at row {row}, column "
                f"{column}, {metres[row, column]:g}): expected metres in 0..{MAX_DEPTH_M}, "
                "0 where there is no reading")


def _block_json(block: Any) -> dict[str, Any]:
    import numpy as np

    return {
        "colour": block.colour,
        "shape": block.shape,
        "size": block.size,
        "centroid_world_mm": [round(float(v) * 1000.0, 2) for v in block.centroid_world],
        "yaw_deg": round(float(np.degrees(block.yaw_rad)), 2),
        "area_mm2": round(block.area_m2 * 1e6, 1),
        "stack_level": block.stack_level,
    }


def run_detect(args: argparse.Namespace) -> int:
    from roboeye.calibration.calibration_dir import load_calibration_dir
    from roboeye.vision.blocks import BlockDetector
    from roboeye.vision.blocks_profile import load_colour_profile

    calibration = load_calibration_dir(args.calibration)
    if calibration.extrinsics is None:
        raise UserError(f"{args.calibration}: no extrinsics.yaml (blocks need T_cam_world)")
    if args.depth is not None and len(args.depth) != len(args.images):
        raise UserError(f"--depth: {len(args.depth)} files for {len(args.images)} images")
    detector = BlockDetector(
        load_colour_profile(args.profile), calibration.camera, calibration.extrinsics.T_cam_world
    )
    failed = 0
    for i, path in enumerate(args.images):
        try:
            image = _read_image(path)
            depth = None if args.depth is None else _read_depth(args.depth[i])
        except UserError as error:
            print(f"roboeye blocks detect: {error}", file=sys.stderr)
            failed += 1
            continue
        result = detector.detect(image, depth)
        if result.problem:
            print(f"roboeye blocks detect: {path}: {result.problem}", file=sys.stderr)
            failed += 1
            continue
        if args.json:
            print(
                json.dumps(
                    {
                        "image": path,
                        "blocks": [_block_json(b) for b in result.blocks],
                        "timing_ms": {k: round(v, 2) for k, v in result.timing_ms.items()},
                    }
                )
            )
        else:
            print(f"{path}: {len(result.blocks)} blocks")
            for b in result.blocks:
                x, y, z = (1000.0 * b.centroid_world).tolist()
                print(
                    f"  {b.colour:>7} {b.size:>5} {b.shape:<8} at ({x:7.1f}, {y:7.1f}, "
                    f"{z:5.1f}) mm  level {b.stack_level}"
                )
    return 2 if failed else 0
