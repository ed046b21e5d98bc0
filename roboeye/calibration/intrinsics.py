"""Camera intrinsics by Zhang's method (cv2.calibrateCamera) with bad views named and dropped.

A view is rejected when its pattern was not found, or when its RMS reprojection error is an
outlier (above `outlier_factor` times the median and above `outlier_floor_px`); the camera is
then recalibrated without it. Coverage feedback says which cells of a grid over the image hold
no corner, since corners missing from the edges leave the distortion unconstrained there.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from roboeye.calibration.patterns import PatternView
from roboeye.camera_model import CameraModel
from roboeye.errors import UserError

Array = NDArray[np.float64]

MODEL_FLAGS = {
    "plumb_bob": 0,
    "rational_polynomial": cv2.CALIB_RATIONAL_MODEL,
}
#: Fewest usable views; Zhang needs 3 planes, more make the distortion trustworthy.
MIN_VIEWS = 4
COVERAGE_GRID = (4, 3)  # columns x rows of image cells


@dataclass(frozen=True)
class ViewReport:
    name: str
    n_corners: int
    rms_px: float | None  # None when the pattern was not found
    rejected: str | None  # why it was not used, or None


@dataclass
class IntrinsicsResult:
    camera: CameraModel
    rms_px: float  # overall RMS reprojection error over the kept views
    views: list[ViewReport]
    coverage_counts: NDArray[np.int64]  # (rows, cols) corners per image cell, kept views
    residuals_px: dict[str, Array] = field(default_factory=dict)  # per kept view (N, 2)
    image_points_px: dict[str, Array] = field(default_factory=dict)

    @property
    def rejected(self) -> list[ViewReport]:
        return [view for view in self.views if view.rejected]

    def empty_cells(self) -> list[str]:
        """Image regions without a corner, named like "top-left", "middle-right"."""
        rows, cols = self.coverage_counts.shape
        return [
            _cell_name(r, c, rows, cols)
            for r in range(rows) for c in range(cols) if self.coverage_counts[r, c] == 0
        ]


def _cell_name(r: int, c: int, rows: int, cols: int) -> str:
    vertical = ["top", *["middle"] * (rows - 2), "bottom"][r] if rows > 1 else "middle"
    if cols == 1:
        horizontal = "centre"
    elif c == 0:
        horizontal = "left"
    elif c == cols - 1:
        horizontal = "right"
    else:
        horizontal = "centre-left" if c < cols / 2 else "centre-right"
    return f"{vertical}-{horizontal}"


def coverage_counts(
    image_points: Sequence[Array], width: int, height: int, grid: tuple[int, int] = COVERAGE_GRID
) -> NDArray[np.int64]:
    cols, rows = grid
    counts = np.zeros((rows, cols), dtype=np.int64)
    for points in image_points:
        c = np.clip((points[:, 0] / width * cols).astype(int), 0, cols - 1)
        r = np.clip((points[:, 1] / height * rows).astype(int), 0, rows - 1)
        np.add.at(counts, (r, c), 1)
    return counts


def calibrate_intrinsics(
    views: Sequence[tuple[str, PatternView | None]],
    width: int,
    height: int,
    model: str = "plumb_bob",
    *,
    outlier_factor: float = 3.0,
    outlier_floor_px: float = 1.0,
    min_views: int = MIN_VIEWS,
    name: str = "camera",
) -> IntrinsicsResult:
    """Calibrate from named views (None where the pattern was not found)."""
    if model not in MODEL_FLAGS:
        raise UserError(f"--model {model!r}: expected one of {', '.join(MODEL_FLAGS)}")
    if len({view_name for view_name, _ in views}) != len(views):
        raise ValueError("view names must be unique: they name the views in the report")
    rejected: dict[str, str] = {
        view_name: "pattern not found" for view_name, view in views if view is None
    }
    kept = {view_name: view for view_name, view in views if view is not None}
    while True:
        _require_views(kept, rejected, min_views)
        camera, rms, per_view = _calibrate(kept, width, height, model, name)
        errors = {view_name: _rms(res) for view_name, res in per_view.items()}
        median = float(np.median(list(errors.values())))
        limit = max(outlier_factor * median, outlier_floor_px)
        worst = max(errors, key=errors.__getitem__)
        if errors[worst] <= limit or len(kept) <= min_views:
            break
        rejected[worst] = f"reprojection error {errors[worst]:.2f} px > {limit:.2f} px"
        del kept[worst]
    reports = []
    for view_name, view in views:
        if view is None:
            reports.append(ViewReport(view_name, 0, None, rejected[view_name]))
            continue
        error = errors[view_name] if view_name in errors else _rms_of(camera, view)
        reports.append(ViewReport(view_name, len(view.image_points_px), error,
                                  rejected.get(view_name)))
    points = [view.image_points_px for view in kept.values()]
    return IntrinsicsResult(
        camera, rms, reports, coverage_counts(points, width, height), per_view,
        {view_name: view.image_points_px for view_name, view in kept.items()},
    )


def _require_views(kept: dict[str, PatternView], rejected: dict[str, str], needed: int) -> None:
    if len(kept) >= needed:
        return
    lost = "; ".join(f"{view_name}: {why}" for view_name, why in rejected.items())
    raise UserError(
        f"only {len(kept)} usable view(s), at least {needed} needed"
        + (f" (rejected: {lost})" if lost else "")
    )


def _calibrate(
    kept: dict[str, PatternView], width: int, height: int, model: str, name: str
) -> tuple[CameraModel, float, dict[str, Array]]:
    object_points = [v.object_points_m.astype(np.float32) for v in kept.values()]
    image_points = [v.image_points_px.astype(np.float32).reshape(-1, 1, 2) for v in kept.values()]
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
        object_points, image_points, (width, height), None, None,
        flags=MODEL_FLAGS[model], criteria=criteria,
    )
    n_coefficients = 8 if model == "rational_polynomial" else 5
    camera = CameraModel(width, height, K, np.asarray(dist).reshape(-1)[:n_coefficients],
                         model, name)
    residuals = {}
    for (view_name, view), rvec, tvec in zip(kept.items(), rvecs, tvecs, strict=True):
        projected, _ = cv2.projectPoints(view.object_points_m, rvec, tvec, K, dist)
        residuals[view_name] = projected.reshape(-1, 2) - view.image_points_px
    return camera, float(rms), residuals


def _rms(residuals: Array) -> float:
    return float(np.sqrt(np.mean(np.sum(residuals**2, axis=1))))


def _rms_of(camera: CameraModel, view: PatternView) -> float:
    """Error of a rejected view under the final camera (its own best pose)."""
    ok, rvec, tvec = cv2.solvePnP(view.object_points_m, view.image_points_px, camera.K,
                                  camera.dist)
    if not ok:
        return float("nan")
    projected, _ = cv2.projectPoints(view.object_points_m, rvec, tvec, camera.K, camera.dist)
    return _rms(projected.reshape(-1, 2) - view.image_points_px)
