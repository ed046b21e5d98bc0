"""Per-track measurement noise learnt from the measurements alone, and the NIS monitor.

A detector's stated noise (the corners' reprojection error through the PnP Jacobian) is often
wrong in size and in shape: a 4-corner fit leaves little residual, and a shake, a rolling
shutter or a shift of all corners together adds noise the residual never shows, larger along
some axes than others. The tracker therefore corrects the stated covariance by a 6x6 matrix M
learnt online: R = L M L^T with L = diag(sqrt(s_p) I3, sqrt(s_r) I3) the size of the stated
covariance (s_p, s_r: the mean variance of its position and rotation blocks; see
`whitening`). The statement's size follows each frame's distance and corner noise; M is the
real noise in units of it, shape and correlations included, learnt from the data.

M is learnt from the measurements, not from the filter's innovations: learnt from the
innovations, the noise grows with anything the motion model gets wrong (a moving target
behind a prediction looks like noise), and a larger noise makes the filter smoother, slower
and further behind, so the noise grows again: smoothness bought with lag. Here each
measurement z1 is compared with the chord of its neighbours z0 and z2 (position, and the
orientation as a left rotation vector), r = z1 - ((1 - w) z0 + w z2) with w the fraction of
the interval at which z1 was taken: under constant velocity r is noise only, with covariance
R1 + (1 - w)^2 R0 + w^2 R2, whatever the filter does. Scaled by the size of the same sum of
stated covariances, r has covariance M. Outliers (jumps, planar flips) and the frames of a start or
a stop are a minority among these and are trimmed: M is a re-weighted covariance of the
window that keeps the samples within a chi-square gate of the estimate (corrected for the
trimmed tail), three passes from a median start.

The normalised innovation squared (NIS) of accepted measurements is monitored: for a
consistent filter its mean is the measurement's 6 degrees of freedom.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.special import chdtr

from roboeye.geometry import matrix_to_rvec
from roboeye.tracking.gating import chi2_gate
from roboeye.tracking.rodrigues import rotation_matrix

Array = NDArray[np.float64]

#: Degrees of freedom of a pose measurement: the expected NIS of a consistent filter.
NIS_DOF = 6
#: Median of a chi-square with 1 degree of freedom (its mean is 1).
_CHI2_1_MEDIAN = 0.454936
_TRIM_PASSES = 3


@dataclass(frozen=True)
class NoiseAdaptation:
    """How the noise correction is learnt: the window (chords of three measurements), the
    samples before it is used, the bounds on its eigenvalues (variance ratios real / stated),
    the gate that trims outliers, and the NIS monitor's window."""

    window: int = 240  # 8 s at 30 fps: a fluctuating R costs smoothing
    min_samples: int = 8  # until then the stated noise is taken as it is
    # Along the axis stated best, a detector can be off by far more than in its overall
    # size (a marker's stated lateral noise is a hundredth of its depth noise; a shake of the
    # camera is not): the bounds only keep a degenerate window finite.
    min_scale: float = 1e-4  # the noise 100 times smaller than stated ...
    max_scale: float = 1e6  # ... to 1000 times larger
    trim_probability: float = 0.975
    max_chord_s: float = 0.5  # three measurements spread wider than this make no chord
    # The window changes by a small fraction per chord: relearnt every few (per frame, the
    # learning cost as much as the filter).
    relearn_every: int = 4
    # A window of few chords gives a covariance whose smallest axes are far too small (in 6
    # dimensions, 8 samples leave some axes nearly empty): the filter then trusts those axes,
    # fails its gate and hands the track to the manoeuvre models, whose velocity carries the
    # noise into the steady model for seconds. The estimate is therefore shrunk towards its
    # own mean variance per block, as if this many chords of that isotropic noise were in
    # the window too, fewer as the window fills (none in a full one: no bias then).
    prior_samples: int = 12
    nis_window: int = 30  # measurements in the running mean of the NIS


@lru_cache(maxsize=8)
def _trim_constants(dof: int, probability: float) -> tuple[float, float]:
    """(gate, consistency factor) of a covariance from the samples inside a chi-square gate:
    a Gaussian's samples with d^2 <= gate have E[x x^T] = factor * C."""
    gate = chi2_gate(dof, probability)
    return gate, float(chdtr(dof + 2, gate) / probability)


def chord_residual(
    samples: tuple[tuple[float, Array, Array, Array], ...],
) -> tuple[Array, Array]:
    """(r, S) of three (t, position, rotation matrix, stated 6x6 covariance) samples: the
    middle one's departure from the chord of the outer two, and the sum of stated
    covariances that whitens it."""
    (t0, p0, R0, C0), (t1, p1, R1, C1), (t2, p2, R2, C2) = samples
    w = (t1 - t0) / (t2 - t0)
    chord = matrix_to_rvec(R2 @ R0.T)
    R_between = rotation_matrix(w * chord) @ R0
    r = np.concatenate([p1 - ((1.0 - w) * p0 + w * p2), matrix_to_rvec(R1 @ R_between.T)])
    return r, C1 + (1.0 - w) ** 2 * C0 + w**2 * C2


def whitening(C: Array) -> Array | None:
    """A diagonal L whose L L^T has the size of the stated covariance (the mean variance of
    its position block, and of its rotation block) and none of its shape; None when a size
    is not positive and finite.

    The size follows what the statement knows well (distance, corner noise); its shape does
    not: a marker's stated position noise is a thin needle along the line of sight whose
    direction comes from the noisy pose of each frame, so a correction learnt in the stated
    shape's own coordinates would carry the real lateral noise (a shake of the camera) into
    another direction each frame. The shape of R is therefore learnt from the data alone."""
    sizes = np.array([np.trace(C[0:3, 0:3]), np.trace(C[3:6, 3:6])]) / 3.0
    if not np.all(np.isfinite(sizes) & (sizes > 0.0)):
        return None
    return np.diag(np.repeat(np.sqrt(sizes), 3))


def robust_covariance(u: Array, probability: float) -> Array:
    """Covariance (about zero) of the rows of u, outliers trimmed: a median start per axis,
    then passes of the corrected covariance of the samples inside the chi-square gate."""
    dof = u.shape[1]
    gate, factor = _trim_constants(dof, probability)
    floor = 1e-12 * max(float(np.mean(u**2)), 1e-300)  # a degenerate axis stays invertible
    M = np.diag(np.median(u**2, axis=0) / _CHI2_1_MEDIAN + floor)
    for _ in range(_TRIM_PASSES):
        d2 = np.einsum("ni,ni->n", u, np.linalg.solve(M + floor * np.eye(dof), u.T).T)
        kept = u[d2 <= gate]
        if len(kept) <= dof:
            break
        M = kept.T @ kept / (len(kept) * factor)
    return M


class NoiseEstimator:
    """The learnt correction of one track's stated noise, and its NIS statistics."""

    def __init__(self, config: NoiseAdaptation | None = None) -> None:
        self.config = config or NoiseAdaptation()
        self._recent: deque[tuple[float, Array, Array, Array]] = deque(maxlen=3)
        self._whitened: deque[Array] = deque(maxlen=self.config.window)
        self._chords = 0
        self.correction = np.eye(6)  # M: whitened real covariance
        self.nis: float | None = None  # the latest accepted measurement's
        self.nis_mean: float | None = None
        self._nis_count = 0

    @property
    def scales(self) -> Array:
        """Mean variance ratio real / stated of the position and the rotation block."""
        diagonal = np.diag(self.correction)
        return np.array([diagonal[:3].mean(), diagonal[3:].mean()])

    @property
    def sigma_scales(self) -> tuple[float, float]:
        """Real noise / stated noise (standard deviations): position, rotation."""
        position, rotation = np.sqrt(self.scales)
        return float(position), float(rotation)

    def apply(self, R_stated: Array) -> Array:
        """The stated 6x6 covariance corrected to the noise seen so far."""
        if np.array_equal(self.correction, np.eye(6)):
            return R_stated
        L = whitening(R_stated)
        return R_stated if L is None else L @ self.correction @ L.T

    def observe(self, t_s: float, T_frame_object: Array, R_stated: Array) -> None:
        """Learn from an offered measurement (accepted or not, so a statement far too small
        cannot lock the track out): its time, pose (the solution the track judged it by)
        and stated covariance."""
        recent = self._recent
        if recent and (t_s <= recent[-1][0] or t_s - recent[0][0] > self.config.max_chord_s):
            recent.clear()  # out of order, or too long since the last ones: start afresh
        recent.append((t_s, T_frame_object[:3, 3].copy(), T_frame_object[:3, :3].copy(),
                       R_stated))
        if len(recent) < 3:
            return
        r, S = chord_residual(tuple(recent))
        L = whitening(S)
        if L is None:
            return  # a statement without a size says nothing about its correction
        u = r / np.diag(L)
        if not np.all(np.isfinite(u)):
            return
        self._whitened.append(u)
        self._chords += 1
        n = len(self._whitened)
        if n >= self.config.min_samples and (
            n == self.config.min_samples or self._chords % self.config.relearn_every == 0
        ):
            self._learn()

    def _learn(self) -> None:
        M = robust_covariance(np.array(self._whitened), self.config.trim_probability)
        n = len(self._whitened)
        k = self.config.prior_samples * (1.0 - n / self.config.window)
        sizes = np.repeat([np.trace(M[0:3, 0:3]), np.trace(M[3:6, 3:6])], 3) / 3.0
        M = (n * M + k * np.diag(sizes)) / (n + k)
        values, vectors = np.linalg.eigh((M + M.T) / 2.0)
        values = np.clip(values, self.config.min_scale, self.config.max_scale)
        self.correction = (vectors * values) @ vectors.T

    def accepted(self, nis: float) -> None:
        """Record the NIS of an accepted measurement (a running mean over `nis_window`)."""
        if not np.isfinite(nis):
            return
        self._nis_count = min(self._nis_count + 1, self.config.nis_window)
        self.nis = nis
        previous = nis if self.nis_mean is None else self.nis_mean
        self.nis_mean = previous + (nis - previous) / self._nis_count
