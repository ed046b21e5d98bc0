"""One tracked object: a pose filter, its gate and its lifecycle."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

from roboeye.tracking.gating import chi2_gate, normalised_innovation_squared
from roboeye.tracking.lifecycle import LifecycleConfig, TrackState, next_state
from roboeye.tracking.measurement import PoseMeasurement
from roboeye.tracking.pose_filter import MotionNoise, PoseFilter

Array = NDArray[np.float64]


class Outcome(StrEnum):
    """What a track did with the measurement offered in a frame."""

    PRIMARY = "primary"
    ALTERNATIVE = "alternative"  # the primary failed the gate, the other planar solution passed
    REJECTED = "rejected"  # both failed the gate: an outlier or a flip
    REINITIALISED = "reinitialised"  # too many rejections in a row: restarted from it
    MISSED = "missed"  # no measurement this frame


@dataclass(frozen=True)
class TrackConfig:
    motion: MotionNoise = field(default_factory=MotionNoise)
    lifecycle: LifecycleConfig = field(default_factory=LifecycleConfig)
    gate_probability: float = 0.9999


@dataclass(frozen=True)
class TrackSnapshot:
    """A track's state after one frame (plain data; poses in the tracker's frame)."""

    track_id: int
    state: TrackState
    T_frame_object: Array
    velocity_m_s: Array
    angular_velocity_rad_s: Array
    covariance: Array  # 6x6, [position, orientation error]
    hits: int
    age_s: float
    since_update_s: float
    outcome: Outcome
    label: str | None = None
    size_m: float | None = None


class Track:
    def __init__(
        self, track_id: int, t_s: float, measurement: PoseMeasurement, config: TrackConfig
    ) -> None:
        self.track_id = track_id
        self.config = config
        self.created_t = t_s
        self.label = measurement.label
        self._start(t_s, measurement)

    def _start(self, t_s: float, measurement: PoseMeasurement) -> None:
        """(Re)start the filter from one measurement; a confirmed track stays confirmed."""
        self.filter = PoseFilter(
            measurement.T_frame_object, measurement.covariance, self.config.motion
        )
        self.t = t_s
        self.last_update_t = t_s
        self.hits = 1
        self.rejections = 0
        self.size_m = measurement.size_m
        previous = getattr(self, "state", TrackState.TENTATIVE)
        self.state = next_state(previous, 1, True, 0.0, self.config.lifecycle)
        self.outcome = Outcome.PRIMARY
        self._updated = True

    def begin_frame(self, t_s: float) -> None:
        """Predict to the frame's capture time; the outcome stays MISSED unless offered."""
        self.filter.predict(t_s - self.t)
        self.t = max(self.t, t_s)
        self.outcome = Outcome.MISSED
        self._updated = False

    def nis(self, T_frame_object: Array, measurement: PoseMeasurement) -> float:
        y, S = self.filter.innovation(
            T_frame_object, measurement.covariance, measurement.symmetry_order
        )
        return normalised_innovation_squared(y, S)

    def offer(self, measurement: PoseMeasurement) -> Outcome:
        """Gate the measurement (then its planar alternative) and update on the first to pass."""
        gate = chi2_gate(6, self.config.gate_probability)
        candidates = [(Outcome.PRIMARY, measurement.T_frame_object)]
        if measurement.alternative_T_frame_object is not None:
            candidates.append((Outcome.ALTERNATIVE, measurement.alternative_T_frame_object))
        for outcome, T in candidates:
            if self.nis(T, measurement) <= gate:
                self.filter.update(T, measurement.covariance, measurement.symmetry_order)
                self._accepted(measurement)
                self.outcome = outcome
                self._updated = True
                return outcome
        self.rejections += 1
        if self.rejections >= self.config.lifecycle.reinit_after_rejections:
            self._start(self.t, measurement)
            self.outcome = Outcome.REINITIALISED
            self._updated = True
            return self.outcome
        self.outcome = Outcome.REJECTED
        return self.outcome

    def _accepted(self, measurement: PoseMeasurement) -> None:
        self.hits += 1
        self.rejections = 0
        self.last_update_t = self.t
        if measurement.size_m is not None:
            self.size_m = measurement.size_m

    def end_frame(self) -> None:
        """Advance the lifecycle once per frame, after every measurement was offered."""
        self.state = next_state(
            self.state,
            self.hits,
            self._updated,
            self.t - self.last_update_t,
            self.config.lifecycle,
        )

    def snapshot(self) -> TrackSnapshot:
        return TrackSnapshot(
            track_id=self.track_id,
            state=self.state,
            T_frame_object=self.filter.T_frame_object,
            velocity_m_s=self.filter.velocity_m_s,
            angular_velocity_rad_s=self.filter.angular_velocity_rad_s,
            covariance=self.filter.covariance,
            hits=self.hits,
            age_s=self.t - self.created_t,
            since_update_s=self.t - self.last_update_t,
            outcome=self.outcome,
            label=self.label,
            size_m=self.size_m,
        )
