"""Range checks of numbers from any source: finite, within [lo, hi], an integer if asked.

`where` names the file and field, or the argument; the error class is the caller's (a
ProfileError for a profile, a CalibrationFileError for a camera file...).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from roboeye.errors import UserError


def _span(lo: float, hi: float) -> str:
    if math.isinf(lo) and math.isinf(hi):
        return "a finite number"
    if math.isinf(hi):
        return f"a finite number >= {lo:g}"
    if math.isinf(lo):
        return f"a finite number <= {hi:g}"
    return f"a number in {lo:g}..{hi:g}"


def check_number(
    value: Any,
    where: str,
    lo: float = -math.inf,
    hi: float = math.inf,
    *,
    positive: bool = False,
    error: type[UserError] = UserError,
) -> float:
    """`value` as a float, finite, lo <= value <= hi (and > 0 if `positive`)."""
    expected = _span(lo, hi) + (" and > 0" if positive else "")
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise error(f"{where}: expected {expected}, got {value!r}")
    try:
        number = float(value)
    except OverflowError:
        raise error(f"{where}: expected {expected}, got a huge integer") from None
    if not (math.isfinite(number) and lo <= number <= hi and (number > 0 or not positive)):
        raise error(f"{where}: expected {expected}, got {value!r}")
    return number


def check_integer(
    value: Any, where: str, lo: int, hi: int, *, error: type[UserError] = UserError
) -> int:
    """`value` as an int within lo..hi (bools and floats refused)."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or not lo <= value <= hi:
        shown = value if not isinstance(value, int) or abs(value) < 10**30 else "a huge integer"
        raise error(f"{where}: expected an integer in {lo}..{hi}, got {shown!r}")
    return int(value)


def check_array(
    values: Any,
    where: str,
    lo: float = -math.inf,
    hi: float = math.inf,
    *,
    error: type[UserError] = UserError,
) -> NDArray[np.float64]:
    """A float array whose entries are all finite and within lo..hi."""
    try:
        array = np.asarray(values)
        if array.dtype.kind not in "iuf":  # strings, None, bools, ragged lists
            raise ValueError
        array = array.astype(float)
    except (TypeError, ValueError, OverflowError):
        raise error(f"{where}: expected numbers, got {_short(values)}") from None
    bad = ~np.isfinite(array) | (array < lo) | (array > hi)
    if np.any(bad):
        span = "" if math.isinf(lo) and math.isinf(hi) else f" in {lo:g}..{hi:g}"
        raise error(f"{where}: expected finite numbers{span}, got {float(array[bad].flat[0])}")
    return array


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
