"""Checks and conversions of camera frames shared by every detector (markers, boards)."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from roboeye.errors import UserError


def checked_frame(image: NDArray) -> NDArray:
    """A grey (H, W) or BGR/BGRA (H, W, 3|4) 8-bit frame as given; a clear error for
    anything else."""
    image = np.asarray(image)
    if image.size == 0:
        raise UserError(f"empty image (shape {image.shape}): expected a camera frame")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] in (3, 4))):
        raise UserError(f"image of shape {image.shape}: expected a grey or BGR image")
    if image.dtype != np.uint8:
        raise UserError(f"image of dtype {image.dtype}: expected 8-bit pixels")
    return image


def to_gray(image: NDArray) -> NDArray[np.uint8]:
    """An 8-bit grey image from a grey, BGR or BGRA frame; a clear error for anything else."""
    return _gray(checked_frame(image))


def _gray(image: NDArray) -> NDArray[np.uint8]:
    if image.ndim == 2:
        return image
    code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
    return cv2.cvtColor(image, code)


def to_gray_in_windows(image: NDArray, windows: NDArray[np.int64]) -> NDArray[np.uint8]:
    """A grey image of the frame's size converted inside the (K, 4) [x0, y0, x1, y1] windows
    only (0 elsewhere): a search in windows reads no pixel outside them, and converting the
    whole 1080p frame would cost it a tenth of its time."""
    image = checked_frame(image)
    gray = np.zeros(image.shape[:2], dtype=np.uint8)
    for x0, y0, x1, y1 in windows:
        gray[y0:y1, x0:x1] = _gray(image[y0:y1, x0:x1])
    return gray
