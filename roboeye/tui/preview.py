"""The latest camera frame as terminal text: each cell is an upper half block whose foreground
is one pixel row and background the next, so a W x H cell area shows W x 2H pixels."""

from __future__ import annotations

import base64

import cv2
import numpy as np
from numpy.typing import NDArray
from rich.style import Style
from rich.text import Text


def decode_jpeg_b64(payload: str) -> NDArray[np.uint8] | None:
    """The BGR image of a `frame` reply's `jpeg_b64`, or None if it is not a JPEG."""
    try:
        data = np.frombuffer(base64.b64decode(payload, validate=True), dtype=np.uint8)
    except ValueError:
        return None
    image = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    return image if image is not None and image.ndim == 3 else None


def half_block_text(image_bgr: NDArray[np.uint8], width_cells: int, height_cells: int) -> Text:
    """Fit the image into width x height cells, keeping its aspect ratio (a cell is 1:2)."""
    h, w = image_bgr.shape[:2]
    scale = min(width_cells / w, 2 * height_cells / h)
    cols, rows = max(1, int(w * scale)), max(2, int(h * scale) // 2 * 2)
    small = cv2.resize(image_bgr, (cols, rows), interpolation=cv2.INTER_AREA)[:, :, ::-1]
    text = Text()
    for top, bottom in zip(small[0::2], small[1::2], strict=True):
        for (r1, g1, b1), (r2, g2, b2) in zip(top.tolist(), bottom.tolist(), strict=True):
            text.append("▀", Style(color=f"#{r1:02x}{g1:02x}{b1:02x}",
                                   bgcolor=f"#{r2:02x}{g2:02x}{b2:02x}"))
        text.append("\n")
    return text
