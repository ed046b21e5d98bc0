"""The pinhole camera with lens distortion, as OpenCV models it.

One object carries the intrinsics everywhere (vision, renderer, calibration, tracking), so no
module re-derives projection or undistortion. Points in the camera frame are metres (OpenCV
axes: x right, y down, z forward); pixels follow OpenCV's convention (centre of the top-left
pixel at (0, 0)).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

#: Distortion models and how many coefficients each takes (OpenCV order).
DISTORTION_MODELS: dict[str, tuple[int, ...]] = {
    "plumb_bob": (5,),  # k1 k2 p1 p2 k3
    "rational_polynomial": (8,),  # k1 k2 p1 p2 k3 k4 k5 k6
    "equidistant": (4,),  # fisheye k1 k2 k3 k4
}


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics of one camera at one resolution."""

    width: int
    height: int
    K: Array
    dist: Array = field(default_factory=lambda: np.zeros(5))
    distortion_model: str = "plumb_bob"
    name: str = "camera"

    def __post_init__(self) -> None:
        object.__setattr__(self, "K", np.asarray(self.K, dtype=float).reshape(3, 3))
        object.__setattr__(self, "dist", np.asarray(self.dist, dtype=float).reshape(-1))
        if self.distortion_model not in DISTORTION_MODELS:
            raise ValueError(
                f"distortion_model {self.distortion_model!r}: expected one of "
                f"{', '.join(DISTORTION_MODELS)}"
            )

    @property
    def is_fisheye(self) -> bool:
        return self.distortion_model == "equidistant"

    def project_points(self, points_cam: ArrayLike) -> Array:
        """Pixels (N, 2) of points (N, 3) given in the camera frame, distortion applied."""
        p = np.asarray(points_cam, dtype=float).reshape(-1, 1, 3)
        zero = np.zeros(3)
        if self.is_fisheye:
            uv, _ = cv2.fisheye.projectPoints(p, zero, zero, self.K, self.dist[:4])
        else:
            uv, _ = cv2.projectPoints(p, zero, zero, self.K, self.dist)
        return uv.reshape(-1, 2)

    def undistort_to_normalized(self, pixels: ArrayLike) -> Array:
        """Normalised image coordinates (x/z, y/z) (N, 2) of distorted pixels (N, 2)."""
        uv = np.asarray(pixels, dtype=float).reshape(-1, 1, 2)
        if self.is_fisheye:
            xy = cv2.fisheye.undistortPoints(uv, self.K, self.dist[:4])
        else:
            criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)
            xy = cv2.undistortPoints(uv, self.K, self.dist, None, None, None, criteria)
        return xy.reshape(-1, 2)

    def undistort_pixels(self, pixels: ArrayLike) -> Array:
        """Pixels of an ideal (distortion-free) camera with the same K."""
        xy = self.undistort_to_normalized(pixels)
        return xy @ self.K[:2, :2].T + self.K[:2, 2]

    def pixel_rays(self, pixels: ArrayLike) -> Array:
        """Unit direction vectors (N, 3) in the camera frame through distorted pixels."""
        xy = self.undistort_to_normalized(pixels)
        rays = np.column_stack([xy, np.ones(len(xy))])
        return rays / np.linalg.norm(rays, axis=1, keepdims=True)
