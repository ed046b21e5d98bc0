"""Lens distortion of normalised points and its analytic Jacobian, vectorised in numpy.

Same models and coefficient order as OpenCV (and `CameraModel`): "plumb_bob" /
"rational_polynomial" (k1 k2 p1 p2 k3 [k4 k5 k6]) and "equidistant" (fisheye k1..k4).
Used where OpenCV's per-call overhead dominates (sub-pixel sampling) and where the
Jacobian is needed (Levenberg-Marquardt pose refinement).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from roboeye.camera_model import CameraModel

Array = NDArray[np.float64]


def _rational(xy: Array, dist: Array, with_jacobian: bool) -> tuple[Array, Array | None]:
    k = np.zeros(8)
    k[: min(8, len(dist))] = dist[:8]
    k1, k2, p1, p2, k3, k4, k5, k6 = k
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    rational = bool(k4 or k5 or k6)  # plumb_bob has no denominator
    den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6)) if rational else 1.0
    radial = num / den if rational else num
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    out = np.stack([xd, yd], axis=-1)
    if not with_jacobian:
        return out, None
    dnum = k1 + r2 * (2 * k2 + 3 * k3 * r2)
    dden = k4 + r2 * (2 * k5 + 3 * k6 * r2)
    dradial = (dnum * den - num * dden) / (den * den) if rational else dnum  # d radial / d r2
    J = np.empty((*xy.shape[:-1], 2, 2))
    J[..., 0, 0] = radial + 2 * x * x * dradial + 2 * p1 * y + 6 * p2 * x
    J[..., 0, 1] = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
    J[..., 1, 0] = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
    J[..., 1, 1] = radial + 2 * y * y * dradial + 6 * p1 * y + 2 * p2 * x
    return out, J


def _equidistant(xy: Array, dist: Array, with_jacobian: bool) -> tuple[Array, Array | None]:
    k = np.zeros(4)
    k[: min(4, len(dist))] = dist[:4]
    r = np.linalg.norm(xy, axis=-1)
    theta = np.arctan(r)
    t2 = theta * theta
    poly = 1 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3])))
    theta_d = theta * poly
    small = r < 1e-8
    safe_r = np.where(small, 1.0, r)
    scale = np.where(small, 1.0, theta_d / safe_r)
    out = xy * scale[..., None]
    if not with_jacobian:
        return out, None
    dtheta_d = 1 + t2 * (3 * k[0] + t2 * (5 * k[1] + t2 * (7 * k[2] + t2 * 9 * k[3])))
    dscale_dr = (dtheta_d / (1 + r * r) * safe_r - theta_d) / (safe_r * safe_r)
    g = np.where(small, 2 * (k[0] - 1 / 3), dscale_dr / safe_r)
    outer = xy[..., :, None] * xy[..., None, :]
    J = scale[..., None, None] * np.eye(2) + g[..., None, None] * outer
    return out, J


def distort_normalized(
    camera: CameraModel, xy: Array, with_jacobian: bool = False
) -> tuple[Array, Array | None]:
    """Distorted normalised points (..., 2) of ideal ones, and d(distorted)/d(ideal) (..., 2, 2)."""
    xy = np.asarray(xy, dtype=np.float64)
    if camera.is_fisheye:
        return _equidistant(xy, camera.dist, with_jacobian)
    return _rational(xy, camera.dist, with_jacobian)


def normalized_to_pixels(camera: CameraModel, xy_distorted: Array) -> Array:
    """fx, fy, cx, cy only: like OpenCV's projectPoints (and so CameraModel), no skew."""
    K = camera.K
    x, y = xy_distorted[..., 0], xy_distorted[..., 1]
    return np.stack([K[0, 0] * x + K[0, 2], K[1, 1] * y + K[1, 2]], axis=-1)


def pixels_to_normalized(camera: CameraModel, pixels: Array) -> Array:
    """Inverse of `normalized_to_pixels` (no distortion involved)."""
    K = camera.K
    return (np.asarray(pixels, dtype=np.float64) - K[:2, 2]) / (K[0, 0], K[1, 1])


def ideal_pixels_to_distorted(camera: CameraModel, ideal_px: Array) -> Array:
    """Pixels of the real camera for pixels of the ideal (distortion-free, same K) camera."""
    xy = pixels_to_normalized(camera, ideal_px)
    return normalized_to_pixels(camera, distort_normalized(camera, xy)[0])
