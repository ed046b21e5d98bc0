"""Pictures of what the daemon sees: the latest frame annotated with its detections."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from roboeye.daemon.perception import Detections
from roboeye.vision.drawing import draw_detections


def annotate_frame(image: NDArray[np.uint8], detections: Detections | None) -> NDArray[np.uint8]:
    """Marker outlines and ids, block outlines with their colour names."""
    if detections is None:
        return image.copy()
    out = draw_detections(image, detections.markers)
    scale = max(1, round(max(out.shape[:2]) / 1000))
    for block in detections.blocks:
        contour = np.asarray(block.contour_px, np.int32).reshape(-1, 1, 2)
        cv2.polylines(out, [contour], True, (255, 255, 255), scale, cv2.LINE_AA)
        u, v = (round(float(c)) for c in block.centroid_px)
        cv2.putText(out, block.colour, (u + 4 * scale, v), cv2.FONT_HERSHEY_SIMPLEX,
                    0.5 * scale, (255, 255, 255), scale, cv2.LINE_AA)
    return out


def annotate(image: NDArray[np.uint8], detections: Detections | None,
             max_width: int) -> tuple[bytes, int, int]:
    """The annotated frame, downscaled to at most `max_width`, as JPEG bytes."""
    out = annotate_frame(image, detections)
    h, w = out.shape[:2]
    if w > max_width:
        out = cv2.resize(out, (max_width, round(h * max_width / w)), interpolation=cv2.INTER_AREA)
    ok, jpeg = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, 85])
    assert ok
    return jpeg.tobytes(), out.shape[1], out.shape[0]
