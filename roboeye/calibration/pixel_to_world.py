"""Pixels back to world points: onto a horizontal plane (Visarm) or with a known depth (Armlab).

Both undistort through the camera model first, so they are exact inverses of projecting
world points with the same camera and `T_cam_world`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from roboeye.camera_model import CameraModel
from roboeye.geometry import invert_transform, transform_points

Array = NDArray[np.float64]

#: Rays closer than this to parallel with the plane (|dz| of a unit ray) have no intersection.
_PARALLEL_EPS = 1e-12


def _as_pixels(pixels: ArrayLike) -> Array:
    uv = np.asarray(pixels, dtype=float)
    if uv.ndim == 1:
        uv = uv.reshape(1, 2)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ValueError(f"pixels must have shape (N, 2), got {np.shape(pixels)}")
    return uv


def pixel_to_world_plane(
    camera: CameraModel, T_cam_world: ArrayLike, pixels: ArrayLike, plane_z_m: float = 0.0
) -> Array:
    """World points (N, 3) where the rays through `pixels` (N, 2) meet the plane z = plane_z_m.

    Rows whose ray is parallel to the plane or meets it behind the camera are NaN: the caller
    decides whether that is an error (a block seen above the horizon is not on the table).
    """
    uv = _as_pixels(pixels)
    T_world_cam = invert_transform(T_cam_world)
    origin_world = T_world_cam[:3, 3]
    rays_world = camera.pixel_rays(uv) @ T_world_cam[:3, :3].T
    dz = rays_world[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (plane_z_m - origin_world[2]) / dz
    points = origin_world + t[:, None] * rays_world
    points[(np.abs(dz) < _PARALLEL_EPS) | ~(t > 0.0)] = np.nan
    return points


def pixel_depth_to_world(
    camera: CameraModel, T_cam_world: ArrayLike, pixels: ArrayLike, depth_m: ArrayLike
) -> Array:
    """World points (N, 3) of `pixels` (N, 2) whose depth (z in the camera frame) is known.

    `depth_m` is one value for all pixels or one per pixel, as a depth camera gives it.
    """
    uv = _as_pixels(pixels)
    z = np.broadcast_to(np.asarray(depth_m, dtype=float).reshape(-1), (len(uv),))
    xy = camera.undistort_to_normalized(uv)
    points_cam = np.column_stack([xy * z[:, None], z])
    return transform_points(invert_transform(T_cam_world), points_cam)
