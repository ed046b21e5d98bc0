"""Reading `roboeye detect --json` lines (plus the capture time "t") for the offline tracker.

The format is issue #4's: {"image", "markers": [{"id", "corners", "rvec", "tvec",
"reprojection_error_px"}], "timing_ms"} with "t" in seconds added. A marker may also carry
"alternative": {"rvec", "tvec", "reprojection_error_px"} (the other planar solution).
Markers without "rvec"/"tvec" (detected without a camera) are valid and simply not tracked.

Every value is bounded by what a detector can give: "t" in 0..1e10 s (a Unix time before the
year 2286), ids 0..4095 (the largest dictionary file), corners 0..16384 px enclosing at least
1 px^2, rvec components within a turn (2 pi), tvec within 100 m and in front of the camera
(z > 0), reprojection errors 0..1e6 px; a negative or overflowing value is an error naming
the field.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from roboeye.errors import UserError
from roboeye.validation.documents import parse_json
from roboeye.validation.numbers import check_array, check_number
from roboeye.vision.detector import MarkerDetection

#: Bound of a reprojection error (pixels): larger is corruption.
MAX_ABS_VALUE = 1e6
#: Bounds of the other values (module docstring): beyond them a value would overflow the
#: filter to NaN, or is a sign error (a time, an id or a distance below 0).
MAX_TIME_S = 1e10
MAX_MARKER_ID = 4095
MAX_PIXEL = 16384.0
MIN_AREA_PX2 = 1.0
MAX_ROTATION_RAD = 2 * math.pi
MAX_DISTANCE_M = 100.0


def _vector(
    value: Any, where: str, length: int, bound: float, lo: float | None = None
) -> NDArray[np.float64]:
    """`length` finite numbers within lo..bound (lo default -bound)."""
    if value is None:
        raise UserError(f"{where}: missing (expected {length} numbers)")
    try:
        array = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise UserError(f"{where}: expected {length} numbers, got {value!r}") from None
    if array.size != length:
        raise UserError(f"{where}: expected {length} numbers, got {array.size}")
    return check_array(array, where, -bound if lo is None else lo, bound)


def _optional_number(value: Any, where: str, hi: float = MAX_ABS_VALUE) -> float | None:
    """None, or a number in 0..hi."""
    if value is None:
        return None
    return check_number(value, where, 0.0, hi)


def _corners(value: Any, where: str) -> NDArray[np.float64]:
    corners = _vector(value, where, 8, MAX_PIXEL, lo=0.0).reshape(4, 2)
    x, y = corners[:, 0], corners[:, 1]
    area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
    if area < MIN_AREA_PX2:
        raise UserError(f"{where}: the four corners enclose {area:g} px^2, expected a marker "
                        f"of at least {MIN_AREA_PX2:g} px^2")
    return corners


def _pose(item: dict[str, Any], where: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(rvec, tvec) of a marker or its alternative: a rotation within a turn, a position
    within MAX_DISTANCE_M in front of the camera."""
    rvec = _vector(item.get("rvec"), f"{where} rvec", 3, MAX_ROTATION_RAD)
    tvec = _vector(item.get("tvec"), f"{where} tvec", 3, MAX_DISTANCE_M)
    if not tvec[2] > 0:
        raise UserError(f"{where} tvec: z = {tvec[2]:g} m puts the marker behind the camera, "
                        "expected z > 0")
    return rvec, tvec


def _marker(item: Any, where: str) -> MarkerDetection:
    if not isinstance(item, dict):
        raise UserError(f"{where}: expected an object, got {type(item).__name__}")
    marker_id = item.get("id")
    if (isinstance(marker_id, bool) or not isinstance(marker_id, int)
            or not 0 <= marker_id <= MAX_MARKER_ID):
        raise UserError(f'{where}: "id" must be a non-negative integer of a dictionary '
                        f"(0..{MAX_MARKER_ID}), got {marker_id!r}")
    where = f"{where} (id {marker_id})"
    corners_px = _corners(item.get("corners"), f"{where} corners")
    has_pose = "rvec" in item or "tvec" in item
    rvec, tvec = _pose(item, where) if has_pose else (None, None)
    error = _optional_number(item.get("reprojection_error_px"), f"{where} reprojection_error_px")
    alternative = None
    alt = item.get("alternative")
    if alt is not None:
        if not isinstance(alt, dict):
            raise UserError(f"{where} alternative: expected an object with rvec and tvec")
        alt_error = _optional_number(
            alt.get("reprojection_error_px"), f"{where} alternative reprojection_error_px"
        )
        alternative = (*_pose(alt, f"{where} alternative"),
                       float("nan") if alt_error is None else alt_error)
    return MarkerDetection(marker_id, corners_px, rvec, tvec, error, alternative)


def parse_detection_line(text: str) -> tuple[float, list[MarkerDetection]]:
    """(capture time, markers) of one line; UserError naming the field when it is malformed."""
    record = parse_json(text, "not JSON", finite=False)  # each field is checked below
    if not isinstance(record, dict):
        raise UserError(f"expected a JSON object, got {type(record).__name__}")
    if "t" not in record:
        raise UserError('missing "t" (the capture time in seconds)')
    if record["t"] is None:
        raise UserError('"t": expected the capture time in seconds, got null')
    t = check_number(record["t"], '"t" (the capture time in seconds)', 0.0, MAX_TIME_S)
    markers = record.get("markers", [])
    if not isinstance(markers, list):
        raise UserError(f'"markers": expected a list, got {type(markers).__name__}')
    return t, [_marker(item, f"markers[{i}]") for i, item in enumerate(markers)]
