"""Markers of a video stream: found again where they were, searched for everywhere now and then.

A full-frame search of a 1080p frame (thresholds, contours, quads, reading every candidate)
costs about as much as a 30 fps stream leaves for it on one core. Between full searches, a
marker of the frame before is looked for where it was, moved on by its last displacement: its
corners are refined from there and its cells read again, as a full search does from the
corners of its contour (the same refinement, the same id check), without the search.

A full search runs every `full_search_every` frames (a new marker is found within that many),
after a frame that lost a marker of the frame before (it moved too far or was hidden: a full
search finds it again, or stops expecting it), when the frame before showed no marker, and for
the frames a caller asks for (`search_everywhere`: the task runner's looks at the scene).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Prediction:
    """Where the markers of the frame before should be now: ids and corners (M, 4, 2)."""

    marker_ids: list[int]
    corners_px: Array

    def windows(self, shape: tuple[int, int]) -> NDArray[np.int64]:
        """(M, 4) [x0, y0, x1, y1] boxes inside an image of `shape` that hold every pixel
        finding the markers again reads: each one's corners grown by half its side and 4 px
        (the corner refinement's profiles reach a cell and a pixel past where it starts)."""
        corners = self.corners_px
        side = np.linalg.norm(corners - np.roll(corners, -1, axis=1), axis=-1).max(axis=1)
        grow = side[:, None] / 2 + 4.0
        low = np.floor(corners.min(axis=1) - grow)
        high = np.ceil(corners.max(axis=1) + grow) + 1
        h, w = shape[:2]
        boxes = np.concatenate([low, high], axis=1)
        return np.clip(boxes, 0, [w, h, w, h]).astype(np.int64)


@dataclass
class StreamSearch:
    """Plans each frame's search from the markers of the frame before (see the module)."""

    full_search_every: int = 10
    _ids: list[int] = field(default_factory=list)  # the markers of the frame before
    _corners: list[Array] = field(default_factory=list)
    _motion: list[Array] = field(default_factory=list)  # their last displacement (2,)
    _since_full: int | None = None  # frames since the last full search (None: one is due)
    #: Frames observed so far, and up to which one all are full searches. Each has one
    #: writer (observe runs in the vision thread, search_everywhere on the event loop).
    _frames: int = 0
    _everywhere_until: int = 0
    full_searches: int = 0
    tracked_searches: int = 0

    def search_everywhere(self, frames: int) -> None:
        """The next `frames` frames that start their search from now on are full searches
        (one more is counted: the frame whose search may already be under way)."""
        self._everywhere_until = max(self._everywhere_until, self._frames + frames + 1)

    def plan(self) -> Prediction | None:
        """Where to find the markers in the next frame, or None: search all of it."""
        due = self._since_full is None or self._since_full + 1 >= self.full_search_every
        if self._frames < self._everywhere_until or due or not self._ids:
            return None
        corners = np.stack(self._corners) + np.stack(self._motion)[:, None, :]
        return Prediction(list(self._ids), corners)

    def observe(self, marker_ids: Sequence[int], corners_px: Sequence[Array],
                prediction: Prediction | None) -> None:
        """What this frame's search (`prediction` as planned, None for a full one) found."""
        self._frames += 1
        if prediction is None:
            self.full_searches += 1
            self._since_full = 0
        else:
            self.tracked_searches += 1
            lost = Counter(prediction.marker_ids) - Counter(marker_ids)
            self._since_full = None if lost else (self._since_full or 0) + 1
        before = dict(zip(self._ids, self._corners, strict=True))
        self._ids = [int(i) for i in marker_ids]
        self._corners = [np.asarray(c, dtype=np.float64) for c in corners_px]
        self._motion = [
            (c.mean(axis=0) - before[i].mean(axis=0)) if i in before else np.zeros(2)
            for i, c in zip(self._ids, self._corners, strict=True)
        ]
