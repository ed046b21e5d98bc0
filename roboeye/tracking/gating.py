"""Chi-square gating on the normalised innovation squared (NIS).

For a consistent filter the NIS y^T S^-1 y of a correct measurement is chi-square distributed
with as many degrees of freedom as the measurement has; a 5 cm jump or a planar-pose flip
lands far in the tail, so a fixed tail probability rejects them without a distance constant.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.special import chdtri


@lru_cache(maxsize=32)
def chi2_gate(dof: int, probability: float) -> float:
    """The NIS below which a correct measurement falls with `probability` (the chi-square
    quantile; scipy.special's, not scipy.stats': importing that took a second, and a first
    track that imported it stalled the daemon's loop long enough for the firmware's
    watchdog to stop a moving arm)."""
    return float(chdtri(dof, 1.0 - probability))


def normalised_innovation_squared(y: NDArray[np.float64], S: NDArray[np.float64]) -> float:
    """y^T S^-1 y; infinite when S is singular or the numbers are not finite."""
    try:
        value = float(y @ np.linalg.solve(S, y))
    except np.linalg.LinAlgError:
        return float("inf")
    return value if np.isfinite(value) and value >= 0.0 else float("inf")
