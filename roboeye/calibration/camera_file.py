"""Camera files: ROS camera_info YAML and OpenCV FileStorage YAML, both read and written.

ROS files are parsed with PyYAML (OpenCV's FileNode.mat() cannot read their matrices, which
have no `dt`); OpenCV files go through cv2.FileStorage so OpenCV itself reads what we write.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from roboeye.camera_model import DISTORTION_MODELS, CameraModel
from roboeye.errors import CalibrationFileError
from roboeye.fileio import atomic_write_bytes
from roboeye.validation.documents import parse_yaml, read_text
from roboeye.validation.numbers import check_array, check_integer

OPENCV_HEADER_PREFIX = "%YAML"


#: Bounds that make sense for a camera image: beyond them a value is a typo or corruption.
MAX_IMAGE_SIDE_PX = 16384
MAX_FOCAL_PX = 1e6
#: The focal lengths fx, fy lie within these multiples of the image's larger side: 0.1 is
#: wider than a 180-degree fisheye, 100 narrower than a 0.6-degree telephoto field of view.
FOCAL_SIDE_RANGE = (0.1, 100.0)
MAX_DISTORTION = 1e3
MAX_CAMERA_FILE_BYTES = 1024 * 1024


def load_camera(path: str | os.PathLike[str]) -> CameraModel:
    """Read a ROS camera_info or OpenCV FileStorage YAML file (detected from its content)."""
    file = Path(path)
    text = read_text(file, "camera file", max_bytes=MAX_CAMERA_FILE_BYTES,
                     error=CalibrationFileError)
    if text.lstrip().startswith(OPENCV_HEADER_PREFIX) or "!!opencv-matrix" in text:
        return _load_opencv(file, text)
    return _load_ros(file, text)


def _matrix(file: Path, node: Any, key: str, shape: tuple[int, int] | None) -> np.ndarray:
    if not isinstance(node, dict) or "data" not in node:
        raise CalibrationFileError(f"{file}: field '{key}' must be a mapping with 'data'")
    rows, cols = node.get("rows", 1), node.get("cols", None)
    data = check_array(node["data"], f"{file}: field '{key}'", error=CalibrationFileError)
    cols = data.size if cols is None else cols
    for name, value in (("rows", rows), ("cols", cols)):
        check_integer(value, f"{file}: field '{key}.{name}'", 1, 16, error=CalibrationFileError)
    if data.ndim != 1 or data.size != rows * cols:
        raise CalibrationFileError(
            f"{file}: field '{key}' has {data.size} values, rows x cols = {rows * cols}"
        )
    if shape is not None and (rows, cols) != shape:
        raise CalibrationFileError(f"{file}: field '{key}' is {rows}x{cols}, expected {shape}")
    return data.reshape(rows, cols)


def _load_ros(file: Path, text: str) -> CameraModel:
    doc = parse_yaml(text, str(file), error=CalibrationFileError)
    if not isinstance(doc, dict):
        raise CalibrationFileError(f"{file}: expected a ROS camera_info mapping")
    for key in ("image_width", "image_height", "camera_matrix", "distortion_coefficients"):
        if key not in doc:
            raise CalibrationFileError(f"{file}: missing field '{key}'")
    model = doc.get("distortion_model", "plumb_bob")
    if not isinstance(model, str) or model not in DISTORTION_MODELS:
        raise CalibrationFileError(
            f"{file}: distortion_model {model!r}, expected one of {', '.join(DISTORTION_MODELS)}"
        )
    K = _matrix(file, doc["camera_matrix"], "camera_matrix", (3, 3))
    dist = _matrix(file, doc["distortion_coefficients"], "distortion_coefficients", None)
    return _camera(file, doc["image_width"], doc["image_height"], K, dist.reshape(-1), model,
                   str(doc.get("camera_name", "camera")))


def _camera(
    file: Path, width: Any, height: Any, K: np.ndarray, dist: np.ndarray, model: str, name: str
) -> CameraModel:
    if not (isinstance(width, int) and isinstance(height, int)
            and 0 < width <= MAX_IMAGE_SIDE_PX and 0 < height <= MAX_IMAGE_SIDE_PX):
        raise CalibrationFileError(
            f"{file}: image size {width}x{height}, expected integers 1..{MAX_IMAGE_SIDE_PX}"
        )
    check_array(K[:2, :2], f"{file}: field 'camera_matrix' (focal lengths, skew)",
                -MAX_FOCAL_PX, MAX_FOCAL_PX, error=CalibrationFileError)
    if K[0, 0] <= 0 or K[1, 1] <= 0 or K[1, 0] != 0 or K[2].tolist() != [0.0, 0.0, 1.0]:
        raise CalibrationFileError(f"{file}: camera_matrix {K.tolist()} is not a camera matrix")
    _check_focal_lengths(file, width, height, K)
    if not (0 <= K[0, 2] < width and 0 <= K[1, 2] < height):
        raise CalibrationFileError(
            f"{file}: principal point ({K[0, 2]}, {K[1, 2]}) lies outside the "
            f"{width}x{height} image: does the image size match the camera?"
        )
    check_array(dist, f"{file}: field 'distortion_coefficients'", -MAX_DISTORTION,
                MAX_DISTORTION, error=CalibrationFileError)
    allowed = DISTORTION_MODELS[model]
    if dist.size not in allowed and not (model == "plumb_bob" and dist.size in (4, 8, 12, 14)):
        raise CalibrationFileError(
            f"{file}: {dist.size} distortion coefficients for model {model}, expected {allowed}"
        )
    return CameraModel(width, height, K, dist, model, name)


def _check_focal_lengths(file: Path, width: int, height: int, K: np.ndarray) -> None:
    """fx and fy within FOCAL_SIDE_RANGE times the larger image side, skew at most fx."""
    side = max(width, height)
    lo, hi = (side * factor for factor in FOCAL_SIDE_RANGE)
    for name, value in (("fx", K[0, 0]), ("fy", K[1, 1])):
        if not lo <= value <= hi:
            raise CalibrationFileError(
                f"{file}: field 'camera_matrix' focal length {name} {value:g} px, expected "
                f"{lo:g}..{hi:g} px ({FOCAL_SIDE_RANGE[0]:g}..{FOCAL_SIDE_RANGE[1]:g} x the "
                f"{width}x{height} image's larger side): does the image size match the camera?")
    if abs(K[0, 1]) > K[0, 0]:
        raise CalibrationFileError(
            f"{file}: field 'camera_matrix' skew {K[0, 1]:g} px, expected at most fx "
            f"({K[0, 0]:g} px) in size")


def _load_opencv(file: Path, text: str) -> CameraModel:
    flags = cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_FORMAT_YAML | cv2.FILE_STORAGE_MEMORY
    try:
        storage = cv2.FileStorage(text, flags)
    except (cv2.error, SystemError) as error:  # SystemError wraps a parser error
        reason = str(error).strip().splitlines()[-1][:120]
        raise CalibrationFileError(f"{file}: not a valid OpenCV FileStorage file ({reason})"
                                   ) from None
    try:
        if not storage.isOpened():
            raise CalibrationFileError(f"{file}: OpenCV cannot parse this FileStorage file")

        def node(key: str) -> Any:
            found = storage.getNode(key)
            if found.empty():
                raise CalibrationFileError(f"{file}: missing field '{key}'")
            return found

        def matrix(key: str) -> np.ndarray | None:
            found = node(key)
            return found.mat() if found.isMap() else None

        def integer(key: str) -> Any:
            found = node(key)
            return int(found.real()) if found.isInt() else found.string() or found.real()

        K = matrix("camera_matrix")
        dist = matrix("distortion_coefficients")
        if K is None or K.shape != (3, 3):
            raise CalibrationFileError(f"{file}: field 'camera_matrix' must be a 3x3 matrix")
        if dist is None:
            raise CalibrationFileError(f"{file}: field 'distortion_coefficients' is not a matrix")
        model_node = storage.getNode("distortion_model")
        model = "plumb_bob" if model_node.empty() else model_node.string()
        if model not in DISTORTION_MODELS:
            raise CalibrationFileError(f"{file}: distortion_model {model!r} is unknown")
        name_node = storage.getNode("camera_name")
        name = "camera" if name_node.empty() else name_node.string()
        K = check_array(K, f"{file}: field 'camera_matrix'", error=CalibrationFileError)
        dist = check_array(dist, f"{file}: field 'distortion_coefficients'",
                           error=CalibrationFileError)
        return _camera(file, integer("image_width"), integer("image_height"), K,
                       dist.reshape(-1), model, name)
    except cv2.error as error:
        reason = str(error).strip().splitlines()[-1][:120]
        raise CalibrationFileError(f"{file}: malformed OpenCV FileStorage ({reason})") from None
    finally:
        storage.release()


def camera_ros_bytes(camera: CameraModel) -> bytes:
    """ROS camera_info YAML; floats are written with full precision."""
    P = np.hstack([camera.K, np.zeros((3, 1))])
    doc = {
        "image_width": camera.width,
        "image_height": camera.height,
        "camera_name": camera.name,
        "camera_matrix": {"rows": 3, "cols": 3, "data": camera.K.reshape(-1).tolist()},
        "distortion_model": camera.distortion_model,
        "distortion_coefficients": {
            "rows": 1, "cols": int(camera.dist.size), "data": camera.dist.tolist()
        },
        "rectification_matrix": {"rows": 3, "cols": 3, "data": np.eye(3).reshape(-1).tolist()},
        "projection_matrix": {"rows": 3, "cols": 4, "data": P.reshape(-1).tolist()},
    }
    return yaml.safe_dump(doc, sort_keys=False).encode("utf-8")


def camera_opencv_bytes(camera: CameraModel) -> bytes:
    """OpenCV FileStorage YAML written by cv2.FileStorage itself, so OpenCV reads it back."""
    flags = cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_YAML | cv2.FILE_STORAGE_MEMORY
    storage = cv2.FileStorage(".yaml", flags)
    storage.write("image_width", camera.width)
    storage.write("image_height", camera.height)
    storage.write("camera_name", camera.name)
    storage.write("distortion_model", camera.distortion_model)
    storage.write("camera_matrix", camera.K)
    storage.write("distortion_coefficients", camera.dist.reshape(1, -1))
    return storage.releaseAndGetString().encode("utf-8")


def save_camera_ros(path: str | os.PathLike[str], camera: CameraModel) -> None:
    """Write ROS camera_info YAML (atomically)."""
    atomic_write_bytes(path, camera_ros_bytes(camera))


def save_camera_opencv(path: str | os.PathLike[str], camera: CameraModel) -> None:
    """Write OpenCV FileStorage YAML (atomically)."""
    atomic_write_bytes(path, camera_opencv_bytes(camera))
