"""Per-track measurement noise learnt from the innovations, and the NIS monitor.

A detector's stated noise (the corners' reprojection error through the PnP Jacobian) has the
right shape but often the wrong size: a 4-corner fit leaves little residual, and a webcam's
rolling shutter, flicker and compression or another detector's corners add noise the residual
never shows. The tracker therefore scales the stated covariance by two factors learnt online,
one for the position block and one for the rotation block (R = D R_stated D with
D = diag(sqrt(s_p) I3, sqrt(s_r) I3)), by covariance matching on the innovations: each
offered measurement, accepted or not, gives one estimate of s per block from its innovation
against a motion model's prediction (`prior_observation`, `NoiseEstimator.observe`); the
scale is their median over a window (robust to the outliers and to the starts and stops
among them), clipped to fixed bounds.

The normalised innovation squared (NIS) of accepted measurements is monitored: for a
consistent filter its mean is the measurement's 6 degrees of freedom.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: Median of a chi-square with 3 degrees of freedom, divided by 3 (its mean is 1).
CHI2_3_MEDIAN_PER_DOF = 0.78867
#: Degrees of freedom of a pose measurement: the expected NIS of a consistent filter.
NIS_DOF = 6
_BLOCKS = (slice(0, 3), slice(3, 6))


@dataclass(frozen=True)
class NoiseAdaptation:
    """How the noise scale is learnt: window (measurements), bounds on the variance scale."""

    window: int = 60
    min_samples: int = 5  # until then the stated noise is taken as it is
    min_scale: float = 1.0 / 400.0  # the noise 20 times smaller than stated ...
    max_scale: float = 400.0  # ... to 20 times larger
    nis_window: int = 30  # measurements in the running mean of the NIS
    max_prior_ratio: float = 2.0  # a prediction vaguer than this (x R) says little about R


def prior_observation(q: float, c: float, scale: float) -> float:
    """One measurement's estimate of s for a 3-vector block, given the current one.

    With q = y^T R^-1 y / 3 and c = tr(R^-1 C) / 3 of the innovation y ~ N(0, C + s R),
    E[q] = c + s. The estimate is the part of q the measurement noise accounts for under the
    current scale, scale * (q / median(chi2_3 / 3)) / (c + scale): positive, median-unbiased
    when the prediction is sharp (c << s), a partial step when it is vague.
    """
    return scale * (q / CHI2_3_MEDIAN_PER_DOF) / (c + scale)


class NoiseEstimator:
    """The variance scales (position, rotation) of one track and its NIS statistics."""

    def __init__(self, config: NoiseAdaptation | None = None) -> None:
        self.config = config or NoiseAdaptation()
        # Per block: the window's samples in arrival order, and the same sorted (the median
        # of every offered measurement, without sorting the window each time).
        self._samples: tuple[deque[float], deque[float]] = (deque(), deque())
        self._sorted: tuple[list[float], list[float]] = ([], [])
        self.scales = np.ones(2)  # variance scales: position, rotation
        self.nis: float | None = None  # the latest accepted measurement's
        self.nis_mean: float | None = None
        self._nis_count = 0

    @property
    def sigma_scales(self) -> tuple[float, float]:
        """Real noise / stated noise (standard deviations): position, rotation."""
        return float(np.sqrt(self.scales[0])), float(np.sqrt(self.scales[1]))

    def apply(self, R_stated: Array) -> Array:
        """The stated 6x6 covariance scaled to the noise seen so far."""
        d = np.repeat(np.sqrt(self.scales), 3)
        return R_stated * np.outer(d, d)

    def observe(
        self,
        residuals: Array,
        prior_covariances: Array,
        leading: int,
        R_stated: Array,
    ) -> None:
        """Learn from an offered measurement (accepted or not, so a scale far too small
        cannot lock the track out), given each motion model's residual z - H x_j (n, 6) and
        prediction covariance H P_j H^T (n, 6, 6).

        The leading model's innovation is used (chosen before the measurement is seen, so
        the choice does not favour small residuals), unless its prediction is too vague to
        say much about R (spread tr(R^-1 C) / 3 above `max_prior_ratio` times the scale):
        then the sharpest model's (a partial step when that one is vague too). Without
        that, a scale far too small would leave only the wide manoeuvre model in charge,
        whose residuals are far below its spread, and the scale would sink further instead
        of recovering.
        """
        residuals = np.asarray(residuals)
        prior_covariances = np.asarray(prior_covariances)
        n = len(residuals)
        # Both blocks and every model in one solve: R_k^-1 [C_0 .. C_n-1 | y_0 .. y_n-1].
        R = np.stack([R_stated[block, block] for block in _BLOCKS])
        rhs = np.stack(
            [
                np.concatenate(
                    [*prior_covariances[:, block, block], residuals[:, block].T], axis=1
                )
                for block in _BLOCKS
            ]
        )  # (2, 3, 3n + n)
        try:
            solved = np.linalg.solve(R, rhs)
        except np.linalg.LinAlgError:
            return  # a singular stated noise says nothing about its scale
        for k, block in enumerate(_BLOCKS):
            spreads = np.trace(solved[k, :, : 3 * n].reshape(3, n, 3), axis1=0, axis2=2) / 3.0
            limit = self.config.max_prior_ratio * self.scales[k]
            model = leading if spreads[leading] <= limit else int(np.nanargmin(spreads))
            q = float(residuals[model, block] @ solved[k, :, 3 * n + model]) / 3.0
            self._add(k, prior_observation(q, float(spreads[model]), float(self.scales[k])))

    def _add(self, k: int, observation: float) -> None:
        samples, ordered = self._samples[k], self._sorted[k]
        if math.isfinite(observation):
            samples.append(observation)
            bisect.insort(ordered, observation)
            if len(samples) > self.config.window:
                del ordered[bisect.bisect_left(ordered, samples.popleft())]
        n = len(ordered)
        if n >= self.config.min_samples:
            half = n // 2
            median = ordered[half] if n % 2 else (ordered[half - 1] + ordered[half]) / 2.0
            self.scales[k] = min(max(median, self.config.min_scale), self.config.max_scale)

    def accepted(self, nis: float) -> None:
        """Record the NIS of an accepted measurement (a running mean over `nis_window`)."""
        if not np.isfinite(nis):
            return
        self._nis_count = min(self._nis_count + 1, self.config.nis_window)
        self.nis = nis
        previous = nis if self.nis_mean is None else self.nis_mean
        self.nis_mean = previous + (nis - previous) / self._nis_count
