"""Fixtures for the vision tests: the rendered sample (exact corners and poses) and the real
AprilTag photos (reference corners from the AprilTag library)."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

from roboeye.calibration.camera_file import load_camera
from roboeye.camera_model import CameraModel

DATA = Path(__file__).parent.parent / "data"
SAMPLE = DATA / "rendered-sample"
PHOTOS = DATA / "apriltag-photos"


@dataclass
class SampleImage:
    path: Path
    gray: np.ndarray
    markers: dict[int, dict]  # id -> gt entry (length, corners, rvec, tvec, position_world)
    T_cam_world: np.ndarray

    @property
    def lengths(self) -> dict[int, float]:
        """Marker lengths of this image (an id may have another length elsewhere)."""
        return {i: m["length"] for i, m in self.markers.items()}


@dataclass
class Sample:
    camera: CameraModel
    dictionary: str
    images: list[SampleImage]


@pytest.fixture(scope="session")
def sample() -> Sample:
    gt = json.loads((SAMPLE / "gt.json").read_text())
    images = [
        SampleImage(
            SAMPLE / im["file"],
            cv2.imread(str(SAMPLE / im["file"]), cv2.IMREAD_GRAYSCALE),
            {m["id"]: m for m in im["markers"]},
            np.array(im["T_cam_world"]),
        )
        for im in gt["images"]
    ]
    return Sample(load_camera(SAMPLE / gt["camera"]), gt["dictionary"], images)


def read_reference_corners(path: Path) -> list[tuple[int, np.ndarray]]:
    """AprilTag's `id, (x y), (x y), (x y), (x y)` lines."""
    out = []
    for line in path.read_text().splitlines():
        numbers = [float(x) for x in re.findall(r"-?\d+(?:\.\d+)?", line)]
        if numbers:
            out.append((int(numbers[0]), np.array(numbers[1:9]).reshape(4, 2)))
    return out


@pytest.fixture(scope="session")
def photos() -> list[tuple[Path, np.ndarray, list[tuple[int, np.ndarray]]]]:
    return [
        (jpg, cv2.imread(str(jpg)), read_reference_corners(jpg.with_suffix(".txt")))
        for jpg in sorted(PHOTOS.glob("*.jpg"))
    ]
