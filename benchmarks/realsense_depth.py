"""RealSense depth benchmark: what depth adds, measured against the renderer's truth.

The simulated RealSense (roboeye.sim.render.realsense_recording) records rendered colour and
the depth of a D435-like depth camera 15 mm beside it (other intrinsics; Gaussian depth noise,
1 mm units) with pyrealsense2's software device; the daemon's RealSenseSource plays it back
(rs.pipeline, filters, alignment), as it reads a device.

- markers: DICT_4X4_50 markers on tilted planes (0-29 degrees) at random places and yaws
  under a 640x360 camera 0.7 m above the table; pose error (position, angle) of PnP on the
  detected corners and of the depth-refined pose (roboeye.vision.marker_depth), for a 36 mm
  marker (about 23 px a side) and a 28 mm one (about 18 px). Depth noise 1.5 mm.
- stacks: three stacks (1, 2, 3 blocks) through the source, per filter setting: blocks found
  of the 5 whose tops are visible, stack levels right, top height error. Depth noise 1 mm.
- cost: the filters and the alignment of one frameset at 640x360, per filter setting (the
  source drops the frames that come while it is busy: a slow setting delivers fewer).

Usage: benchmarks/realsense_depth.py [--quick]   (last line: JSON)
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from roboeye.camera_model import CameraModel
from roboeye.daemon.config import CameraConfig
from roboeye.daemon.source_realsense import RealSenseSource
from roboeye.errors import SourceLost
from roboeye.geometry import make_transform, rot_x, rot_z
from roboeye.sim.render.realsense_recording import RecordedPair, record
from roboeye.sim.render.renderer import Effects, Scene, render
from roboeye.sim.render.targets import marker_plane
from roboeye.sim.world.block_scenes import THREE_STACKS, overhead_camera, stack_prisms
from roboeye.vision.blocks import BlockDetector
from roboeye.vision.blocks_profile import load_colour_profile
from roboeye.vision.detector import MarkerDetector
from roboeye.vision.marker_depth import mean_side_px, refine_with_depth

WIDTH, HEIGHT = 640, 360
CAMERA, T_CAM_WORLD = overhead_camera(width=WIDTH, height=HEIGHT, focal_px=450.0)
DEPTH_CAMERA = CameraModel(WIDTH, HEIGHT, [[430.0, 0, 324.0], [0, 430.0, 177.0], [0, 0, 1]])
T_COLOUR_DEPTH = make_transform(np.eye(3), [-0.015, 0.0, 0.0])


def angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1))))


def markers(length_m: float, n: int, rng: np.random.Generator) -> dict:
    detector = MarkerDetector("DICT_4X4_50", camera=CAMERA, marker_length_m=length_m)
    errors: dict[str, list[float]] = {k: [] for k in ("pnp_mm", "depth_mm", "pnp_deg",
                                                      "depth_deg", "side_px")}
    missed = 0
    for k in range(n):
        T_world_marker = make_transform(
            rot_z(rng.uniform(-np.pi, np.pi)) @ rot_x(rng.uniform(0, 0.5)),
            [rng.uniform(-0.12, 0.12), rng.uniform(-0.06, 0.06), 0.03])
        scene = Scene(planes=[marker_plane("DICT_4X4_50", k % 50, length_m, T_world_marker)])
        frame = render(scene, CAMERA, T_CAM_WORLD, Effects(noise_std=2.0, blur_sigma_px=0.6),
                       supersample=2)
        depth = np.round((frame.depth_m + rng.normal(0, 0.0015, frame.depth_m.shape)) / 1e-3
                         ) * 1e-3
        found = detector.detect(frame.image).markers
        if len(found) != 1:
            missed += 1
            continue
        (refined,) = refine_with_depth(CAMERA, found, {k % 50: length_m}, depth)
        T_true = T_CAM_WORLD @ T_world_marker
        errors["side_px"].append(mean_side_px(found[0].corners_px))
        for name, pose in (("pnp", found[0]), ("depth", refined)):
            errors[f"{name}_mm"].append(1000 * np.linalg.norm(pose.tvec - T_true[:3, 3]))
            errors[f"{name}_deg"].append(angle_deg(cv2.Rodrigues(pose.rvec)[0],
                                                   T_true[:3, :3]))
    row = {"length_mm": 1000 * length_m, "side_px": round(float(np.median(errors["side_px"])), 1),
           "markers": n, "missed": missed}
    for key in ("pnp_mm", "depth_mm", "pnp_deg", "depth_deg"):
        row[f"{key}_median"] = round(float(np.median(errors[key])), 3)
        row[f"{key}_max"] = round(float(np.max(errors[key])), 3)
    return row


def read_all(config: CameraConfig) -> tuple[list, float]:
    """(every frame the source delivers from the recording, ms to filter and align one:
    timed on a second playback, so the timing drops none of the first one's frames)."""
    async def frames_of() -> list:
        source = RealSenseSource(config, CAMERA)
        await source.open()
        frames = []
        try:
            while True:
                try:
                    frames.append(await source.read())
                except SourceLost:
                    return frames
        finally:
            await source.close()

    async def processing_ms() -> float:
        source = RealSenseSource(config, CAMERA)
        await source.open()
        try:
            frameset = source._pipeline.wait_for_frames()  # the benchmark times its insides
            start = time.perf_counter()
            for _ in range(5):
                processed = frameset
                for block in source._filters:
                    processed = block.process(processed).as_frameset()
                source._align.process(processed)
            return (time.perf_counter() - start) * 200.0
        finally:
            await source.close()

    return asyncio.run(frames_of()), asyncio.run(processing_ms())


def stack_recording(folder: Path, n_frames: int, rng: np.random.Generator) -> tuple[Path, dict]:
    prisms, truth = stack_prisms(THREE_STACKS)
    scene = Scene(prisms=prisms)
    image = render(scene, CAMERA, T_CAM_WORLD, Effects(noise_std=1.0), supersample=2).image
    T_depth_world = np.linalg.inv(T_COLOUR_DEPTH) @ T_CAM_WORLD
    depth = render(scene, DEPTH_CAMERA, T_depth_world, Effects(), supersample=1).depth_m
    pairs = [RecordedPair(image, depth + rng.normal(0, 0.001, depth.shape), 1000.0 + 33.3 * k)
             for k in range(n_frames)]
    path = folder / "stacks.db3"
    record(path, CAMERA, DEPTH_CAMERA, pairs, depth_unit_m=1e-3, T_colour_depth=T_COLOUR_DEPTH)
    return path, truth


def stacks(path: Path, truth: dict) -> list[dict]:
    detector = BlockDetector(load_colour_profile("default"), CAMERA, T_CAM_WORLD)
    rows = []
    for spatial, temporal in ((False, False), (False, True), (True, False), (True, True)):
        config = CameraConfig("realsense", width=WIDTH, height=HEIGHT, depth_width=WIDTH,
                              depth_height=HEIGHT, path=path, spatial_filter=spatial,
                              temporal_filter=temporal)
        frames, spent = read_all(config)
        result = detector.detect(frames[-1].image_bgr, frames[-1].depth_m)
        found = [b for b in result.blocks if b.colour in truth]
        rows.append({
            "spatial": spatial, "temporal": temporal, "found_of_5": len(found),
            "levels_right": sum(b.stack_level == truth[b.colour][0] for b in found),
            "top_error_mm_max": round(max(abs(b.height_m - truth[b.colour][1]) * 1000
                                          for b in found), 2),
            "process_ms": round(spent, 2), "frames": len(frames)})
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer markers and frames")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(7)
    n = 6 if args.quick else 30
    marker_rows = [markers(length, n, rng) for length in (0.036, 0.028)]
    for row in marker_rows:
        print(f"marker {row['length_mm']:.0f} mm ({row['side_px']} px): position "
              f"PnP {row['pnp_mm_median']} / {row['pnp_mm_max']} mm, depth "
              f"{row['depth_mm_median']} / {row['depth_mm_max']} mm (median / max); angle "
              f"PnP {row['pnp_deg_median']} / {row['pnp_deg_max']} deg, depth "
              f"{row['depth_deg_median']} / {row['depth_deg_max']} deg; missed {row['missed']}")
    with tempfile.TemporaryDirectory() as folder:
        path, truth = stack_recording(Path(folder), 4 if args.quick else 10, rng)
        stack_rows = stacks(path, truth)
    for row in stack_rows:
        print(f"stacks spatial={row['spatial']!s:5} temporal={row['temporal']!s:5}: found "
              f"{row['found_of_5']}/5, levels right {row['levels_right']}, top error max "
              f"{row['top_error_mm_max']} mm; filters + align {row['process_ms']} ms a frame "
              f"({row['frames']} frames delivered)")
    print(json.dumps({"markers": marker_rows, "stacks": stack_rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
