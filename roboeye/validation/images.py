"""Image files: read only from a regular file of bounded size, decoded by OpenCV in memory.

cv2.imread opens the path itself, so a FIFO blocks it forever and a device is read to its
end; reading the bytes through `documents.read_bytes` first refuses both, and decoding from
memory keeps OpenCV's own warnings (a truncated JPEG) off stderr.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from typing import Any

import numpy as np
from numpy.typing import NDArray

from roboeye.errors import UserError
from roboeye.validation.documents import ErrorType, read_bytes

#: Largest image file read (a 4K PNG is about 25 MB).
MAX_IMAGE_BYTES = 256 * 1024 * 1024
#: Largest decoded image side; OpenCV's own limit is far larger than any camera.
MAX_IMAGE_SIDE_PX = 16384


def read_image(
    path: str | os.PathLike[str], flags: int | None = None, *, error: ErrorType = UserError
) -> NDArray[np.uint8]:
    """The decoded image (BGR by default); `error` naming the path when it is not one."""
    import cv2

    data = read_bytes(path, "image", max_bytes=MAX_IMAGE_BYTES, error=error)
    image = None
    if data:
        with _quiet_opencv(cv2):
            image = cv2.imdecode(np.frombuffer(data, np.uint8),
                                 cv2.IMREAD_COLOR if flags is None else flags)
    if image is None:
        raise error(f"{path}: cannot read the image (empty, not an image, or corrupt)")
    if max(image.shape[:2]) > MAX_IMAGE_SIDE_PX:
        raise error(f"{path}: image is {image.shape[1]}x{image.shape[0]}, larger than "
                    f"{MAX_IMAGE_SIDE_PX} px a side")
    return image


@contextlib.contextmanager
def _quiet_opencv(cv2: Any) -> Iterator[None]:
    """OpenCV's log silenced while decoding a possibly corrupt file."""
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    try:
        yield
    finally:
        cv2.utils.logging.setLogLevel(level)
