"""Track managers: one track per marker id, and gated nearest-neighbour tracks for blocks.

A frame is (capture time, measurements). Frames with a non-finite time or a time before the
previous frame are ignored (counted in `frames_ignored`), never raised: a camera hiccup must
not take the tracker down. Tracks are reported in the tracker's frame; pass `T_robot_cam` to
get the robot frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from roboeye.tracking.gating import chi2_gate
from roboeye.tracking.lifecycle import TrackState
from roboeye.tracking.measurement import (
    MarkerLike,
    MarkerNoiseModel,
    PoseMeasurement,
    marker_measurement,
)
from roboeye.tracking.track import Track, TrackConfig, TrackSnapshot
from roboeye.vision.blocks_model import frame_problem

if TYPE_CHECKING:
    from roboeye.vision.detector import MarkerDetector

#: Weight of a new frame in the running mean of a marker's squared reprojection error.
RMS_SMOOTHING = 0.05


class _TrackManager:
    def __init__(self, config: TrackConfig | None = None) -> None:
        self.config = config or TrackConfig()
        self.tracks: dict[int, Track] = {}
        self.t: float | None = None
        self.frames_ignored = 0

    def snapshots(self) -> list[TrackSnapshot]:
        return [self.tracks[key].snapshot() for key in sorted(self.tracks)]

    def update(self, t_s: float, measurements: Sequence[PoseMeasurement]) -> list[TrackSnapshot]:
        """Run one frame; returns every track's snapshot (lost ones once, then removed)."""
        if not math.isfinite(t_s) or (self.t is not None and t_s < self.t):
            self.frames_ignored += 1
            return self.snapshots()
        self.t = t_s
        for track in self.tracks.values():
            track.begin_frame(t_s)
        for track, measurement in self._associate(measurements):
            if track is None:
                track_id = self._new_id(measurement)
                self.tracks[track_id] = Track(track_id, t_s, measurement, self.config)
            else:
                track.offer(measurement)
        for track in self.tracks.values():
            track.end_frame()
        result = self.snapshots()
        self.tracks = {k: v for k, v in self.tracks.items() if v.state is not TrackState.LOST}
        return result

    def _associate(
        self, measurements: Sequence[PoseMeasurement]
    ) -> list[tuple[Track | None, PoseMeasurement]]:
        raise NotImplementedError

    def _new_id(self, measurement: PoseMeasurement) -> int:
        raise NotImplementedError


class MarkerTracker(_TrackManager):
    """One track per marker id; detections are converted with the marker noise model."""

    def __init__(
        self,
        config: TrackConfig | None = None,
        noise: MarkerNoiseModel | None = None,
        T_robot_cam: ArrayLike | None = None,
        marker_length_m: float | dict[int, float] | None = None,
    ) -> None:
        super().__init__(config)
        self.noise = noise or MarkerNoiseModel()
        self.T_robot_cam = None if T_robot_cam is None else np.asarray(T_robot_cam, float)
        self.marker_length_m = marker_length_m
        self.detections_dropped = 0
        self._rms_sq: dict[int, float] = {}

    def update_detections(
        self, t_s: float, detections: Sequence[MarkerLike], T_robot_cam: ArrayLike | None = None
    ) -> list[TrackSnapshot]:
        """One camera frame of marker detections (a moving camera may pass its own pose)."""
        T = self.T_robot_cam if T_robot_cam is None else T_robot_cam
        measurements = []
        for detection in detections:
            try:
                marker_id = int(detection.marker_id)
            except (TypeError, ValueError):
                self.detections_dropped += 1
                continue
            length = self.marker_length_m
            if isinstance(length, dict):
                length = length.get(marker_id)
            sigma = self._smoothed_sigma_px(marker_id, detection.reprojection_error_px)
            measurement = marker_measurement(detection, self.noise, T, length, sigma)
            if measurement is None:
                self.detections_dropped += 1
            else:
                measurements.append(measurement)
        return self.update(t_s, measurements)

    def update_frame(
        self,
        t_s: float,
        image: object,
        detector: MarkerDetector,
        T_robot_cam: ArrayLike | None = None,
    ) -> tuple[list[TrackSnapshot], str | None]:
        """Detect markers in one camera frame and track them: (snapshots, problem).

        A frame that cannot be used (empty, wrong size or type: `problem` says which) counts
        as a frame without detections, so tracks coast instead of anything raising.
        """
        problem = frame_problem(image, detector.camera)
        markers = [] if problem else detector.detect(image).markers
        return self.update_detections(t_s, markers, T_robot_cam), problem

    def _smoothed_sigma_px(self, marker_id: int, rms_px: float | None) -> float | None:
        """Corner noise from a running mean of the squared reprojection error of this marker.

        One frame's RMS residual (2 degrees of freedom) is often near zero by chance; trusting
        it would make single measurements look far more precise than they are.
        """
        if rms_px is None or not math.isfinite(rms_px) or rms_px < 0.0:
            return None
        previous = self._rms_sq.get(marker_id)
        mean_sq = (
            rms_px**2 if previous is None else previous + RMS_SMOOTHING * (rms_px**2 - previous)
        )
        self._rms_sq[marker_id] = mean_sq
        return self.noise.corner_sigma_px(math.sqrt(mean_sq))

    def _associate(
        self, measurements: Sequence[PoseMeasurement]
    ) -> list[tuple[Track | None, PoseMeasurement]]:
        pairs: list[tuple[Track | None, PoseMeasurement]] = []
        new_ids: set[int] = set()
        for m in measurements:
            track = self.tracks.get(m.object_id)
            if track is None and m.object_id in new_ids:
                continue  # a duplicate id in the frame that creates the track: keep the first
            if track is None:
                new_ids.add(m.object_id)
            pairs.append((track, m))
        return pairs

    def _new_id(self, measurement: PoseMeasurement) -> int:
        return measurement.object_id


class BlockTracker(_TrackManager):
    """Objects without an id: each measurement joins the nearest gated track of its class."""

    def __init__(self, config: TrackConfig | None = None) -> None:
        super().__init__(config)
        self._next_id = 1

    def _associate(
        self, measurements: Sequence[PoseMeasurement]
    ) -> list[tuple[Track | None, PoseMeasurement]]:
        gate = chi2_gate(6, self.config.gate_probability)
        costs = []
        for i, m in enumerate(measurements):
            for key, track in self.tracks.items():
                if track.label == m.label:
                    nis = track.nis(m.T_frame_object, m)
                    if nis <= gate:
                        costs.append((nis, i, key))
        matched: dict[int, Track] = {}
        used: set[int] = set()
        for _, i, key in sorted(costs):
            if i not in matched and key not in used:
                matched[i] = self.tracks[key]
                used.add(key)
        return [(matched.get(i), m) for i, m in enumerate(measurements)]

    def _new_id(self, measurement: PoseMeasurement) -> int:
        self._next_id += 1
        return self._next_id - 1
