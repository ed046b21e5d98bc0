"""Annotated images of detections: outlines, the TL corner, ids and pose axes."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from roboeye.camera_model import CameraModel
from roboeye.vision.detector import MarkerDetection


def draw_detections(
    image: NDArray[np.uint8],
    markers: Sequence[MarkerDetection],
    camera: CameraModel | None = None,
    length_of: Callable[[int], float | None] | None = None,
) -> NDArray[np.uint8]:
    """A BGR copy of `image` with each marker's outline (green), TL corner (red), id and,
    when it has a pose, its axes (x red, y green, z blue; half the marker length)."""
    out = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()
    scale = max(1, round(max(out.shape[:2]) / 1000))
    for marker in markers:
        corners = marker.corners_px.reshape(-1, 1, 2)
        cv2.polylines(
            out, [np.round(corners).astype(np.int32)], True, (0, 255, 0), scale, cv2.LINE_AA
        )
        tl = (round(float(marker.corners_px[0, 0])), round(float(marker.corners_px[0, 1])))
        cv2.circle(out, tl, 2 * scale, (0, 0, 255), -1, cv2.LINE_AA)
        cv2.putText(
            out,
            str(marker.marker_id),
            tl,
            cv2.FONT_HERSHEY_SIMPLEX,
            0.5 * scale,
            (255, 0, 0),
            scale,
            cv2.LINE_AA,
        )
        length = length_of(marker.marker_id) if length_of else None
        if camera is not None and marker.rvec is not None and length:
            dist = np.zeros(5) if camera.is_fisheye else camera.dist
            cv2.drawFrameAxes(out, camera.K, dist, marker.rvec, marker.tvec, length / 2, scale)
    return out
