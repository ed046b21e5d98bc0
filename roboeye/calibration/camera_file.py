"""Camera files: ROS camera_info YAML and OpenCV FileStorage YAML, both read and written.

ROS files are parsed with PyYAML (OpenCV's FileNode.mat() cannot read their matrices, which
have no `dt`); OpenCV files go through cv2.FileStorage so OpenCV itself reads what we write.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from roboeye.camera_model import DISTORTION_MODELS, CameraModel
from roboeye.errors import CalibrationFileError
from roboeye.fileio import atomic_write_bytes, atomic_write_text

OPENCV_HEADER_PREFIX = "%YAML"


def load_camera(path: str | os.PathLike[str]) -> CameraModel:
    """Read a ROS camera_info or OpenCV FileStorage YAML file (detected from its content)."""
    file = Path(path)
    try:
        text = file.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CalibrationFileError(f"{file}: camera file not found") from None
    except (OSError, UnicodeDecodeError) as error:
        raise CalibrationFileError(f"{file}: cannot read camera file ({error})") from None
    if text.lstrip().startswith(OPENCV_HEADER_PREFIX) or "!!opencv-matrix" in text:
        return _load_opencv(file)
    return _load_ros(file, text)


def _matrix(file: Path, node: Any, key: str, shape: tuple[int, int] | None) -> np.ndarray:
    if not isinstance(node, dict) or "data" not in node:
        raise CalibrationFileError(f"{file}: field '{key}' must be a mapping with 'data'")
    try:
        data = np.asarray(node["data"], dtype=float)
        rows, cols = int(node.get("rows", 1)), int(node.get("cols", data.size))
    except (TypeError, ValueError):
        raise CalibrationFileError(f"{file}: field '{key}' has non-numeric entries") from None
    if data.size != rows * cols:
        raise CalibrationFileError(
            f"{file}: field '{key}' has {data.size} values, rows x cols = {rows * cols}"
        )
    if shape is not None and (rows, cols) != shape:
        raise CalibrationFileError(f"{file}: field '{key}' is {rows}x{cols}, expected {shape}")
    if not np.all(np.isfinite(data)):
        raise CalibrationFileError(f"{file}: field '{key}' has non-finite values")
    return data.reshape(rows, cols)


def _load_ros(file: Path, text: str) -> CameraModel:
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as error:
        where = getattr(error, "problem_mark", None)
        line = f" at line {where.line + 1}" if where is not None else ""
        message = f"{file}: not valid YAML{line} (truncated or corrupted?)"
        raise CalibrationFileError(message) from None
    if not isinstance(doc, dict):
        raise CalibrationFileError(f"{file}: expected a ROS camera_info mapping")
    for key in ("image_width", "image_height", "camera_matrix", "distortion_coefficients"):
        if key not in doc:
            raise CalibrationFileError(f"{file}: missing field '{key}'")
    model = doc.get("distortion_model", "plumb_bob")
    if model not in DISTORTION_MODELS:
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
    if not (isinstance(width, int) and isinstance(height, int) and width > 0 and height > 0):
        raise CalibrationFileError(
            f"{file}: image size {width}x{height}, expected positive integers"
        )
    if K[0, 0] <= 0 or K[1, 1] <= 0 or K[2, 2] != 1.0:
        raise CalibrationFileError(f"{file}: camera_matrix {K.tolist()} is not a camera matrix")
    if not (0 <= K[0, 2] < width and 0 <= K[1, 2] < height):
        raise CalibrationFileError(
            f"{file}: principal point ({K[0, 2]}, {K[1, 2]}) lies outside the "
            f"{width}x{height} image: does the image size match the camera?"
        )
    allowed = DISTORTION_MODELS[model]
    if dist.size not in allowed and not (model == "plumb_bob" and dist.size in (4, 8, 12, 14)):
        raise CalibrationFileError(
            f"{file}: {dist.size} distortion coefficients for model {model}, expected {allowed}"
        )
    return CameraModel(width, height, K, dist, model, name)


def _load_opencv(file: Path) -> CameraModel:
    storage = cv2.FileStorage(str(file), cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_FORMAT_YAML)
    try:
        if not storage.isOpened():
            raise CalibrationFileError(f"{file}: OpenCV cannot parse this FileStorage file")

        def node(key: str) -> Any:
            found = storage.getNode(key)
            if found.empty():
                raise CalibrationFileError(f"{file}: missing field '{key}'")
            return found

        K = node("camera_matrix").mat()
        dist = node("distortion_coefficients").mat()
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
        width = int(node("image_width").real())
        height = int(node("image_height").real())
        return _camera(file, width, height, K.astype(float), dist.reshape(-1).astype(float),
                       model, name)
    finally:
        storage.release()


def save_camera_ros(path: str | os.PathLike[str], camera: CameraModel) -> None:
    """Write ROS camera_info YAML (atomically); floats are written with full precision."""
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
    atomic_write_text(path, yaml.safe_dump(doc, sort_keys=False))


def save_camera_opencv(path: str | os.PathLike[str], camera: CameraModel) -> None:
    """Write OpenCV FileStorage YAML through cv2.FileStorage itself (atomically)."""
    target = Path(path)
    with tempfile.TemporaryDirectory() as tmp:
        scratch = Path(tmp) / "camera.yaml"
        flags = cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_YAML
        storage = cv2.FileStorage(str(scratch), flags)
        storage.write("image_width", camera.width)
        storage.write("image_height", camera.height)
        storage.write("camera_name", camera.name)
        storage.write("distortion_model", camera.distortion_model)
        storage.write("camera_matrix", camera.K)
        storage.write("distortion_coefficients", camera.dist.reshape(1, -1))
        storage.release()
        atomic_write_bytes(target, scratch.read_bytes())
