"""Sub-pixel checkerboard and ChArUco corners: a blurred-saddle model fitted to the pixels.

Around an inner corner a board is two straight edges crossing; its image is modelled as
    I(q) = a + g . (q - p) + b * erf(d1 / (sqrt 2 s)) * erf(d2 / (sqrt 2 s)),
with d1, d2 the signed distances (px) of pixel q to the two edge lines through the corner p,
s the blur (lens and pixel), a + g . (q - p) the mean level and its slope (vignetting, light)
and b half the contrast. Levenberg-Marquardt on p, the two line angles, s, a, b and g, for
every corner of a view at once, on the raw pixel values (no interpolation) of bands along the
four edges out of the corner.

Why this is unbiased where cornerSubPix is not: the blurred saddle is point-symmetric about
the corner, and so are the model and the window, so residuals (noise, JPEG blocks, model
mismatch such as the erf product at non-orthogonal edges) cannot pull p to one side. The
window runs `ARM_SQUARES` of a square along each edge (its orientation from a homography of
the coarse corners), short enough that lens distortion bends an edge by well under 0.01 px
inside it: the fit needs no camera model, which intrinsics calibration does not have yet.
On a ChArUco board the white squares hold markers; on their side only the strip between
the edge and the marker, less the blur's reach, is used, which keeps the window
point-symmetric (both white squares of a corner hold their marker at the same place).
The pixels nearest the corner, where the two blurred edges interact, are left out too.

Corners the fit cannot vouch for (moved too far, too little contrast, a window cut by the
image border, squares too small) keep their coarse position and are reported as such. Time:
a few tens of milliseconds per 54-corner view, against 0.2 ms for cornerSubPix and about 15
ms for findChessboardCorners (docs/BENCHMARKS.md).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: Half window along each edge, in squares (the next corners are one square away).
ARM_SQUARES = 0.42
#: Half window cap (px): longer arms add little precision and more distortion curvature.
MAX_ARM_PX = 14.0
#: Half width (px) of the band along each edge (the blur's profile is inside 3 sigma).
BAND_PX = 3.5
#: Width (px) of the soft edge of the window's weights (pixels never jump in or out).
TAPER_PX = 1.0
#: Pixels closer to the corner than this many blur sigmas are left out (there the blurred
#: edges interact, which the erf product models exactly only for orthogonal edges).
HOLE_SIGMAS = 1.5
#: How far (px) a corner may move before its pixel set is re-centred on it.
SEARCH_PX = 1.0
#: ChArUco: pixels kept this many blur sigmas away from a marker's edge, and the narrowest
#: white strip (px) left between an edge and its marker that the fit still trusts (below 0
#: only the black side of the edges is used; by symmetry that is still unbiased, and it
#: was measured down to -0.5 px: under 0.035 px error on noise-free renders).
MARKER_CLEARANCE_SIGMAS = 2.0
MIN_STRIP_PX = -0.5
#: A corner that moved more than this (px) from its coarse position is not trusted.
MAX_SHIFT_PX = 2.0
#: Shortest arm (px) and lowest contrast (levels) a refined corner needs.
MIN_ARM_PX = 3.0
MIN_CONTRAST = 10.0
ITERATIONS = 3
_N_PARAMS = 9  # px, py, theta1, theta2, s, a, b, gx, gy
_SQRT2 = float(np.sqrt(2.0))


def _local_axes(board_uv: Array, corners_px: Array) -> Array:
    """(N, 2, 2) Jacobians d(pixel)/d(board uv) at each corner, from the homography of all
    (distortion makes it a few per cent off: enough to orient the window)."""
    H, _ = cv2.findHomography(board_uv, corners_px, 0)
    u, v = board_uv[:, 0], board_uv[:, 1]
    w = H[2, 0] * u + H[2, 1] * v + H[2, 2]
    x = (H[0, 0] * u + H[0, 1] * v + H[0, 2]) / w
    y = (H[1, 0] * u + H[1, 1] * v + H[1, 2]) / w
    J = np.empty((len(u), 2, 2))
    J[:, 0, 0] = (H[0, 0] - x * H[2, 0]) / w
    J[:, 0, 1] = (H[0, 1] - x * H[2, 1]) / w
    J[:, 1, 0] = (H[1, 0] - y * H[2, 0]) / w
    J[:, 1, 1] = (H[1, 1] - y * H[2, 1]) / w
    return J


def _ramp(x: Array) -> Array:
    """0 below -TAPER_PX/2, 1 above +TAPER_PX/2, linear between (x in px)."""
    return np.clip(x / TAPER_PX + 0.5, 0.0, 1.0)


class _Window:
    """The pixels around each corner (packed (N, P), padding has inside False), their values
    and the corner's local board geometry."""

    def __init__(self, gray: NDArray[np.uint8], centre_px: Array, J: Array,
                 marker_gap_squares: float) -> None:
        self.J_inv = np.linalg.inv(J)
        det = np.abs(np.linalg.det(J))
        self.scale = np.sqrt(det)  # px per square
        self.arm_sq = np.minimum(ARM_SQUARES, MAX_ARM_PX / self.scale)
        # px from an edge line per square across it: line 1 runs along u, line 2 along v.
        self.across = np.stack([det / np.linalg.norm(J[:, :, 0], axis=1),
                                det / np.linalg.norm(J[:, :, 1], axis=1)], axis=1)
        self.gap_px = marker_gap_squares * self.across  # (N, 2); 0 on a checkerboard
        margin = SEARCH_PX + TAPER_PX
        # The bands end at p +- arm along each edge, BAND_PX to either side.
        reach = self.arm_sq * np.maximum(np.linalg.norm(J[:, :, 0], axis=1),
                                         np.linalg.norm(J[:, :, 1], axis=1))
        radius = int(np.ceil(reach.max() + BAND_PX + margin))
        o = np.arange(-radius, radius + 1)
        offsets = np.stack(np.meshgrid(o, o), axis=-1).reshape(-1, 2)
        base = np.rint(centre_px).astype(np.intp)
        frac = (centre_px - base).astype(np.float32)
        u, v = self._uv(offsets[:, 0].astype(np.float32) - frac[:, 0:1],
                        offsets[:, 1].astype(np.float32) - frac[:, 1:2])
        u, v = np.abs(u), np.abs(v)
        arm = (self.arm_sq + margin / self.scale)[:, None].astype(np.float32)
        band = ((BAND_PX + margin) / self.across).astype(np.float32)  # in squares
        candidate = (np.maximum(u, v) <= arm) & ((v <= band[:, 0:1]) | (u <= band[:, 1:2]))
        rows, cols = np.nonzero(candidate)
        counts = candidate.sum(axis=1)
        slot = np.arange(len(rows)) - np.repeat(np.cumsum(counts) - counts, counts)
        q = np.repeat(base[:, None, :], max(int(counts.max()), 1), axis=1)
        q[rows, slot] += offsets[cols]
        height, width = gray.shape
        self.inside = np.zeros(q.shape[:2], dtype=bool)
        self.inside[rows, slot] = True
        in_image = (q[..., 0] >= 0) & (q[..., 0] < width) & (q[..., 1] >= 0) & (
            q[..., 1] < height)
        # A window cut by the image border is no longer symmetric: such corners stay coarse.
        self.complete = np.all(in_image | ~self.inside, axis=1)
        self.inside &= in_image
        self.values = gray[np.clip(q[..., 1], 0, height - 1),
                           np.clip(q[..., 0], 0, width - 1)].astype(np.float32)
        # float32 pixel offsets from each window's origin: exact, and twice as fast.
        self.origin = base.astype(np.float64)
        self.qx = (q[..., 0] - base[:, 0:1]).astype(np.float32)
        self.qy = (q[..., 1] - base[:, 1:2]).astype(np.float32)

    def offsets(self, params: Array) -> tuple[Array, Array]:
        """Pixels minus the corners of params (N, P) each, float32."""
        p = (params[:, 0:2] - self.origin).astype(np.float32)
        return self.qx - p[:, 0:1], self.qy - p[:, 1:2]

    def _uv(self, dx: Array, dy: Array) -> tuple[Array, Array]:
        Ji = self.J_inv.astype(dx.dtype)
        return (Ji[:, 0, 0:1] * dx + Ji[:, 0, 1:2] * dy, Ji[:, 1, 0:1] * dx + Ji[:, 1, 1:2] * dy)

    def weights(self, params: Array, bright_sign: Array | None) -> Array:
        """Weights (N, P) of the pixels for the corners and lines in params: the square of
        `arm_sq` each way in board coordinates, bands of BAND_PX along the fitted edges, and
        on ChArUco only the marker-free strip of the white squares (all four quadrants
        when `bright_sign`, the sign of sign(d1 d2) on white, is not known yet)."""
        dx, dy = self.offsets(params)
        u, v = self._uv(dx, dy)
        scale = self.scale[:, None].astype(np.float32)
        arm_px = (self.arm_sq * self.scale)[:, None].astype(np.float32)
        w = _ramp(arm_px - np.abs(u) * scale) * _ramp(arm_px - np.abs(v) * scale)
        t1, t2, s = (params[:, k : k + 1].astype(np.float32) for k in (2, 3, 4))
        d1 = np.abs(dx * np.cos(t1) + dy * np.sin(t1))
        d2 = np.abs(dx * np.cos(t2) + dy * np.sin(t2))
        band1, band2 = _ramp(BAND_PX - d1), _ramp(BAND_PX - d2)
        if np.any(self.gap_px > 0):
            gap = self.gap_px.astype(np.float32) - MARKER_CLEARANCE_SIGMAS * s
            strip1, strip2 = _ramp(gap[:, 0:1] - d1), _ramp(gap[:, 1:2] - d2)
            if bright_sign is None:
                band1, band2 = np.minimum(band1, strip1), np.minimum(band2, strip2)
            else:
                white = np.sign(u * v) == bright_sign[:, None]
                band1 = np.where(white, np.minimum(band1, strip1), band1)
                band2 = np.where(white, np.minimum(band2, strip2), band2)
        hole = _ramp(np.hypot(dx, dy) - HOLE_SIGMAS * s)
        return w * np.maximum(band1, band2) * hole * self.inside


def _erf_and_gauss(z: Array) -> tuple[Array, Array]:
    """erf(z) (Abramowitz-Stegun 7.1.26, error < 1.5e-7) and exp(-z^2), which it needs
    anyway: twice as fast as scipy's erf plus an exp."""
    x = np.abs(z)
    gauss = np.exp(-x * x)
    t = 1.0 / (1.0 + 0.3275911 * x)
    poly = ((((1.061405429 * t - 1.453152027) * t + 1.421413741) * t - 0.284496736) * t
            + 0.254829592) * t
    return np.copysign(1.0 - poly * gauss, z), gauss


def _model(params: Array, window: _Window, jacobian: bool = True
           ) -> tuple[Array, Array | None]:
    """Model values (N, P) at the window's pixels, and their Jacobian (N, 9, P)."""
    dx, dy = window.offsets(params)
    _, _, t1, t2, s, a, b, gx, gy = (params[:, k : k + 1].astype(np.float32)
                                     for k in range(_N_PARAMS))
    c1, s1, c2, s2 = np.cos(t1), np.sin(t1), np.cos(t2), np.sin(t2)
    d1, d2 = dx * c1 + dy * s1, dx * c2 + dy * s2
    (e1, gauss1), (e2, gauss2) = _erf_and_gauss(d1 / (_SQRT2 * s)), _erf_and_gauss(
        d2 / (_SQRT2 * s))
    saddle = e1 * e2
    value = a + gx * dx + gy * dy + b * saddle
    if not jacobian:
        return value, None
    bk = b * np.float32(np.sqrt(2.0 / np.pi)) / s
    bg1 = bk * gauss1 * e2  # d(b e1 e2) / d(d1)
    bg2 = bk * gauss2 * e1
    jac = np.empty((dx.shape[0], _N_PARAMS, dx.shape[1]), np.float32)
    jac[:, 0] = -gx - bg1 * c1 - bg2 * c2
    jac[:, 1] = -gy - bg1 * s1 - bg2 * s2
    jac[:, 2] = bg1 * (dy * c1 - dx * s1)  # d(d_k)/d(theta_k) = (-sin, cos) . (q - p)
    jac[:, 3] = bg2 * (dy * c2 - dx * s2)
    jac[:, 4] = -(bg1 * d1 + bg2 * d2) / s
    jac[:, 5] = 1.0
    jac[:, 6] = saddle
    jac[:, 7] = dx
    jac[:, 8] = dy
    return value, jac


def _normal_equations(jac: Array, w: Array, r: Array) -> tuple[Array, Array]:
    """J^T W J (N, k, k) and J^T W r (N, k) of Jacobians (N, k, P)."""
    weighted = jac * w[:, None, :]
    return (np.matmul(weighted, jac.transpose(0, 2, 1)).astype(np.float64),
            np.matmul(weighted, r[..., None])[..., 0].astype(np.float64))


def _initial_params(window: _Window, corners_px: Array, J: Array) -> Array:
    """Lines along the board axes through the coarse corners, blur 1 px, levels by linear
    least squares (which gives the contrast's sign: which quadrants are white)."""
    along_u, along_v = J[:, :, 0], J[:, :, 1]
    n1 = np.stack([-along_u[:, 1], along_u[:, 0]], axis=1)  # normal of line 1 (along u)
    n2 = np.stack([-along_v[:, 1], along_v[:, 0]], axis=1)
    n1 *= np.sign(np.sum(n1 * along_v, axis=1))[:, None]  # d1 grows with v, d2 with u
    n2 *= np.sign(np.sum(n2 * along_u, axis=1))[:, None]
    params = np.zeros((len(corners_px), _N_PARAMS))
    params[:, 0:2] = corners_px
    params[:, 2] = np.arctan2(n1[:, 1], n1[:, 0])
    params[:, 3] = np.arctan2(n2[:, 1], n2[:, 0])
    params[:, 4] = 1.0
    _, jac = _model(params, window)
    A, rhs = _normal_equations(jac[:, 5:], window.weights(params, None), window.values)
    params[:, 5:] = np.linalg.solve(A + 1e-9 * np.eye(4), rhs[..., None])[..., 0]
    return params


def _fit(gray: NDArray[np.uint8], start_px: Array, J: Array, marker_gap_squares: float
         ) -> tuple[Array, _Window]:
    """Levenberg-Marquardt from the start corners: final params (N, 9) and the window."""
    window = _Window(gray, start_px, J, marker_gap_squares)
    params = _initial_params(window, start_px, J)
    bright_sign = np.sign(params[:, 6])
    lam = np.full(len(params), 1e-3)
    w = window.weights(params, bright_sign)
    value, jac = _model(params, window)
    cost = (w * (window.values - value) ** 2).sum(axis=1, dtype=np.float64) / np.maximum(
        w.sum(axis=1, dtype=np.float64), 1e-9)
    for iteration in range(ITERATIONS):
        A, g = _normal_equations(jac, w, window.values - value)
        damping = lam[:, None] * np.einsum("nii->ni", A) + 1e-9
        step = np.linalg.solve(A + damping[:, :, None] * np.eye(_N_PARAMS), g[..., None])[..., 0]
        trial = params + step
        trial[:, 4] = np.clip(trial[:, 4], 0.3, 5.0)
        w_trial = window.weights(trial, bright_sign)
        value_trial, _ = _model(trial, window, jacobian=False)
        cost_trial = (w_trial * (window.values - value_trial) ** 2).sum(
            axis=1, dtype=np.float64) / np.maximum(w_trial.sum(axis=1, dtype=np.float64), 1e-9)
        # (per unit weight: the windows differ slightly)
        better = cost_trial <= cost
        params = np.where(better[:, None], trial, params)
        w = np.where(better[:, None], w_trial, w)
        cost = np.where(better, cost_trial, cost)
        lam = np.where(better, lam * 0.3, lam * 10.0)
        if iteration < ITERATIONS - 1:
            value, jac = _model(params, window)
    return params, window


def refine_saddles(
    gray: NDArray[np.uint8], corners_px: Array, board_uv: Array,
    marker_gap_squares: float = 0.0,
) -> tuple[Array, NDArray[np.bool_]]:
    """Refined corners (N, 2) and which were refined (the others keep their input).

    `corners_px` are coarse corners (within a pixel or so) in the image `gray`, `board_uv`
    their board coordinates in squares (integers), `marker_gap_squares` the white gap between
    a ChArUco square's edge and its marker, in squares (0 for a checkerboard).
    """
    corners_px = np.asarray(corners_px, dtype=np.float64).reshape(-1, 2)
    board_uv = np.asarray(board_uv, dtype=np.float64).reshape(-1, 2)
    ok = np.zeros(len(corners_px), dtype=bool)
    if len(corners_px) < 4:
        return corners_px, ok
    J = _local_axes(board_uv, corners_px)
    params, window = _fit(gray, corners_px, J, marker_gap_squares)
    far = np.linalg.norm(params[:, 0:2] - corners_px, axis=1) > SEARCH_PX / 2
    if np.any(far):  # their pixel sets were cut short: once more, centred where they went
        again, _ = _fit(gray, params[far, 0:2], J[far], marker_gap_squares)
        params[far] = again
    refined = params[:, 0:2]
    ok = (np.isfinite(params).all(axis=1)
          & (np.linalg.norm(refined - corners_px, axis=1) < MAX_SHIFT_PX)
          & window.complete & (window.arm_sq * window.scale >= MIN_ARM_PX)
          & (np.abs(params[:, 6]) >= MIN_CONTRAST / 2))
    if marker_gap_squares > 0:  # a white strip too narrow to hold the edge's profile
        strip_px = window.gap_px.min(axis=1) - MARKER_CLEARANCE_SIGMAS * params[:, 4]
        ok &= strip_px >= MIN_STRIP_PX
    return np.where(ok[:, None], refined, corners_px), ok
