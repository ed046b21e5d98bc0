"""Tracking benchmark: Kalman-filtered marker poses against the raw detections (issues #6, #9).

Every part runs three times: with the noise the detections state (their reprojection error)
as it is, 5x too small and 5x too large (each detection's reprojection errors multiplied by
0.2 or 5 before the tracker sees them). The streams never come from the filter's model:
1. Static: a 40 mm DICT_4X4_50 marker 0.7 m from a 1280x720 webcam (f = 900 px, 25 degrees
   off the marker's normal), rendered once by roboeye.sim.render; each frame gets its own
   sensor noise, blur and JPEG (render.apply_effects) and is detected by MarkerDetector
   (method roboeye). Jitter = spread about the mean over the frames after a 1 s warm-up:
   position as sqrt(trace of the covariance), orientation as the RMS angle to the mean
   rotation. The ratios raw / filtered are the figures.
2. Moving at 0.2 m/s (passes of 3 s across the view, each a new track) and 3. a marker moved
   like an arm moves it (still spells, starts and stops, within the view), with flips and
   5 cm jumps in 5 % of frames: simulated detections (ground-truth corners + Gaussian pixel
   noise drawn here, then the same IPPE solve as the OpenCV backend), with the corner noise
   measured on the rendered frames of part 1, and again with 0.3 px (about what OpenCV's
   detector gives on webcam-like frames), at 30 fps with +-20 % jitter in the frame interval.
   Lag = mean along-track error of the filtered position after warm-up, in frames of motion.
   Catch-up at a start or a stop: the number of frames after it in which the track is off
   by more than half a frame of motion along the track (mean over the events). Still-spell
   error: RMS distance to the truth 0.5 s or more from a start or stop, raw / filtered. An
   outlier "passes" when the track accepted the corrupted solution as its measurement; the
   largest deviation from a run without the corruption (in steady spells) is shown too.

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
from roboeye.progress import progress
from roboeye.sim import render as R
from roboeye.sim.marker_detections import simulate_marker_detection
from roboeye.sim.scenes import look_at
from roboeye.tracking.manager import MarkerTracker
from roboeye.tracking.measurement import MarkerNoiseModel
from roboeye.tracking.track import Outcome
from roboeye.vision.detector import MarkerDetection, MarkerDetector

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
    """The tracker as `roboeye track` builds it, but with its floor on the stated corner noise
    below every statement here, so x0.2 reaches it as 5 times too small."""
    noise = MarkerNoiseModel(focal_px=900.0, min_sigma_px=1e-3)
    return MarkerTracker(noise=noise, marker_length_m=LENGTH_M)


def stated(d: MarkerDetection, factor: float) -> MarkerDetection:
    """The detection with its stated noise (reprojection errors) multiplied by `factor`."""
    alternative = None
    if d.alternative is not None:
        r, t, e = d.alternative
        alternative = (r, t, e * factor)
    error = None if d.reprojection_error_px is None else d.reprojection_error_px * factor
    return replace(d, reprojection_error_px=error, alternative=alternative)


def position_jitter(positions: np.ndarray) -> float:
    return float(np.sqrt(np.var(positions, axis=0).sum()))


def orientation_jitter(rotations: list[np.ndarray]) -> float:
    mean = project_to_so3(np.sum(rotations, axis=0))
    return float(np.sqrt(np.mean([np.sum(matrix_to_rvec(mean.T @ R_) ** 2) for R_ in rotations])))


def frame_times(rng: np.random.Generator, n: int) -> np.ndarray:
    """Capture times at FPS with +-20 % jitter in each interval (a variable frame rate)."""
    return np.cumsum(rng.uniform(0.8, 1.2, n) / FPS) - 1.0 / FPS


def rendered_detections(
    n_frames: int, rng: np.random.Generator
) -> list[tuple[float, list[MarkerDetection]]]:
    """(capture time, detections) of the static rendered marker, one entry per frame."""
    tilt = np.radians(25.0)
    T_cam_world = look_at([DISTANCE_M * np.sin(tilt), 0.0, DISTANCE_M * np.cos(tilt)], [0, 0, 0])
    scene = R.Scene(planes=[R.marker_plane(DICTIONARY, 7, LENGTH_M, np.eye(4))])
    radiance = R.render(scene, CAMERA, T_cam_world, R.Effects()).image.astype(np.float32) / 255
    detector = MarkerDetector(DICTIONARY, camera=CAMERA, marker_length_m=LENGTH_M)
    frames = []
    for t in frame_times(rng, n_frames):
        frame = R.apply_effects(radiance, CAMERA, R.Lighting(), EFFECTS, rng)
        frames.append((float(t), detector.detect(frame).markers))
    return frames


def static_rendered(
    frames: list[tuple[float, list[MarkerDetection]]], factor: float
) -> dict[str, float]:
    tracker = _tracker()
    raw_t, raw_R, filt_t, filt_R, corners, stated_sigma = [], [], [], [], [], []
    missed = 0
    for t, markers in frames:
        markers = [stated(d, factor) for d in markers]
        snapshots = tracker.update_detections(t, markers)
        if not markers or not snapshots:
            missed += 1
            continue
        if t < WARMUP_S:
            continue
        d = markers[0]
        raw_t.append(d.tvec)
        raw_R.append(rvec_to_matrix(d.rvec))
        corners.append(d.corners_px)
        stated_sigma.append(tracker.noise.corner_sigma_px(d.reprojection_error_px))
        filt_t.append(snapshots[0].T_frame_object[:3, 3])
        filt_R.append(snapshots[0].T_frame_object[:3, :3])
    corner_sigma = float(np.sqrt(np.mean(np.var(np.array(corners), axis=0))))
    return {
        "frames": len(frames),
        "missed": missed,
        "raw_position_jitter_mm": position_jitter(np.array(raw_t)) * 1e3,
        "filtered_position_jitter_mm": position_jitter(np.array(filt_t)) * 1e3,
        "raw_orientation_jitter_deg": np.degrees(orientation_jitter(raw_R)),
        "filtered_orientation_jitter_deg": np.degrees(orientation_jitter(filt_R)),
        "corner_sigma_px": corner_sigma,
        "stated_sigma_px": float(np.median(stated_sigma)),
        "noise_scale": snapshots[0].noise_scale,
        "nis_mean": snapshots[0].nis_mean,
    }


def _marker_pose(x_m: float) -> np.ndarray:
    """T_cam_marker: facing the camera, tilted 25 degrees (its planar flip is distinct)."""
    return make_transform(rot_x(np.pi + 0.44) @ rot_y(0.1), [x_m, 0.02, DISTANCE_M])


def moving(
    n_passes: int, sigma_px: float, factor: float, rng: np.random.Generator
) -> dict[str, float]:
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
            snapshot = tracker.update_detections(float(t), [stated(d, factor)])[0]
            if t >= WARMUP_S:
                along.append(float((snapshot.T_frame_object[:3, 3] - T_true[:3, 3]) @ direction))
    frame_motion = SPEED_M_S * float(np.mean(np.concatenate(intervals)))
    return {
        "lag_mm": -float(np.mean(along)) * 1e3,
        "lag_frames": -float(np.mean(along)) / frame_motion,
        "frame_motion_mm": frame_motion * 1e3,
        "samples": len(along),
    }


#: arm_like_x's starts and stops in its 12 s cycle (phase, kind); it moves along camera x.
EVENTS = ((0.0, "stop"), (4.0, "start"), (6.0, "stop"), (10.0, "start"))
#: How long after a start or stop the catch-up is followed.
CATCH_UP_S = 0.5


def steady(t_s: float) -> bool:
    """More than 0.5 s from a start or a stop of arm_like_x (when restarts are settled)."""
    phase = t_s % 12.0
    return min(abs(phase - c) for c in (0.0, 4.0, 6.0, 10.0, 12.0)) > CATCH_UP_S


def last_event(t_s: float) -> tuple[float, str]:
    """(time, kind) of the latest start or stop of arm_like_x at or before t_s."""
    cycle = float(np.floor(t_s / 12.0)) * 12.0
    phase, kind = max(e for e in EVENTS if cycle + e[0] <= t_s)
    return cycle + phase, kind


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


def catch_up_frames(errors: dict[int, list[float]]) -> int:
    """Frames after an event whose mean along-track error exceeds half a frame of motion."""
    return sum(1 for k in errors if np.mean(errors[k]) > 0.5)


def outliers(
    n_frames: int, sigma_px: float, factor: float, rng: np.random.Generator
) -> dict[str, float]:
    """A marker moved like an arm moves it (arm_like_x: stops, starts, still and moving
    spells, within the view); 5 % of frames (after warm-up) are flips or 5 cm jumps.

    Passed: an injected frame whose corrupted solution the track accepted. Natural flips
    (IPPE itself ranking the wrong solution first, common at high noise) are counted too.
    The catch-up at starts and stops and the still-spell errors are those of the run
    without corruption.
    """
    tracker, clean = _tracker(), _tracker()
    times = frame_times(rng, n_frames)
    frame_motion = SPEED_M_S * float(np.mean(np.diff(times)))
    bad = set(
        rng.choice(np.flatnonzero(times >= WARMUP_S), int(0.05 * n_frames), replace=False).tolist()
    )
    passed = flips = jumps = natural = natural_taken = 0
    deviation = []
    still_raw, still_filtered, still_raw_angle, still_filtered_angle = [], [], [], []
    catch_up: dict[str, dict[int, list[float]]] = {"start": {}, "stop": {}}
    catch_up_raw: dict[str, dict[int, list[float]]] = {"start": {}, "stop": {}}
    frames_since: dict[float, int] = {}
    for i, t in enumerate(times):
        x = arm_like_x(float(t))
        T_true = _marker_pose(x)
        d = stated(simulate_marker_detection(CAMERA, T_true, LENGTH_M, sigma_px, rng, 3), factor)
        reference = clean.update_detections(float(t), [d])[0]
        event_t, event = last_event(float(t))
        if event_t >= WARMUP_S and t - event_t < CATCH_UP_S:
            k = frames_since[event_t] = frames_since.get(event_t, -1) + 1
            for table, p in ((catch_up, reference.T_frame_object[:3, 3]), (catch_up_raw, d.tvec)):
                lag = abs(p[0] - T_true[0, 3]) / frame_motion
                table[event].setdefault(k, []).append(lag)
        if t >= WARMUP_S and steady(float(t)):
            still_raw.append(np.linalg.norm(d.tvec - T_true[:3, 3]))
            still_filtered.append(np.linalg.norm(reference.T_frame_object[:3, 3] - T_true[:3, 3]))
            still_raw_angle.append(_angle_to(d.rvec, T_true[:3, :3]))
            still_filtered_angle.append(
                rotation_angle_between(reference.T_frame_object[:3, :3], T_true[:3, :3])
            )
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

    def rms(values: list[float]) -> float:
        return float(np.sqrt(np.mean(np.square(values))))

    return {
        "injected": len(bad),
        "flips": flips,
        "jumps": jumps,
        "passed": passed,
        "natural_flips": natural,
        "natural_flips_taken": natural_taken,
        "max_deviation_from_clean_mm": float(np.max(deviation)) * 1e3,
        "start_catch_up_frames": catch_up_frames(catch_up["start"]),
        "stop_catch_up_frames": catch_up_frames(catch_up["stop"]),
        "raw_start_catch_up_frames": catch_up_frames(catch_up_raw["start"]),
        "raw_stop_catch_up_frames": catch_up_frames(catch_up_raw["stop"]),
        "events": len(frames_since),
        "still_position_error_ratio": rms(still_raw) / rms(still_filtered),
        "still_orientation_error_ratio": rms(still_raw_angle) / rms(still_filtered_angle),
        "noise_scale": tuple(round(v, 3) for v in reference.noise_scale),
    }


FACTORS = (1.0, 0.2, 5.0)


def _report(
    factor: float, static: dict, parts: list[tuple[float, dict, dict]], passes: int, n: int
) -> None:
    position_ratio = static["raw_position_jitter_mm"] / static["filtered_position_jitter_mm"]
    orientation_ratio = (
        static["raw_orientation_jitter_deg"] / static["filtered_orientation_jitter_deg"]
    )
    print(f"== stated noise x{factor:g} of what the detections report ==")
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
        f"  corner noise {static['corner_sigma_px']:.4f} px, stated {static['stated_sigma_px']:.4f}"
        f" px; learnt noise scale (position, rotation) {static['noise_scale'][0]:.3f}, "
        f"{static['noise_scale'][1]:.3f}; NIS mean {static['nis_mean']:.2f} (expected 6); "
        f"frames without a detection: {static['missed']}"
    )
    for sig, m, o in parts:
        print(f"simulated detections, corner noise {sig:.4f} px:")
        print(
            f"  moving 0.2 m/s, {passes} passes of {PASS_S:g} s: lag {m['lag_mm']:+.3f} mm = "
            f"{m['lag_frames']:+.3f} frames (one frame = {m['frame_motion_mm']:.2f} mm)"
        )
        print(
            f"  arm-like: catch-up frames at {o['events']} starts/stops: start "
            f"{o['start_catch_up_frames']}, stop {o['stop_catch_up_frames']} (raw "
            f"{o['raw_start_catch_up_frames']}, {o['raw_stop_catch_up_frames']}); still-spell "
            f"error raw/filtered: position {o['still_position_error_ratio']:.2f}, orientation "
            f"{o['still_orientation_error_ratio']:.2f}; noise scale {o['noise_scale']}"
        )
        print(
            f"  {n} frames with {o['injected']} corrupted ({o['flips']} flips, "
            f"{o['jumps']} 5 cm jumps): {o['passed']} passed; natural flips by IPPE "
            f"{o['natural_flips']}, taken {o['natural_flips_taken']}; max deviation from the "
            f"clean run (steady spells) {o['max_deviation_from_clean_mm']:.3f} mm"
        )


def _figures(static: dict, parts: list[tuple[float, dict, dict]]) -> dict[str, float]:
    """The JSON figures of one statement factor (worst case over the simulated noises)."""
    return {
        "position_jitter_ratio": round(
            static["raw_position_jitter_mm"] / static["filtered_position_jitter_mm"], 3
        ),
        "orientation_jitter_ratio": round(
            static["raw_orientation_jitter_deg"] / static["filtered_orientation_jitter_deg"], 3
        ),
        "lag_frames": round(max(abs(m["lag_frames"]) for _, m, _ in parts), 4),
        "start_catch_up_frames": max(o["start_catch_up_frames"] for *_, o in parts),
        "stop_catch_up_frames": max(o["stop_catch_up_frames"] for *_, o in parts),
        "still_position_error_ratio": round(
            min(o["still_position_error_ratio"] for *_, o in parts), 3
        ),
        "still_orientation_error_ratio": round(
            min(o["still_orientation_error_ratio"] for *_, o in parts), 3
        ),
        "outliers_passed": sum(o["passed"] for *_, o in parts),
        "outliers_injected": sum(o["injected"] for *_, o in parts),
        "natural_flips_taken": sum(o["natural_flips_taken"] for *_, o in parts),
        "max_deviation_mm": round(max(o["max_deviation_from_clean_mm"] for *_, o in parts), 4),
        "nis_mean_static": round(static["nis_mean"], 3),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer frames (about a minute)")
    args = parser.parse_args()
    start = time.perf_counter()
    frames = rendered_detections(300, np.random.default_rng(2026))
    corners = np.array([m[0].corners_px for t, m in frames if m and t >= WARMUP_S])
    sigma = float(np.sqrt(np.mean(np.var(corners, axis=0))))
    passes, n = (10, 600) if args.quick else (40, 2400)
    figures = {}
    for factor in progress(FACTORS, "tracking: stated-noise factors"):
        static = static_rendered(frames, factor)
        parts = []
        for k, sig in enumerate((sigma, NOISY_SIGMA_PX)):
            # The same streams for every factor: only the statement differs.
            move = moving(passes, sig, factor, np.random.default_rng([2026, k, 1]))
            out = outliers(n, sig, factor, np.random.default_rng([2026, k, 2]))
            parts.append((sig, move, out))
        _report(factor, static, parts, passes, n)
        figures[f"stated_x{factor:g}"] = _figures(static, parts)
    print(f"time {time.perf_counter() - start:.1f} s")
    print(json.dumps({**figures, "corner_sigma_px": round(sigma, 4)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
