"""The two-fold planar ambiguity: a small face-on marker under 0.5 px corner noise."""

from __future__ import annotations

import numpy as np

from roboeye.camera_model import CameraModel
from roboeye.geometry import rotation_angle_between, rpy_to_matrix, rvec_to_matrix
from roboeye.vision.detector import MarkerDetector
from roboeye.vision.pose import object_points, project

CAMERA = CameraModel(
    1920, 1080, [[1000.4, 0, 971.1], [0, 996.5, 538.6], [0, 0, 1]], [0.0919, 0, 0, 0, 0]
)
LENGTH = 0.03
# Tilted about 22 degrees from facing the camera: the twin is tilted as much the other way.
R_TRUE = rpy_to_matrix(np.pi + np.radians(20), np.radians(-10), 0.4)
WRONG_TWIN_DEG = 25.0  # the true solution stays within this under the noise; the twin ~45
T_TRUE = np.array([0.05, -0.03, 0.9])


def _noisy_frames(n: int, seed: int = 11) -> list[np.ndarray]:
    corners = project(CAMERA, R_TRUE[None], T_TRUE[None], object_points(LENGTH)[None])[0]
    rng = np.random.default_rng(seed)
    return [corners + rng.normal(0, 0.5, corners.shape) for _ in range(n)]


def _tilts_deg(markers) -> np.ndarray:
    """Angle between each frame's marker normal and the true one."""
    return np.array(
        [np.degrees(rotation_angle_between(rvec_to_matrix(m.rvec), R_TRUE)) for m in markers]
    )


def test_single_frames_do_flip() -> None:
    """Without history the reprojection error alone picks the wrong twin now and then
    (FACTS: this is what happens under 0.5 px noise), so the stream test below means it."""
    detector = MarkerDetector("DICT_4X4_50", camera=CAMERA, marker_length_m=LENGTH)
    chosen = []
    for frame in _noisy_frames(60):
        detector.reset_stream()
        (marker,) = detector.poses_from_corners(frame, [5])
        chosen.append(marker)
    tilts = _tilts_deg(chosen)
    assert 5 < (tilts > WRONG_TWIN_DEG).sum() < 55


def test_stream_does_not_flip() -> None:
    detector = MarkerDetector("DICT_4X4_50", camera=CAMERA, marker_length_m=LENGTH)
    frames = _noisy_frames(60)
    # Start the stream from a frame that picked the true twin.
    markers = [detector.poses_from_corners(f, [5])[0] for f in frames]
    start = int(np.argmin(_tilts_deg(markers)))
    detector.reset_stream()
    stream = [detector.poses_from_corners(f, [5])[0] for f in frames[start:] + frames[:start]]
    assert all(m.alternative is not None for m in stream[:10])
    assert (_tilts_deg(stream) < WRONG_TWIN_DEG).all()
