"""What a detected block is, and the image geometry of a block's vertical sweep."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Block:
    colour: str
    shape: str
    size: str
    centroid_world: Array  # (3,) centre of the top face, metres
    yaw_rad: float  # about world z, within the shape's symmetry
    area_m2: float  # of the top face
    edge_m: float  # the cube edge the area implies
    height_m: float  # of the top face above the table
    centroid_px: Array  # (2,) blob centroid by image moments
    contour_px: NDArray[np.int32]  # (N, 2) the blob's (or the top face's) outline
    stack_level: int = 0  # 0 on the table, 1 on another block, ...


def segment_kernel(d_px: Array) -> tuple[NDArray[np.uint8], tuple[int, int]]:
    """Erosion kernel of the offsets t * d (t in [0, 1]) and its anchor (offset 0): eroding a
    silhouette S with it keeps the x whose whole segment x + [0, d] lies in S."""
    dx, dy = round(d_px[0]), round(d_px[1])
    kernel = np.zeros((abs(dy) + 1, abs(dx) + 1), np.uint8)
    anchor = (0 if dx > 0 else -dx, 0 if dy > 0 else -dy)
    cv2.line(kernel, anchor, (anchor[0] + dx, anchor[1] + dy), 1, 1)
    return kernel, anchor


def largest_contour(mask: NDArray[np.uint8]) -> NDArray[np.int32] | None:
    """The outline (N, 2) of the largest external contour of a binary mask, or None."""
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None
    return max(contours, key=cv2.contourArea).reshape(-1, 2)
