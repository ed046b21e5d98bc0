"""`roboeye render-scenes`: write a seeded data set of rendered marker scenes with ground truth.

The output has the layout of tests/data/rendered-sample: images, `camera.yaml` (ROS
camera_info) and `gt.json` (per image: style, T_cam_world, per marker id, length, corners,
rvec/tvec, position_world, yaw_world). Marker-free distractor scenes have an empty marker list.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

from roboeye.errors import UserError
from roboeye.validation.arguments import float_in, int_in

#: Markers are placed at least 40 px from the border, on a table seen whole.
MIN_IMAGE_SIDE_PX = 120


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "render-scenes", help="render seeded marker scenes with ground truth (gt.json)",
        description=__doc__.splitlines()[0],
    )
    parser.add_argument("out_dir", type=Path, help="output directory (created if missing)")
    parser.add_argument("--count", type=int_in(1, 100_000), default=10,
                        help="number of images (default 10)")
    parser.add_argument("--seed", type=int_in(0, 2**63 - 1), default=0,
                        help="random seed (default 0)")
    parser.add_argument("--camera", type=Path, default=None,
                        help="camera file (default profiles/cameras/sim_webcam_1080p.yaml)")
    parser.add_argument("--dictionary", default="DICT_4X4_50", help="marker dictionary")
    parser.add_argument("--markers", type=int_in(0, 1000), default=8,
                        help="markers per image (default 8)")
    parser.add_argument("--distractor-fraction", type=float_in(0.0, 1.0), default=0.0,
                        help="fraction of marker-free distractor scenes (default 0)")
    parser.add_argument("--max-tilt-deg", type=float_in(0.0, 80.0), default=0.0,
                        help="markers on the table lean up to this angle (default 0: flat)")
    parser.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from roboeye.calibration.camera_file import camera_ros_bytes, load_camera
    from roboeye.fileio import OutputSet
    from roboeye.sim import render, scenes
    from roboeye.vision.dictionary import load_dictionary

    dictionary = load_dictionary(args.dictionary)  # checked even if no scene uses it
    if args.markers > len(dictionary):
        raise UserError(f"--markers {args.markers}: {dictionary.name} has {len(dictionary)}")
    camera = load_camera(args.camera) if args.camera else scenes.default_camera()
    if min(camera.width, camera.height) < MIN_IMAGE_SIDE_PX:
        raise UserError(f"{args.camera}: image {camera.width}x{camera.height} is too small to "
                        f"render a table scene (at least {MIN_IMAGE_SIDE_PX} px a side)")
    rng = np.random.default_rng(args.seed)
    images = []
    # Staged as rendered, renamed into place together at the end (or not at all).
    outputs = OutputSet()
    # A used folder's old images must not survive beside the new gt.json as if they were new.
    outputs.remove(args.out_dir.glob("scene_*.jpg"))
    for index in range(args.count):
        if rng.random() < args.distractor_fraction:
            scene, T_cam_world, truth = scenes.random_distractor_scene(
                rng, args.dictionary, camera=camera)
        else:
            scene, T_cam_world, truth = scenes.random_marker_scene(
                rng, args.dictionary, args.markers, camera=camera,
                max_marker_tilt_deg=args.max_tilt_deg)
        effects = scenes.random_effects(rng)
        # Encode once at the effect's JPEG quality, so the file is exactly the rendered image.
        image = render.render(scene, camera, T_cam_world, replace(effects, jpeg_quality=None),
                              rng).image
        name = f"scene_{index:04d}.jpg"
        ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, effects.jpeg_quality])
        if not ok:
            raise UserError(f"{name}: OpenCV could not encode the image")
        outputs.add(args.out_dir / name, data.tobytes())
        images.append(scenes.ground_truth_image(name, effects, T_cam_world, truth))
        print(f"{name}: {len(truth)} markers")
    outputs.add(args.out_dir / "camera.yaml", camera_ros_bytes(camera))
    gt = {"camera": "camera.yaml", "dictionary": args.dictionary, "images": images}
    outputs.add(args.out_dir / "gt.json", (json.dumps(gt, indent=1) + "\n").encode())
    outputs.commit()
    return 0
