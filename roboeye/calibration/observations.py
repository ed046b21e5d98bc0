"""The observations file of `roboeye calibrate robot` / `joint-offsets` (JSON).

    {
      "mount": "fixed",                 # "fixed" camera + marker on the gripper (default),
                                        # or "wrist" camera + marker fixed in the world
      "marker": {"dictionary": "DICT_4X4_50", "id": 7, "length_mm": 40},
      "poses": [
        {"servo_deg": [90, 80, 100, 95, 90], "image": "pose_00.png"},
        {"joints_deg": [0, -10, 10, 5, 0],
         "corners_px": [[812.4, 400.1], [860.2, 398.7], [861.0, 446.3], [811.9, 447.5]]}
      ]
    }

Per pose: the joint readings as servo degrees (what the firmware reports; converted with the
robot profile) or as DH joint angles in degrees, and either an image (path relative to the
file) in which the marker is detected, or the marker's four corners TL, TR, BR, BL in pixels.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from roboeye.calibration.patterns import detect_markers, square_corners
from roboeye.calibration.robot_camera import PoseObservation
from roboeye.errors import CalibrationFileError
from roboeye.profiles import RobotProfile, servo_deg_to_joints
from roboeye.validation.documents import load_document, parse_json
from roboeye.validation.images import read_image
from roboeye.validation.numbers import check_array, check_integer, check_number

#: A hand-eye calibration uses tens of poses; thousands are a mistake (and take minutes).
MAX_POSES = 1000
MAX_FILE_BYTES = 16 * 1024 * 1024
MAX_JOINT_DEG = 720.0
MAX_PIXEL = 1e5


@dataclass(frozen=True)
class ObservationSet:
    mount: str
    dictionary: str
    marker_id: int
    marker_length_m: float
    observations: list[PoseObservation]
    skipped: list[str]  # poses whose marker was not found, with the reason


def load_observations(
    path: str | os.PathLike[str],
    profile: RobotProfile,
    image_size: tuple[int, int],
    detect: Callable[[np.ndarray, str], dict[int, np.ndarray]] = detect_markers,
) -> ObservationSet:
    """Parse the file, detect the marker in its images and convert the joint readings."""
    file = Path(path)
    doc = load_document(file, "observations file", parse_json, max_bytes=MAX_FILE_BYTES,
                        error=CalibrationFileError)
    if not isinstance(doc, dict):
        raise CalibrationFileError(f"{file}: expected a JSON object")
    mount = doc.get("mount", "fixed")
    if mount not in ("fixed", "wrist"):
        raise CalibrationFileError(f"{file}: mount {mount!r}, expected 'fixed' or 'wrist'")
    marker = doc.get("marker")
    if not isinstance(marker, dict) or not {"dictionary", "id", "length_mm"} <= marker.keys():
        raise CalibrationFileError(f"{file}: field 'marker' needs dictionary, id and length_mm")
    dictionary = str(marker["dictionary"])
    marker_id = check_integer(marker["id"], f"{file}: field 'marker.id'", 0, 100_000,
                              error=CalibrationFileError)
    length_m = check_number(marker["length_mm"], f"{file}: field 'marker.length_mm'", 1.0,
                            2000.0, error=CalibrationFileError) / 1e3
    poses = doc.get("poses")
    if not isinstance(poses, list) or not 0 < len(poses) <= MAX_POSES:
        raise CalibrationFileError(
            f"{file}: field 'poses' must be a list of 1..{MAX_POSES} poses"
        )
    corners_marker = square_corners(length_m)
    observations, skipped = [], []
    for index, pose in enumerate(poses):
        where = f"{file}: poses[{index}]"
        joints = _joints(where, pose, profile)
        pixels = _corners(where, file.parent, pose, dictionary, marker_id, image_size, detect)
        if isinstance(pixels, str):
            skipped.append(f"poses[{index}]: {pixels}")
            continue
        observations.append(PoseObservation(joints, corners_marker, pixels))
    return ObservationSet(mount, dictionary, marker_id, length_m, observations, skipped)


def _joints(where: str, pose: object, profile: RobotProfile) -> np.ndarray:
    if not isinstance(pose, dict):
        raise CalibrationFileError(f"{where}: expected an object")
    key = "servo_deg" if "servo_deg" in pose else "joints_deg"
    if key not in pose:
        raise CalibrationFileError(f"{where}: needs 'servo_deg' or 'joints_deg'")
    values = check_array(pose[key], f"{where}: '{key}'", -MAX_JOINT_DEG, MAX_JOINT_DEG,
                         error=CalibrationFileError)
    if values.shape != (profile.n_joints,):
        raise CalibrationFileError(
            f"{where}: '{key}' has {values.size} values, robot {profile.name} has "
            f"{profile.n_joints} joints"
        )
    return servo_deg_to_joints(profile, values) if key == "servo_deg" else np.radians(values)


def _corners(
    where: str, base: Path, pose: dict, dictionary: str, marker_id: int,
    image_size: tuple[int, int], detect: Callable[[np.ndarray, str], dict[int, np.ndarray]],
) -> np.ndarray | str:
    if "corners_px" in pose:
        corners = check_array(pose["corners_px"], f"{where}: corners_px", -MAX_PIXEL, MAX_PIXEL,
                              error=CalibrationFileError)
        if corners.shape != (4, 2):
            raise CalibrationFileError(f"{where}: corners_px must be 4 [x, y] pairs")
        return corners
    if "image" not in pose:
        raise CalibrationFileError(f"{where}: needs 'image' or 'corners_px'")
    image_path = base / str(pose["image"])
    image = read_image(image_path, error=CalibrationFileError)
    if (image.shape[1], image.shape[0]) != image_size:
        raise CalibrationFileError(
            f"{image_path}: image is {image.shape[1]}x{image.shape[0]}, the camera file says "
            f"{image_size[0]}x{image_size[1]}"
        )
    found = detect(image, dictionary)
    if marker_id not in found:
        return f"marker {marker_id} not found in {image_path.name}"
    return found[marker_id]
