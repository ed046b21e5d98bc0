"""Rotation vector -> matrix through cv2.Rodrigues, for the tracker's per-frame hot path.

The same map as roboeye.geometry's `rvec_to_matrix` (to 1e-15) at an eighth of its cost:
each track turns several rotation vectors into matrices every frame. (Not the inverse map:
cv2.Rodrigues returns a zero vector below about 1e-5 rad and loses digits near pi.)
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def rotation_matrix(rvec: ArrayLike) -> Array:
    """3x3 rotation of a rotation vector."""
    return cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))[0]


def transform(rvec: ArrayLike, tvec: ArrayLike) -> Array:
    """4x4 T_a_b of OpenCV's (rvec, tvec) pair (as geometry.transform_from_rvec_tvec)."""
    T = np.eye(4)
    T[:3, :3] = rotation_matrix(rvec)
    T[:3, 3] = np.asarray(tvec, dtype=np.float64).reshape(3)
    return T
