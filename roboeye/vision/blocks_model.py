"""What a detected block is, the image geometry of a block's vertical sweep, and the check
every consumer of camera frames (block detection, tracking) makes before using one."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from roboeye.camera_model import CameraModel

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


def frame_problem(image: object, camera: CameraModel) -> str | None:
    """Why a frame cannot be used (empty, not 8-bit BGR, not the camera's size), or None."""
    if not isinstance(image, np.ndarray) or image.size == 0:
        return "empty frame"
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        return f"expected an HxWx3 uint8 BGR frame, got {image.shape} {image.dtype}"
    h, w = image.shape[:2]
    if (w, h) != (camera.width, camera.height):
        return f"frame is {w}x{h}, the camera is {camera.width}x{camera.height}"
    return None
