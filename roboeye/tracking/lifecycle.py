"""Track lifecycle: tentative -> confirmed after k hits -> coasting -> lost after a timeout.

Time is the frames' capture time, so the same rules hold at 5 or 60 frames per second.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class TrackState(StrEnum):
    TENTATIVE = "tentative"  # seen fewer than `confirm_hits` times: not reported as an object
    CONFIRMED = "confirmed"  # updated by an accepted measurement in the latest frame
    COASTING = "coasting"  # confirmed, but not updated in the latest frame: predicted only
    LOST = "lost"  # not updated for longer than the timeout: removed after this frame


@dataclass(frozen=True)
class LifecycleConfig:
    confirm_hits: int = 3
    lost_after_s: float = 1.0  # a confirmed track coasts this long without an update
    tentative_lost_after_s: float = 0.3  # an unconfirmed one dies sooner
    # Consecutive gated-out measurements that mean the object really moved in a way no motion
    # model admits (moved while unseen, a start far faster than a manoeuvre): the track
    # restarts from the last three if they lie on one path.
    # Outliers in 5 % of frames reach 4 in a row once in ~160,000 frames.
    reinit_after_rejections: int = 4
    # Three rejected measurements lie on one path if the middle one is off the chord of the
    # outer two by no more than their noise plus what this acceleration does between them.
    reinit_max_accel_m_s2: float = 3.0
    reinit_max_angular_accel_rad_s2: float = 30.0


def next_state(
    state: TrackState, hits: int, updated: bool, since_update_s: float, config: LifecycleConfig
) -> TrackState:
    """The state after one frame, given whether an accepted measurement updated the track."""
    if state is TrackState.LOST:
        return state
    if updated:
        confirmed = state is not TrackState.TENTATIVE or hits >= config.confirm_hits
        return TrackState.CONFIRMED if confirmed else TrackState.TENTATIVE
    if state is TrackState.TENTATIVE:
        lost = since_update_s > config.tentative_lost_after_s
        return TrackState.LOST if lost else TrackState.TENTATIVE
    return TrackState.LOST if since_update_s > config.lost_after_s else TrackState.COASTING
