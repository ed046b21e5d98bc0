"""Camera files: both formats read, written and read back exactly; bad files named."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from roboeye.calibration.camera_file import load_camera, save_camera_opencv, save_camera_ros
from roboeye.camera_model import CameraModel
from roboeye.errors import CalibrationFileError

SAMPLE = Path(__file__).parents[1] / "data" / "rendered-sample" / "camera.yaml"


def _camera() -> CameraModel:
    K = np.array([[1000.123456789012, 0, 960.5], [0, 998.76, 540.25], [0, 0, 1]])
    return CameraModel(1920, 1080, K, np.array([0.1, -0.2, 1e-3, -2e-4, 0.05]), name="cam1")


def test_reads_the_rendered_sample_ros_file() -> None:
    camera = load_camera(SAMPLE)
    assert (camera.width, camera.height) == (1920, 1080)
    assert camera.K[0, 0] == pytest.approx(1000.4)
    assert camera.dist[0] == pytest.approx(0.0919)


@pytest.mark.parametrize("writer", [save_camera_ros, save_camera_opencv])
def test_round_trip_is_exact(tmp_path: Path, writer) -> None:
    camera = _camera()
    writer(tmp_path / "c.yaml", camera)
    back = load_camera(tmp_path / "c.yaml")
    assert np.array_equal(back.K, camera.K)
    assert np.array_equal(back.dist, camera.dist)
    assert (back.width, back.height, back.name) == (1920, 1080, "cam1")


def test_opencv_reads_our_opencv_file(tmp_path: Path) -> None:
    save_camera_opencv(tmp_path / "c.yaml", _camera())
    storage = cv2.FileStorage(str(tmp_path / "c.yaml"), cv2.FILE_STORAGE_READ)
    assert np.array_equal(storage.getNode("camera_matrix").mat(), _camera().K)
    storage.release()


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("image_width: 1920\n", "missing field 'image_height'"),
        (SAMPLE.read_text().replace("image_width: 1920", "image_width: 640"), "outside the"),
        (SAMPLE.read_text().replace("data: [0.0919, 0, 0, 0, 0]", "data: [0.0919, 0]"),
         "distortion_coefficients"),
        (SAMPLE.read_text()[:120], "not valid YAML at line"),
        ("\n".join(SAMPLE.read_text().splitlines()[:3]), "missing field 'camera_matrix'"),
        ("{{{", "not valid YAML"),
    ],
)
def test_bad_files_are_named(tmp_path: Path, text: str, expected: str) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    with pytest.raises(CalibrationFileError, match=expected) as info:
        load_camera(bad)
    assert str(bad) in str(info.value)


def test_missing_file() -> None:
    with pytest.raises(CalibrationFileError, match="not found"):
        load_camera("/nonexistent/camera.yaml")


def test_projection_and_undistortion_invert_each_other() -> None:
    camera = _camera()
    rng = np.random.default_rng(1)
    points = np.column_stack([rng.uniform(-0.3, 0.3, (50, 2)), rng.uniform(0.5, 1.0, 50)])
    pixels = camera.project_points(points)
    rays = camera.pixel_rays(pixels)
    expected = points / np.linalg.norm(points, axis=1, keepdims=True)
    assert np.allclose(rays, expected, atol=1e-9)


@pytest.mark.parametrize("writer", [save_camera_ros, save_camera_opencv])
def test_rational_polynomial_round_trip_is_exact(tmp_path: Path, writer) -> None:
    dist = np.array([0.1, -0.2, 1e-3, -2e-4, 0.05, 0.011, -0.0123456789, 0.3])
    K = np.array([[700.0123456789, 0, 641.3], [0, 701.987654321, 359.9], [0, 0, 1]])
    camera = CameraModel(1280, 720, K, dist, "rational_polynomial", "wide")
    writer(tmp_path / "c.yaml", camera)
    back = load_camera(tmp_path / "c.yaml")
    assert back.distortion_model == "rational_polynomial"
    assert np.array_equal(back.dist, dist) and np.array_equal(back.K, camera.K)
