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


def load_marker_layout(path: str | os.PathLike[str]) -> MarkerLayout:
    """Read LAYOUT.toml: `dictionary`, then one `[[markers]]` table per marker with `id`,
    `length_mm`, `position_mm` = [x, y, z] of its centre in the world frame and optionally
    `rpy_deg` = [roll, pitch, yaw] (default [0, 0, 0]: lying on the table, face up)."""
    file = Path(path)
    doc = load_document(file, "marker layout", parse_toml, error=CalibrationFileError)
    dictionary = doc.get("dictionary")
    if not isinstance(dictionary, str):
        raise CalibrationFileError(f"{file}: missing string field 'dictionary'")
    entries = doc.get("markers")
    if not isinstance(entries, list) or not entries:
        raise CalibrationFileError(f"{file}: expected at least one [[markers]] table")
    markers: dict[int, LayoutMarker] = {}
    for index, entry in enumerate(entries):
        marker = _layout_marker(file, index, entry)
        if marker.marker_id in markers:
            raise CalibrationFileError(f"{file}: marker id {marker.marker_id} listed twice")
        markers[marker.marker_id] = marker
    return MarkerLayout(dictionary, markers)


def _layout_marker(file: Path, index: int, entry: Mapping[str, object]) -> LayoutMarker:
    where = f"{file}: markers[{index}]"
    try:
        marker_id = entry["id"]
        length_mm = float(entry["length_mm"])  # type: ignore[arg-type]
        position_mm = np.asarray(entry["position_mm"], dtype=float)
        rpy_deg = np.asarray(entry.get("rpy_deg", [0.0, 0.0, 0.0]), dtype=float)
    except KeyError as missing:
        raise CalibrationFileError(f"{where}: missing field {missing}") from None
    except (TypeError, ValueError):
        raise CalibrationFileError(f"{where}: fields must be numbers / number lists") from None
    if not isinstance(marker_id, int) or marker_id < 0:
        raise CalibrationFileError(f"{where}: id {marker_id!r}, expected an integer >= 0")
    if not length_mm > 0:
        raise CalibrationFileError(f"{where}: length_mm {length_mm}, expected > 0")
    if position_mm.shape != (3,) or rpy_deg.shape != (3,):
        raise CalibrationFileError(f"{where}: position_mm and rpy_deg need 3 numbers each")
    R = rpy_to_matrix(*np.radians(rpy_deg))
    return LayoutMarker(marker_id, length_mm / 1e3, make_transform(R, position_mm / 1e3))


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
    return T
