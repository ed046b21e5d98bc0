"""Reading `roboeye detect --json` lines (plus the capture time "t") for the offline tracker.

The format is issue #4's: {"image", "markers": [{"id", "corners", "rvec", "tvec",
"reprojection_error_px"}], "timing_ms"} with "t" in seconds added. A marker may also carry
"alternative": {"rvec", "tvec", "reprojection_error_px"} (the other planar solution).
Markers without "rvec"/"tvec" (detected without a camera) are valid and simply not tracked.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from roboeye.errors import UserError
from roboeye.validation.documents import parse_json
from roboeye.validation.numbers import check_array
from roboeye.vision.detector import MarkerDetection

#: Bound of every number in a line (pixels, metres, radians): larger is corruption, and would
#: overflow the filter to NaN.
MAX_ABS_VALUE = 1e6


def _vector(value: Any, where: str, length: int) -> NDArray[np.float64]:
    if value is None:
        raise UserError(f"{where}: missing (expected {length} numbers)")
    try:
        array = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise UserError(f"{where}: expected {length} numbers, got {value!r}") from None
    if array.size != length:
        raise UserError(f"{where}: expected {length} numbers, got {array.size}")
    return check_array(array, where, -MAX_ABS_VALUE, MAX_ABS_VALUE)


def _optional_number(value: Any, where: str) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise UserError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def _marker(item: Any, where: str) -> MarkerDetection:
    if not isinstance(item, dict):
        raise UserError(f"{where}: expected an object, got {type(item).__name__}")
    marker_id = item.get("id")
    if isinstance(marker_id, bool) or not isinstance(marker_id, int) or marker_id < 0:
        raise UserError(f'{where}: "id" must be a non-negative integer, got {marker_id!r}')
    where = f"{where} (id {marker_id})"
    corners_px = _vector(item.get("corners"), f"{where} corners", 8).reshape(4, 2)
    has_pose = "rvec" in item or "tvec" in item
    rvec = _vector(item.get("rvec"), f"{where} rvec", 3) if has_pose else None
    tvec = _vector(item.get("tvec"), f"{where} tvec", 3) if has_pose else None
    error = _optional_number(item.get("reprojection_error_px"), f"{where} reprojection_error_px")
    alternative = None
    alt = item.get("alternative")
    if alt is not None:
        if not isinstance(alt, dict):
            raise UserError(f"{where} alternative: expected an object with rvec and tvec")
        alt_error = _optional_number(
            alt.get("reprojection_error_px"), f"{where} alternative reprojection_error_px"
        )
        alternative = (
            _vector(alt.get("rvec"), f"{where} alternative rvec", 3),
            _vector(alt.get("tvec"), f"{where} alternative tvec", 3),
            float("nan") if alt_error is None else alt_error,
        )
    return MarkerDetection(marker_id, corners_px, rvec, tvec, error, alternative)


def parse_detection_line(text: str) -> tuple[float, list[MarkerDetection]]:
    """(capture time, markers) of one line; UserError naming the field when it is malformed."""
    record = parse_json(text, "not JSON", finite=False)  # each field is checked below
    if not isinstance(record, dict):
        raise UserError(f"expected a JSON object, got {type(record).__name__}")
    if "t" not in record:
        raise UserError('missing "t" (the capture time in seconds)')
    t = _optional_number(record["t"], '"t"')
    if t is None:
        raise UserError('"t": expected the capture time in seconds, got null')
    markers = record.get("markers", [])
    if not isinstance(markers, list):
        raise UserError(f'"markers": expected a list, got {type(markers).__name__}')
    return t, [_marker(item, f"markers[{i}]") for i, item in enumerate(markers)]
