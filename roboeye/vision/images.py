"""Checks and conversions of camera frames shared by every detector (markers, boards)."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from roboeye.errors import UserError


def to_gray(image: NDArray) -> NDArray[np.uint8]:
    """An 8-bit grey image from a grey, BGR or BGRA frame; a clear error for anything else."""
    image = np.asarray(image)
    if image.size == 0:
        raise UserError(f"empty image (shape {image.shape}): expected a camera frame")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim == 3 and image.shape[2] in (3, 4):
        code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        image = cv2.cvtColor(image, code)
    if image.ndim != 2:
        raise UserError(f"image of shape {image.shape}: expected a grey or BGR image")
    if image.dtype != np.uint8:
        raise UserError(f"image of dtype {image.dtype}: expected 8-bit pixels")
    return image
