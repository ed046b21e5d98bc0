"""Calibration scenes for the renderer (roboeye.sim): boards as textured planes, rendered views.

Only tests and benchmarks import this module; the calibration code itself never does, so the
core keeps not depending on the simulator. (Its natural home is roboeye/sim; it lives here
because it speaks the calibration patterns.)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from roboeye.calibration.patterns import CheckerboardPattern, Pattern
from roboeye.camera_model import CameraModel
from roboeye.sim.render import (
    Effects,
    Scene,
    TexturedPlane,
    charuco_corners_world,
    charuco_plane,
    checkerboard_corners_world,
    checkerboard_plane,
    render,
)

Array = NDArray[np.float64]


def board_plane_and_points(pattern: Pattern) -> tuple[TexturedPlane, Array]:
    """The board as a plane centred on the world origin, and its corners in the world."""
    if isinstance(pattern, CheckerboardPattern):
        args = (pattern.inner_cols, pattern.inner_rows, pattern.square_m, np.eye(4))
        return checkerboard_plane(*args), checkerboard_corners_world(*args)
    plane = charuco_plane(pattern.squares_x, pattern.squares_y, pattern.square_m,
                          pattern.marker_m, pattern.dictionary, np.eye(4))
    points = charuco_corners_world(pattern.squares_x, pattern.squares_y, pattern.square_m,
                                   np.eye(4))
    return plane, points


def render_board_views(
    pattern: Pattern, camera: CameraModel, poses_T_cam_board: Sequence[Array],
    effects: Effects, rng: np.random.Generator, supersample: int = 6,
) -> list[np.ndarray]:
    """BGR images of the board alone (no table) from each camera pose."""
    plane, _ = board_plane_and_points(pattern)
    scene = Scene(planes=[plane], table=None)
    return [render(scene, camera, T, effects, rng=rng, supersample=supersample).image
            for T in poses_T_cam_board]
