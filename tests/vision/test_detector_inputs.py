"""Bad frames get a clear UserError from every detector path, never an OpenCV crash."""

from __future__ import annotations

import numpy as np
import pytest

from roboeye.calibration.camera_file import load_camera
from roboeye.errors import UserError
from roboeye.vision.detector import MarkerDetector
from tests.conftest import DATA_DIR

CAMERA = load_camera(DATA_DIR / "rendered-sample" / "camera.yaml")


@pytest.mark.parametrize("method", ["roboeye", "opencv"])
@pytest.mark.parametrize(
    ("image", "expected"),
    [
        (np.zeros((0, 0), np.uint8), "empty image"),
        (np.zeros((1080, 1920, 2), np.uint8), "expected a grey or BGR image"),
        (np.zeros((1080, 1920), np.float32), "expected 8-bit pixels"),
        (np.zeros((480, 640, 3), np.uint8), "but the camera is 1920x1080"),
    ],
)
def test_bad_frames_are_named(method: str, image: np.ndarray, expected: str) -> None:
    detector = MarkerDetector("DICT_4X4_50", method=method, camera=CAMERA, marker_length_m=0.04)
    with pytest.raises(UserError, match=expected):
        detector.detect(image)


def test_a_blank_frame_has_no_markers() -> None:
    result = MarkerDetector("DICT_4X4_50").detect(np.full((480, 640), 255, np.uint8))
    assert result.markers == [] and result.timing_ms["total"] >= 0.0
