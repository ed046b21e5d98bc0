"""The world model: every confirmed object (markers and blocks) in the robot frame.

Plain data built from track snapshots; no I/O, no clocks. Confidence falls from 1 to 0 while
a track coasts towards its timeout, and is scaled down by its position uncertainty.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from roboeye.tracking.lifecycle import LifecycleConfig, TrackState
from roboeye.tracking.track import TrackSnapshot

#: Position spread (1 sigma, metres) at which the confidence is halved.
HALF_CONFIDENCE_STD_M = 0.005


@dataclass(frozen=True)
class BlockClass:
    """What a block is, as the block detector classified it."""

    colour: str
    shape: str
    size: str  # size class name ("small", "large")
    size_m: tuple[float, float, float]  # footprint x, y and height


@dataclass(frozen=True)
class WorldObject:
    object_class: str  # "marker" or "block"
    object_id: str  # "marker:7", "block:3"
    T_robot_object: NDArray[np.float64]  # 4x4
    size_m: tuple[float, ...] | None  # marker: (side,), block: (x, y, height)
    colour: str | None
    shape: str | None
    confidence: float  # 0..1
    age_s: float
    state: TrackState


def confidence(snapshot: TrackSnapshot, lifecycle: LifecycleConfig) -> float:
    """1 for a freshly updated precise track, falling while it coasts and as it grows vague."""
    freshness = max(0.0, 1.0 - snapshot.since_update_s / lifecycle.lost_after_s)
    position_std = float(np.sqrt(max(np.trace(snapshot.covariance[:3, :3]), 0.0) / 3.0))
    precision = 1.0 / (1.0 + (position_std / HALF_CONFIDENCE_STD_M) ** 2)
    return freshness * precision


def _reported(snapshot: TrackSnapshot) -> bool:
    return snapshot.state in (TrackState.CONFIRMED, TrackState.COASTING)


def build_world_model(
    marker_tracks: Iterable[TrackSnapshot],
    block_tracks: Iterable[TrackSnapshot],
    block_classes: Mapping[str, BlockClass],
    lifecycle: LifecycleConfig | None = None,
) -> list[WorldObject]:
    """Objects from confirmed or coasting tracks (both already in the robot frame).

    `block_classes` maps a block track's label to its class (the label is what the block
    detector put on its measurement).
    """
    lifecycle = lifecycle or LifecycleConfig()
    objects = []
    for s in marker_tracks:
        if _reported(s):
            objects.append(
                WorldObject(
                    "marker",
                    f"marker:{s.track_id}",
                    s.T_frame_object,
                    None if s.size_m is None else (s.size_m,),
                    None,
                    None,
                    confidence(s, lifecycle),
                    s.age_s,
                    s.state,
                )
            )
    for s in block_tracks:
        if _reported(s):
            block = block_classes.get(s.label or "")
            objects.append(
                WorldObject(
                    "block",
                    f"block:{s.track_id}",
                    s.T_frame_object,
                    None if block is None else block.size_m,
                    None if block is None else block.colour,
                    None if block is None else block.shape,
                    confidence(s, lifecycle),
                    s.age_s,
                    s.state,
                )
            )
    return objects
