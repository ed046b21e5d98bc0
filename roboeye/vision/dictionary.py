"""Marker dictionaries: every OpenCV predefined one by name, and custom ones from a JSON file.

A dictionary is a set of square bit matrices (the data cells inside the one-cell black
border; bit 1 = white cell, row 0 = the top row of the printed marker, as OpenCV/ArUco).

Custom dictionary file (JSON, UTF-8)::

    {
      "name": "roboeye-7x7",                 # optional, defaults to the file stem
      "marker_size": 7,                        # data cells per side (border not included)
      "max_correction_bits": 2,                # optional; default (min distance - 1) // 2
      "markers": [                             # marker id = position in this list
        ["1011001", "0100110", ...],           # marker_size strings of marker_size 0/1
        ...
      ]
    }
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from roboeye.errors import UserError
from roboeye.validation.documents import load_document, parse_json

#: Most markers a dictionary file may hold (OpenCV's largest predefined one has 2320).
MAX_FILE_MARKERS = 4096

#: OpenCV's predefined dictionaries, by the name of their cv2.aruco constant.
PREDEFINED_NAMES: tuple[str, ...] = (
    *(f"DICT_{n}X{n}_{k}" for n in (4, 5, 6, 7) for k in (50, 100, 250, 1000)),
    "DICT_ARUCO_ORIGINAL",
    "DICT_APRILTAG_16h5",
    "DICT_APRILTAG_25h9",
    "DICT_APRILTAG_36h10",
    "DICT_APRILTAG_36h11",
    "DICT_ARUCO_MIP_36h12",
)


@dataclass(frozen=True)
class Dictionary:
    """A marker dictionary: `bits[i]` is marker i's (n, n) data matrix (1 = white)."""

    name: str
    bits: NDArray[np.uint8]
    max_correction_bits: int
    #: (N * 4, n * n) flattened codes of every marker seen under rotations k = 0..3, where
    #: rotation k means the observed grid equals np.rot90(bits[i], k).
    rotated_codes: NDArray[np.uint8] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        bits = np.asarray(self.bits, dtype=np.uint8)
        if bits.ndim != 3 or bits.shape[1] != bits.shape[2] or bits.shape[0] == 0:
            raise ValueError(f"dictionary {self.name}: bits must be (N, n, n), got {bits.shape}")
        object.__setattr__(self, "bits", bits)
        codes = np.stack([np.rot90(bits, k, axes=(1, 2)) for k in range(4)], axis=1)
        object.__setattr__(self, "rotated_codes", codes.reshape(len(bits) * 4, -1))

    @property
    def marker_size(self) -> int:
        """Data cells per side, without the border."""
        return int(self.bits.shape[1])

    def __len__(self) -> int:
        return int(self.bits.shape[0])

    def marker_image(self, marker_id: int, cell_px: int = 1) -> NDArray[np.uint8]:
        """The marker with its black border, `cell_px` pixels per cell, no white margin."""
        n = self.marker_size
        grid = np.zeros((n + 2, n + 2), dtype=np.uint8)
        grid[1:-1, 1:-1] = self.bits[marker_id] * 255
        return np.kron(grid, np.ones((cell_px, cell_px), dtype=np.uint8))

    def match(self, grids: NDArray[np.uint8]) -> tuple[NDArray, NDArray, NDArray]:
        """Best (marker id, rotation k, Hamming distance) for each (n, n) observed grid."""
        flat = np.asarray(grids, dtype=np.uint8).reshape(len(grids), 1, -1)
        distances = np.count_nonzero(flat != self.rotated_codes[None], axis=2)
        best = np.argmin(distances, axis=1)
        return best // 4, best % 4, distances[np.arange(len(grids)), best]


def minimum_distance(bits: NDArray[np.uint8]) -> int:
    """Smallest Hamming distance between two markers under any rotation, or a marker and
    its own rotations (what limits error correction)."""
    n_markers = len(bits)
    flat = bits.reshape(n_markers, -1).astype(np.int16)
    best = bits.shape[1] ** 2
    rotations = [np.rot90(bits, k, axes=(1, 2)).reshape(n_markers, -1) for k in range(4)]
    for k, rotated in enumerate(rotations):
        d = np.count_nonzero(flat[:, None, :] != rotated[None, :, :], axis=2)
        if k == 0:
            d[np.arange(n_markers), np.arange(n_markers)] = best
        best = min(best, int(d.min()))
    return best


@cache
def _predefined(name: str) -> Dictionary:
    import cv2

    cv_dict = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
    n = int(cv_dict.markerSize)
    bits = np.empty((len(cv_dict.bytesList), n, n), dtype=np.uint8)
    for i in range(len(bits)):
        image = cv_dict.generateImageMarker(i, n + 2, borderBits=1)
        bits[i] = image[1:-1, 1:-1] > 127
    return Dictionary(name, bits, int(cv_dict.maxCorrectionBits))


def _from_file(path: Path) -> Dictionary:
    doc = load_document(path, "dictionary file", parse_json)
    if not isinstance(doc, dict) or "markers" not in doc or "marker_size" not in doc:
        raise UserError(f"{path}: expected a JSON object with 'marker_size' and 'markers'")
    n = doc["marker_size"]
    if not isinstance(n, int) or not 2 <= n <= 16:
        raise UserError(f"{path}: 'marker_size' must be an integer 2..16, got {n!r}")
    markers = doc["markers"]
    if not isinstance(markers, list) or not 0 < len(markers) <= MAX_FILE_MARKERS:
        raise UserError(f"{path}: 'markers' must be a list of 1..{MAX_FILE_MARKERS} markers")
    bits = np.zeros((len(markers), n, n), dtype=np.uint8)
    for i, rows in enumerate(markers):
        if (
            not isinstance(rows, list)
            or len(rows) != n
            or not all(isinstance(r, str) and len(r) == n and set(r) <= {"0", "1"} for r in rows)
        ):
            raise UserError(f"{path}: markers[{i}] must be {n} strings of {n} characters '0'/'1'")
        bits[i] = [[c == "1" for c in row] for row in rows]
    min_dist = minimum_distance(bits)
    if min_dist == 0:
        raise UserError(f"{path}: two markers (or a marker and its rotation) are identical")
    correction = doc.get("max_correction_bits", (min_dist - 1) // 2)
    if not isinstance(correction, int) or correction < 0:
        raise UserError(f"{path}: 'max_correction_bits' must be a non-negative integer")
    return Dictionary(str(doc.get("name", path.stem)), bits, correction)


def load_dictionary(name_or_path: str | os.PathLike[str] | Dictionary) -> Dictionary:
    """A predefined dictionary by name (`DICT_4X4_50`, `DICT_APRILTAG_36h11`, ...; the
    `DICT_` prefix and case are optional) or a custom one from a JSON file."""
    if isinstance(name_or_path, Dictionary):
        return name_or_path
    text = os.fspath(name_or_path)
    key = text.upper()
    if not key.startswith("DICT_"):
        key = "DICT_" + key
    for name in PREDEFINED_NAMES:
        if name.upper() == key:
            return _predefined(name)
    path = Path(text)
    if path.suffix.lower() == ".json" or path.exists():
        if not path.is_file():
            raise UserError(f"{path}: dictionary file not found")
        return _from_file(path)
    raise UserError(
        f"unknown dictionary {text!r}: expected one of {', '.join(PREDEFINED_NAMES)} "
        "or the path of a JSON dictionary file"
    )
