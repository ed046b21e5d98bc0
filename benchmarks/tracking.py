"""Tracking benchmark: Kalman-filtered marker poses against the raw detections (issue #6).

1. Static: a 40 mm DICT_4X4_50 marker 0.7 m from a 1280x720 webcam (f = 900 px, 25 degrees
   off the marker's normal), rendered once by roboeye.sim.render; each frame gets its own
   sensor noise, blur and JPEG (render.apply_effects) and is detected by MarkerDetector
   (method roboeye). Jitter = spread about the mean over the frames after a 1 s warm-up:
   position as sqrt(trace of the covariance), orientation as the RMS angle to the mean
   rotation. The ratios raw / filtered are the figures.
2. Moving at 0.2 m/s (passes of 3 s across the view, each a new track) and 3. flips and
   5 cm outliers in 5 % of frames of a marker moved like an arm moves it (still spells,
   starts and stops, within the view): simulated detections
   (true corners + Gaussian pixel noise, then the same IPPE solve as the OpenCV backend),
   with the corner noise measured on the rendered frames of part 1, and again with 0.3 px
   (about what OpenCV's detector gives on webcam-like frames), at 30 fps with +-20 % jitter
   in the frame interval. Lag = mean along-track error of the filtered position after
   warm-up, in frames of motion. An outlier "passes" when the track accepted the corrupted
   solution as its measurement; the largest deviation from a run without the corruption
   (in steady spells, 0.5 s away from starts and stops) is shown too.

Usage: benchmarks/tracking.py [--quick]   (last line: JSON)
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace

import numpy as np

from roboeye.camera_model import CameraModel
from roboeye.geometry import (
    make_transform,
    matrix_to_rvec,
    project_to_so3,
    rot_x,
    rot_y,
    rotation_angle_between,
    rvec_to_matrix,
)
from roboeye.sim import render as R
from roboeye.sim.marker_detections import simulate_marker_detection
from roboeye.sim.scenes import look_at
from roboeye.tracking.manager import MarkerTracker
from roboeye.tracking.measurement import MarkerNoiseModel
from roboeye.tracking.track import Outcome
from roboeye.vision.detector import MarkerDetector

DICTIONARY = "DICT_4X4_50"
LENGTH_M = 0.04
DISTANCE_M = 0.7
FPS = 30.0
WARMUP_S = 1.0
PASS_S = 3.0
SPEED_M_S = 0.2
CAMERA = CameraModel(1280, 720, [[900, 0, 639.5], [0, 900, 359.5], [0, 0, 1]])
EFFECTS = R.Effects(noise_std=3.0, blur_sigma_px=0.8, jpeg_quality=90)
#: A second, harder run of the simulated parts: OpenCV-detector-like corner noise.
NOISY_SIGMA_PX = 0.3


def _tracker() -> MarkerTracker:
    return MarkerTracker(noise=MarkerNoiseModel(focal_px=900.0), marker_length_m=LENGTH_M)


def position_jitter(positions: np.ndarray) -> float:
    return float(np.sqrt(np.var(positions, axis=0).sum()))


def orientation_jitter(rotations: list[np.ndarray]) -> float:
    mean = project_to_so3(np.sum(rotations, axis=0))
    return float(np.sqrt(np.mean([np.sum(matrix_to_rvec(mean.T @ R_) ** 2) for R_ in rotations])))


def frame_times(rng: np.random.Generator, n: int) -> np.ndarray:
    """Capture times at FPS with +-20 % jitter in each interval (a variable frame rate)."""
    return np.cumsum(rng.uniform(0.8, 1.2, n) / FPS) - 1.0 / FPS


def static_rendered(n_frames: int, rng: np.random.Generator) -> dict[str, float]:
    tilt = np.radians(25.0)
    T_cam_world = look_at([DISTANCE_M * np.sin(tilt), 0.0, DISTANCE_M * np.cos(tilt)], [0, 0, 0])
    scene = R.Scene(planes=[R.marker_plane(DICTIONARY, 7, LENGTH_M, np.eye(4))])
    radiance = R.render(scene, CAMERA, T_cam_world, R.Effects()).image.astype(np.float32) / 255
    detector = MarkerDetector(DICTIONARY, camera=CAMERA, marker_length_m=LENGTH_M)
    tracker = _tracker()
    raw_t, raw_R, filt_t, filt_R, corners = [], [], [], [], []
    times = frame_times(rng, n_frames)
    missed = 0
    for t in times:
        frame = R.apply_effects(radiance, CAMERA, R.Lighting(), EFFECTS, rng)
        markers = detector.detect(frame).markers
        snapshots = tracker.update_detections(float(t), markers)
        if not markers or not snapshots:
            missed += 1
            continue
        if t < WARMUP_S:
            continue
        d = markers[0]
        raw_t.append(d.tvec)
        raw_R.append(rvec_to_matrix(d.rvec))
        corners.append(d.corners_px)
        filt_t.append(snapshots[0].T_frame_object[:3, 3])
        filt_R.append(snapshots[0].T_frame_object[:3, :3])
    corner_sigma = float(np.sqrt(np.mean(np.var(np.array(corners), axis=0))))
    return {
        "frames": n_frames,
        "missed": missed,
        "raw_position_jitter_mm": position_jitter(np.array(raw_t)) * 1e3,
        "filtered_position_jitter_mm": position_jitter(np.array(filt_t)) * 1e3,
        "raw_orientation_jitter_deg": np.degrees(orientation_jitter(raw_R)),
        "filtered_orientation_jitter_deg": np.degrees(orientation_jitter(filt_R)),
        "corner_sigma_px": corner_sigma,
    }


def _marker_pose(x_m: float) -> np.ndarray:
    """T_cam_marker: facing the camera, tilted 25 degrees (its planar flip is distinct)."""
    return make_transform(rot_x(np.pi + 0.44) @ rot_y(0.1), [x_m, 0.02, DISTANCE_M])


def moving(n_passes: int, sigma_px: float, rng: np.random.Generator) -> dict[str, float]:
    """Passes across the view at SPEED_M_S (3 s each, 0.6 m, a fresh track each time, in a
    random direction in the marker's plane); the lag is measured after each pass's warm-up."""
    along = []
    intervals = []
    for _ in range(n_passes):
        tracker = _tracker()
        heading = rng.uniform(0.0, 2.0 * np.pi)
        direction = np.array([np.cos(heading), np.sin(heading), 0.0])
        times = frame_times(rng, int(PASS_S * FPS))
        intervals.append(np.diff(times))
        for t in times:
            offset = direction * SPEED_M_S * (t - PASS_S / 2)
            T_true = _marker_pose(0.0)
            T_true[:3, 3] += offset
            d = simulate_marker_detection(CAMERA, T_true, LENGTH_M, sigma_px, rng, 3)
            snapshot = tracker.update_detections(float(t), [d])[0]
            if t >= WARMUP_S:
                along.append(float((snapshot.T_frame_object[:3, 3] - T_true[:3, 3]) @ direction))
    frame_motion = SPEED_M_S * float(np.mean(np.concatenate(intervals)))
    return {
        "lag_mm": -float(np.mean(along)) * 1e3,
        "lag_frames": -float(np.mean(along)) / frame_motion,
        "frame_motion_mm": frame_motion * 1e3,
        "samples": len(along),
    }


def steady(t_s: float) -> bool:
    """More than 0.5 s from a start or a stop of arm_like_x (when restarts are settled)."""
    phase = t_s % 12.0
    return min(abs(phase - c) for c in (0.0, 4.0, 6.0, 10.0, 12.0)) > 0.5


def arm_like_x(t_s: float) -> float:
    """Marker x (m): 4 s still at -0.2, 2 s moving +0.2 m/s, 4 s still at +0.2, 2 s back."""
    phase = t_s % 12.0
    if phase < 4.0:
        return -0.2
    if phase < 6.0:
        return -0.2 + SPEED_M_S * (phase - 4.0)
    if phase < 10.0:
        return 0.2
    return 0.2 - SPEED_M_S * (phase - 10.0)


def _angle_to(rvec: np.ndarray, R_true: np.ndarray) -> float:
    return rotation_angle_between(rvec_to_matrix(rvec), R_true)


def _corrupt(d, kind: str, R_true: np.ndarray, rng: np.random.Generator):
    """A flip: the wrong planar solution as the primary (the right one as the alternative);
    a jump: the position moved 5 cm in a random direction, no alternative."""
    if kind == "flip":
        r, t, e = d.alternative
        if _angle_to(d.rvec, R_true) > _angle_to(r, R_true):
            return d  # IPPE already put the wrong solution first
        return replace(
            d,
            rvec=r,
            tvec=t,
            reprojection_error_px=e,
            alternative=(d.rvec, d.tvec, d.reprojection_error_px),
        )
    direction = rng.normal(size=3)
    jump = 0.05 * direction / np.linalg.norm(direction)
    return replace(d, tvec=d.tvec + jump, alternative=None)


def _accepted_wrong_solution(d, outcome: Outcome, R_true: np.ndarray) -> bool:
    """Whether the track took the planar solution farther from the truth."""
    if d.alternative is None or outcome not in (Outcome.PRIMARY, Outcome.ALTERNATIVE):
        return False
    primary_wrong = _angle_to(d.rvec, R_true) > _angle_to(d.alternative[0], R_true)
    return primary_wrong == (outcome is Outcome.PRIMARY)


def outliers(n_frames: int, sigma_px: float, rng: np.random.Generator) -> dict[str, float]:
    """A marker moved like an arm moves it (arm_like_x: stops, starts, still and moving
    spells, within the view); 5 % of frames (after warm-up) are flips or 5 cm jumps.

    Passed: an injected frame whose corrupted solution the track accepted. Natural flips
    (IPPE itself ranking the wrong solution first, common at high noise) are counted too.
    """
    tracker, clean = _tracker(), _tracker()
    times = frame_times(rng, n_frames)
    bad = set(
        rng.choice(np.flatnonzero(times >= WARMUP_S), int(0.05 * n_frames), replace=False).tolist()
    )
    passed = flips = jumps = natural = natural_taken = 0
    deviation = []
    for i, t in enumerate(times):
        x = arm_like_x(float(t))
        T_true = _marker_pose(x)
        d = simulate_marker_detection(CAMERA, T_true, LENGTH_M, sigma_px, rng, 3)
        reference = clean.update_detections(float(t), [d])[0]
        kind = None
        if i in bad:
            kind = "flip" if i % 2 and d.alternative is not None else "jump"
            flips, jumps = flips + (kind == "flip"), jumps + (kind == "jump")
            d = _corrupt(d, kind, T_true[:3, :3], rng)
        elif d.alternative is not None and _angle_to(d.rvec, T_true[:3, :3]) > _angle_to(
            d.alternative[0], T_true[:3, :3]
        ):
            natural += 1
        snapshot = tracker.update_detections(float(t), [d])[0]
        wrong = _accepted_wrong_solution(d, snapshot.outcome, T_true[:3, :3])
        if (kind == "jump" and snapshot.outcome is Outcome.PRIMARY) or (kind == "flip" and wrong):
            passed += 1
        elif kind is None and wrong:
            natural_taken += 1
        if steady(float(t)):
            deviation.append(
                np.linalg.norm(snapshot.T_frame_object[:3, 3] - reference.T_frame_object[:3, 3])
            )
    return {
        "injected": len(bad),
        "flips": flips,
        "jumps": jumps,
        "passed": passed,
        "natural_flips": natural,
        "natural_flips_taken": natural_taken,
        "max_deviation_from_clean_mm": float(np.max(deviation)) * 1e3,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer frames (< 1 minute)")
    args = parser.parse_args()
    rng = np.random.default_rng(2026)
    start = time.perf_counter()
    static = static_rendered(300, rng)
    sigma = static["corner_sigma_px"]
    passes, n = (10, 600) if args.quick else (40, 2400)
    move = moving(passes, sigma, rng)
    out = outliers(n, sigma, rng)
    move_noisy = moving(passes, NOISY_SIGMA_PX, rng)
    out_noisy = outliers(n, NOISY_SIGMA_PX, rng)
    position_ratio = static["raw_position_jitter_mm"] / static["filtered_position_jitter_mm"]
    orientation_ratio = (
        static["raw_orientation_jitter_deg"] / static["filtered_orientation_jitter_deg"]
    )
    print("static rendered marker, 0.7 m, 300 frames (MarkerDetector on rendered frames)")
    print(f"  {'':24} {'raw':>10} {'filtered':>10} {'ratio':>7}")
    print(
        f"  {'position jitter (mm)':24} {static['raw_position_jitter_mm']:10.4f} "
        f"{static['filtered_position_jitter_mm']:10.4f} {position_ratio:7.2f}"
    )
    print(
        f"  {'orientation jitter (deg)':24} {static['raw_orientation_jitter_deg']:10.4f} "
        f"{static['filtered_orientation_jitter_deg']:10.4f} {orientation_ratio:7.2f}"
    )
    print(
        f"  corner noise of the rendered detections {sigma:.4f} px; frames without a "
        f"detection: {static['missed']}"
    )
    for label, m, o, sig in (
        ("measured", move, out, sigma),
        ("webcam-like", move_noisy, out_noisy, NOISY_SIGMA_PX),
    ):
        print(f"simulated detections, corner noise {sig:.4f} px ({label}):")
        print(
            f"  moving 0.2 m/s, {passes} passes of {PASS_S:g} s: lag {m['lag_mm']:+.3f} mm = "
            f"{m['lag_frames']:+.3f} frames (one frame = {m['frame_motion_mm']:.2f} mm)"
        )
        print(
            f"  {n} frames with {o['injected']} corrupted ({o['flips']} flips, "
            f"{o['jumps']} 5 cm jumps): {o['passed']} passed; natural flips by IPPE "
            f"{o['natural_flips']}, taken {o['natural_flips_taken']}; max deviation from the "
            f"clean run (steady spells) {o['max_deviation_from_clean_mm']:.3f} mm"
        )
    print(f"time {time.perf_counter() - start:.1f} s")
    print(
        json.dumps(
            {
                "position_jitter_ratio": round(position_ratio, 3),
                "orientation_jitter_ratio": round(orientation_ratio, 3),
                "lag_frames": round(abs(move["lag_frames"]), 4),
                "outliers_passed": out["passed"],
                "outliers_injected": out["injected"],
                "max_deviation_mm": round(out["max_deviation_from_clean_mm"], 4),
                "raw_position_jitter_mm": round(static["raw_position_jitter_mm"], 5),
                "raw_orientation_jitter_deg": round(static["raw_orientation_jitter_deg"], 5),
                "corner_sigma_px": round(static["corner_sigma_px"], 4),
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
