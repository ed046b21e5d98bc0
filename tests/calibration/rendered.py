"""Rendered calibration views, shared by the calibration tests (small images where accuracy
is not the point: the accuracy runs are in benchmarks/calibration.py)."""

from __future__ import annotations

from functools import cache

import numpy as np

from roboeye.calibration.patterns import CharucoPattern, CheckerboardPattern
from roboeye.calibration.synthetic import random_board_poses
from roboeye.camera_model import CameraModel
from roboeye.sim.render import (
    Effects,
    Scene,
    charuco_corners_world,
    charuco_plane,
    checkerboard_corners_world,
    checkerboard_plane,
    render,
)

DIST = np.array([0.09, -0.15, 0.001, -0.0005, 0.04])
CHECKERBOARD = CheckerboardPattern(9, 6, 0.03)
CHARUCO = CharucoPattern(8, 6, 0.035, 0.026, "DICT_4X4_50")


def make_camera(width: int, height: int) -> CameraModel:
    f = 0.82 * width
    K = np.array([[f, 0, width / 2 + 0.011 * width], [0, f * 1.002, height / 2 - 0.006 * height],
                  [0, 0, 1]])
    return CameraModel(width, height, K, DIST, name="truth")


def board_plane_and_points(pattern):
    if isinstance(pattern, CheckerboardPattern):
        args = (pattern.inner_cols, pattern.inner_rows, pattern.square_m, np.eye(4))
        return checkerboard_plane(*args), checkerboard_corners_world(*args)
    plane = charuco_plane(pattern.squares_x, pattern.squares_y, pattern.square_m,
                          pattern.marker_m, pattern.dictionary, np.eye(4))
    points = charuco_corners_world(pattern.squares_x, pattern.squares_y, pattern.square_m,
                                   np.eye(4))
    return plane, points


@cache
def rendered_views(pattern, width: int, height: int, n: int, seed: int = 1, supersample: int = 3):
    """(camera, [T_cam_board], [image]) of n board views with sensor noise and a little blur
    (which, like a real lens, makes corners more precise than a razor-sharp render)."""
    camera = make_camera(width, height)
    plane, points = board_plane_and_points(pattern)
    rng = np.random.default_rng(seed)
    poses = random_board_poses(rng, camera, n, points)
    scene = Scene(planes=[plane], table=None)
    effects = Effects(noise_std=2.0, blur_sigma_px=0.8)
    images = [render(scene, camera, T, effects, rng=rng, supersample=supersample).image
              for T in poses]
    return camera, poses, images
