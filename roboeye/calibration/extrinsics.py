"""Camera extrinsics: T_cam_world by PnP with Levenberg-Marquardt refinement.

The world frame comes from a calibration board (RoboEye VI-B, Visarm: the board frame of
`patterns`) or from markers lying at known world poses listed in a layout file (Armlab's
AprilTags). Either way the result is T_cam_world and its RMS reprojection error.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from roboeye.calibration.patterns import square_corners
from roboeye.camera_model import CameraModel
from roboeye.errors import CalibrationFileError, UserError
from roboeye.geometry import (
    make_transform,
    rpy_to_matrix,
    transform_from_rvec_tvec,
    transform_points,
    transform_to_rvec_tvec,
)
from roboeye.validation.documents import load_document, parse_toml
from roboeye.validation.numbers import check_array, check_integer, check_number

Array = NDArray[np.float64]


@dataclass(frozen=True)
class PnPResult:
    T_cam_world: Array
    rms_px: float
    residuals_px: Array  # (N, 2) projected - observed


def solve_pnp_refined(
    camera: CameraModel, points_world: ArrayLike, pixels: ArrayLike
) -> PnPResult:
    """T_cam_world from >= 4 world points and their distorted pixels, refined by LM."""
    obj = np.asarray(points_world, dtype=float).reshape(-1, 3)
    img = np.asarray(pixels, dtype=float).reshape(-1, 2)
    if len(obj) < 4:
        raise UserError(f"PnP needs at least 4 points, got {len(obj)}")
    planar = np.ptp(obj[:, 2]) < 1e-9
    # IPPE suits planar targets but returns NaN on some exact (noise-free) inputs: SQPnP then.
    methods = (cv2.SOLVEPNP_IPPE, cv2.SOLVEPNP_SQPNP) if planar else (cv2.SOLVEPNP_SQPNP,)
    for flags in methods:
        ok, rvec, tvec = cv2.solvePnP(obj, img, camera.K, camera.dist, flags=flags)
        if ok and np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec)):
            break
    else:
        raise UserError("PnP failed: the points are degenerate (collinear?)")
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-12)
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, camera.K, camera.dist, rvec, tvec, criteria)
    T_cam_world = transform_from_rvec_tvec(rvec.reshape(3), tvec.reshape(3))
    residuals = camera.project_points(transform_points(T_cam_world, obj)) - img
    rms = float(np.sqrt(np.mean(np.sum(residuals**2, axis=1))))
    return PnPResult(T_cam_world, rms, residuals)


# ----------------------------------------------------------------------------- marker layout
@dataclass(frozen=True)
class LayoutMarker:
    marker_id: int
    length_m: float
    T_world_marker: Array

    def corners_world(self) -> Array:
        """(4, 3) corners TL, TR, BR, BL (marker frame: x right, y up, z out of the face)."""
        return transform_points(self.T_world_marker, square_corners(self.length_m))


@dataclass(frozen=True)
class MarkerLayout:
    dictionary: str
    markers: dict[int, LayoutMarker]


#: Bounds of a layout a real table carries (README, LAYOUT.toml): beyond them a value is a
#: typo or corruption, refused with the file and the marker rather than deep inside PnP.
MAX_LAYOUT_POSITION_MM = 10_000.0  # |x|, |y|, |z|: 10 m from the world origin
MAX_LAYOUT_LENGTH_MM = 1_000.0
MAX_LAYOUT_ANGLE_DEG = 360.0
#: Largest translation of a calibration transform: a camera, a robot and a table in one cell.
MAX_TRANSFORM_M = 10.0


def load_marker_layout(path: str | os.PathLike[str]) -> MarkerLayout:
    """Read LAYOUT.toml: `dictionary`, then one `[[markers]]` table per marker with `id`,
    `length_mm`, `position_mm` = [x, y, z] of its centre in the world frame and optionally
    `rpy_deg` = [roll, pitch, yaw] (default [0, 0, 0]: lying on the table, face up).

    Ids are the dictionary's (0..size - 1) and unique; lengths at most 1 m, positions within
    10 m, angles within 360 degrees; two markers' centres are at least the smaller one's
    length apart (closer, printed markers would overlap)."""
    file = Path(path)
    doc = load_document(file, "marker layout", parse_toml, error=CalibrationFileError)
    dictionary = doc.get("dictionary")
    if not isinstance(dictionary, str):
        raise CalibrationFileError(f"{file}: missing string field 'dictionary'")
    size = _dictionary_size(file, dictionary)
    entries = doc.get("markers")
    if not isinstance(entries, list) or not entries:
        raise CalibrationFileError(f"{file}: expected at least one [[markers]] table")
    markers: dict[int, LayoutMarker] = {}
    for index, entry in enumerate(entries):
        marker = _layout_marker(file, index, entry, size)
        if marker.marker_id in markers:
            raise CalibrationFileError(f"{file}: marker id {marker.marker_id} listed twice")
        markers[marker.marker_id] = marker
    _check_apart(file, list(markers.values()))
    return MarkerLayout(dictionary, markers)


def _dictionary_size(file: Path, dictionary: str) -> int:
    from roboeye.vision.dictionary import load_dictionary

    try:
        return len(load_dictionary(dictionary))
    except UserError as error:
        raise CalibrationFileError(f"{file}: its dictionary {dictionary!r}: {error}") from None


def _layout_marker(
    file: Path, index: int, entry: object, dictionary_size: int
) -> LayoutMarker:
    where = f"{file}: markers[{index}]"
    if not isinstance(entry, Mapping):
        raise CalibrationFileError(f"{where}: expected a [[markers]] table")
    for key in ("id", "length_mm", "position_mm"):
        if key not in entry:
            raise CalibrationFileError(f"{where}: missing field '{key}'")
    marker_id = entry["id"]
    if isinstance(marker_id, int) and not isinstance(marker_id, bool) and (
            not 0 <= marker_id < dictionary_size):
        raise CalibrationFileError(f"{file}: marker id = {marker_id} (markers[{index}]): "
                                   f"expected an id of its dictionary (0..{dictionary_size - 1})")
    check_integer(marker_id, f"{where}: id", 0, dictionary_size - 1, error=CalibrationFileError)
    length_mm = check_number(entry["length_mm"], f"{where}: length_mm", 0.0,
                             MAX_LAYOUT_LENGTH_MM, positive=True, error=CalibrationFileError)
    position_mm = _triple(f"{where}: position_mm", entry["position_mm"], MAX_LAYOUT_POSITION_MM)
    rpy_deg = _triple(f"{where}: rpy_deg", entry.get("rpy_deg", [0.0, 0.0, 0.0]),
                      MAX_LAYOUT_ANGLE_DEG)
    R = rpy_to_matrix(*np.radians(rpy_deg))
    return LayoutMarker(marker_id, length_mm / 1e3, make_transform(R, position_mm / 1e3))


def _triple(where: str, value: object, bound: float) -> Array:
    array = check_array(value, where, -bound, bound, error=CalibrationFileError)
    if array.shape != (3,):
        raise CalibrationFileError(f"{where}: expected 3 numbers, got {array.size}")
    return array


def _check_apart(file: Path, markers: list[LayoutMarker]) -> None:
    """Two markers whose centres are closer than the smaller one's length overlap."""
    centres = np.array([m.T_world_marker[:3, 3] for m in markers])
    lengths = np.array([m.length_m for m in markers])
    for i in range(len(markers) - 1):
        distance = np.linalg.norm(centres[i + 1:] - centres[i], axis=1)
        close = np.flatnonzero(distance < np.minimum(lengths[i + 1:], lengths[i]) - 1e-9)
        if close.size:
            j = i + 1 + int(close[0])
            raise CalibrationFileError(
                f"{file}: markers {markers[i].marker_id} and {markers[j].marker_id}: centres "
                f"{distance[close[0]] * 1e3:g} mm apart, less than a marker length "
                f"({min(lengths[i], lengths[j]) * 1e3:g} mm): they would overlap")


def extrinsics_from_markers(
    camera: CameraModel, layout: MarkerLayout, corners_px_by_id: Mapping[int, ArrayLike]
) -> tuple[PnPResult, list[int]]:
    """PnP on the corners of the detected layout markers; returns the result and ids used."""
    used = sorted(set(corners_px_by_id) & set(layout.markers))
    if not used:
        raise UserError(
            f"none of the layout markers {sorted(layout.markers)} was detected "
            f"(detected: {sorted(corners_px_by_id)})"
        )
    obj = np.vstack([layout.markers[i].corners_world() for i in used])
    img = np.vstack([np.asarray(corners_px_by_id[i], dtype=float).reshape(4, 2) for i in used])
    return solve_pnp_refined(camera, obj, img), used


# ----------------------------------------------------------------------------- file
@dataclass(frozen=True)
class Extrinsics:
    T_cam_world: Array
    reprojection_error_px: float
    n_points: int
    image_width: int
    image_height: int
    source: str  # what defined the world frame, for people


def extrinsics_to_dict(ext: Extrinsics) -> dict[str, object]:
    rvec, tvec = transform_to_rvec_tvec(ext.T_cam_world)
    return {
        "T_cam_world": [[float(v) for v in row] for row in ext.T_cam_world],
        "rvec": rvec.tolist(),
        "tvec_m": tvec.tolist(),
        "reprojection_error_px": float(ext.reprojection_error_px),
        "n_points": int(ext.n_points),
        "image_width": int(ext.image_width),
        "image_height": int(ext.image_height),
        "source": ext.source,
    }


def extrinsics_from_dict(file: Path, doc: object) -> Extrinsics:
    if not isinstance(doc, dict):
        raise CalibrationFileError(f"{file}: expected a mapping with T_cam_world")
    for key in ("T_cam_world", "reprojection_error_px", "image_width", "image_height"):
        if key not in doc:
            raise CalibrationFileError(f"{file}: missing field '{key}'")
    T = rigid_transform_field(file, doc["T_cam_world"], "T_cam_world")
    check_in_front(file, T, "T_cam_world")
    width, height = doc["image_width"], doc["image_height"]
    if not (isinstance(width, int) and isinstance(height, int) and width > 0 and height > 0):
        raise CalibrationFileError(f"{file}: image size {width}x{height}, expected positive ints")
    try:
        error = float(doc["reprojection_error_px"])
        n_points = int(doc.get("n_points", 0))
    except (TypeError, ValueError):
        raise CalibrationFileError(f"{file}: reprojection_error_px must be a number") from None
    return Extrinsics(T, error, n_points, width, height, str(doc.get("source", "")))


def rigid_transform_field(file: Path, value: object, key: str) -> Array:
    """A 4x4 rigid transform from a file field, or a CalibrationFileError naming the field."""
    try:
        T = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise CalibrationFileError(f"{file}: field '{key}' must be a 4x4 number matrix") from None
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise CalibrationFileError(f"{file}: field '{key}' must be a finite 4x4 matrix")
    R = T[:3, :3]
    if (not np.allclose(T[3], [0, 0, 0, 1]) or not np.allclose(R.T @ R, np.eye(3), atol=1e-6)
            or np.linalg.det(R) < 0):
        raise CalibrationFileError(f"{file}: field '{key}' is not a rigid transform")
    farthest = float(np.max(np.abs(T[:3, 3])))
    if farthest > MAX_TRANSFORM_M:
        raise CalibrationFileError(f"{file}: field '{key}' moves {farthest:g} m along an axis, "
                                   f"expected at most {MAX_TRANSFORM_M:g} m (a table-top cell)")
    return T


def check_in_front(file: Path, T_cam_world: Array, key: str) -> None:
    """Refuse a camera pose that puts the world origin (on the table) behind the camera: the
    camera sees the table, so a transform saved inverted (T_world_cam) or with its sign
    flipped would put every detection on the wrong side."""
    depth = float(T_cam_world[2, 3])
    if not depth > 0:
        raise CalibrationFileError(
            f"{file}: field '{key}' puts the world origin (the table) {depth:g} m along the "
            "optical axis, behind the camera: expected in front (> 0); was the inverse "
            "(T_world_cam) saved?")
