"""Small cameras and poses for fast renderer tests."""

from __future__ import annotations

import numpy as np
import pytest

from roboeye.camera_model import CameraModel
from roboeye.geometry import make_transform, rot_x, rot_y


def make_camera(width: int = 320, height: int = 240, dist=(0.0, 0.0, 0.0, 0.0, 0.0)
                ) -> CameraModel:
    f = 400.0 * width / 320.0
    K = [[f, 0.0, width / 2 - 0.7], [0.0, f * 1.003, height / 2 - 0.4], [0.0, 0.0, 1.0]]
    return CameraModel(width, height, K, np.asarray(dist, dtype=float))


#: Webcam-like barrel distortion with a little tangential part.
WEBCAM_DIST = (0.09, -0.05, 0.0006, -0.0004, 0.01)

#: Face-down camera 0.5 m above the table origin (world x = image right, world y = image up).
T_CAM_WORLD_DOWN = make_transform(rot_x(np.pi), [0.0, 0.0, 0.5])

#: A board 0.4 m in front of a camera (world = camera frame), tilted, facing the camera.
T_CAM_BOARD_TILTED = make_transform(
    rot_x(np.radians(25)) @ rot_y(np.radians(-15)) @ np.diag([1.0, -1.0, -1.0]),
    [0.01, -0.005, 0.4],
)


@pytest.fixture
def camera() -> CameraModel:
    return make_camera()


@pytest.fixture
def distorted_camera() -> CameraModel:
    return make_camera(dist=WEBCAM_DIST)
