"""Sub-pixel marker corners: lines fitted to the outer border edges, intersected.

Along each side, profiles are sampled across the edge (bilinear, one cv2.remap call for every
marker at once) at points laid out in undistorted coordinates and mapped through the lens
distortion, so the fitted edges are straight lines. On each profile the edge is the 50 %
crossing between the black border and the white margin, found scanning from the outside in
(the data cells inside may be white too). A robust total-least-squares line per side, the
intersections of adjacent lines are the corners. A few passes re-centre the profiles.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from roboeye.camera_model import CameraModel
from roboeye.vision.distortion import ideal_pixels_to_distorted

Array = NDArray[np.float64]

#: One pass: (half window in cells, profiles per side, samples per profile). Profiles lie
#: at 15-85 % of a side, away from the blurred corners. A wide, sparse first pass finds the
#: edge from contour corners a few pixels off (and is enough to read the cells); two
#: narrower, denser ones then settle on it. (24 profiles in the last pass: median corner
#: error 0.020 instead of 0.027 px on the benchmark, for 0.5-1 ms more; one pass of 24 is
#: not enough: where the coarse corners are a pixel off it can leave a corner 2 px out.)
Pass = tuple[float, int, int]
COARSE_PASSES: tuple[Pass, ...] = ((1.0, 8, 11),)
FINE_PASSES: tuple[Pass, ...] = ((0.5, 12, 15), (0.5, 12, 15))
_MIN_CONTRAST = 8.0
_MIN_POINTS = 5


@dataclass(frozen=True)
class Undistorter:
    """Maps distorted pixels to ideal (undistorted, same K) pixels and back."""

    camera: CameraModel | None

    @property
    def is_identity(self) -> bool:
        return self.camera is None or not np.any(self.camera.dist)

    def undistort(self, pixels: Array) -> Array:
        if self.is_identity:
            return pixels
        shape = pixels.shape
        return self.camera.undistort_pixels(pixels.reshape(-1, 2)).reshape(shape)

    def distort(self, ideal_px: Array) -> Array:
        if self.is_identity:
            return ideal_px
        return ideal_pixels_to_distorted(self.camera, ideal_px)


def _fit_lines(points: Array, valid: NDArray[np.bool_]) -> tuple[Array, Array, NDArray[np.bool_]]:
    """Weighted TLS lines n . x = c through (..., S, 2) points; returns n, c and enough-points."""
    w = valid.astype(np.float64)
    for _ in range(2):
        count = w.sum(axis=-1)
        safe = np.maximum(count, 1.0)[..., None]
        centre = (points * w[..., None]).sum(axis=-2) / safe
        diff = points - centre[..., None, :]
        weighted = diff * w[..., None]
        # The scatter matrix [[a, b], [b, c]]: the line runs along its major axis, at
        # 0.5 atan2(2b, a - c); the normal is across it (the smallest eigenvalue's vector).
        a = np.einsum("...s,...s->...", weighted[..., 0], diff[..., 0])
        b = np.einsum("...s,...s->...", weighted[..., 0], diff[..., 1])
        c_ = np.einsum("...s,...s->...", weighted[..., 1], diff[..., 1])
        angle = 0.5 * np.arctan2(2.0 * b, a - c_)
        normal = np.stack([-np.sin(angle), np.cos(angle)], axis=-1)
        c = np.einsum("...i,...i->...", normal, centre)
        residual = np.abs(np.einsum("...si,...i->...s", points, normal) - c[..., None])
        spread = np.sqrt((residual**2 * w).sum(axis=-1) / safe[..., 0])
        w = w * (residual <= np.maximum(2.5 * spread, 0.3)[..., None])
    return normal, c, w.sum(axis=-1) >= _MIN_POINTS


def _intersect(n_a: Array, c_a: Array, n_b: Array, c_b: Array) -> Array:
    det = n_a[..., 0] * n_b[..., 1] - n_a[..., 1] * n_b[..., 0]
    det = np.where(np.abs(det) < 1e-9, 1e-9, det)
    x = (c_a * n_b[..., 1] - c_b * n_a[..., 1]) / det
    y = (n_a[..., 0] * c_b - n_b[..., 0] * c_a) / det
    return np.stack([x, y], axis=-1)


def _edge_points(
    gray: NDArray[np.uint8], ideal: Array, cells: int, one_pass: Pass, lens: Undistorter
) -> tuple[Array, NDArray[np.bool_]]:
    """Edge points (M, 4, S, 2) in ideal pixels, and which were found."""
    window_cells, n_along, n_across = one_pass
    along = np.linspace(0.15, 0.85, n_along)
    across = np.linspace(-1.0, 1.0, n_across)  # offsets in units of the half window
    a = ideal
    b = np.roll(ideal, -1, axis=1)
    edge = b - a
    length = np.linalg.norm(edge, axis=-1, keepdims=True)
    direction = edge / np.maximum(length, 1e-9)
    outward = np.stack([direction[..., 1], -direction[..., 0]], axis=-1)
    centre = ideal.mean(axis=1, keepdims=True)
    flip = np.sign(np.einsum("mki,mki->mk", (a + b) / 2 - centre, outward))[..., None]
    outward = outward * np.where(flip == 0, 1.0, flip)
    half = np.clip(window_cells * length / cells, 1.2, 10.0)  # (M, 4, 1)
    base = a[:, :, None, :] + along[None, None, :, None] * edge[:, :, None, :]  # (M, 4, S, 2)
    offsets = half[..., None] * across  # (M, 4, 1, D)
    samples = base[:, :, :, None, :] + offsets[..., None] * outward[:, :, None, None, :]
    pixels = lens.distort(samples).astype(np.float32)
    flat = pixels.reshape(len(ideal), -1, 2)  # remap wants both sides < 32767
    values = cv2.remap(
        gray, flat[..., 0], flat[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    ).astype(np.float64)
    profile = values.reshape(samples.shape[:-1])  # (M, 4, S, D), inside -> outside
    mid = n_across // 2
    dark = profile[..., : mid + 1].min(axis=-1, keepdims=True)
    light = profile[..., mid:].max(axis=-1, keepdims=True)
    level = (dark + light) / 2
    below = profile <= level
    # Scan from the outside in: the first sample at or below the level, and its outer neighbour.
    reversed_below = below[..., ::-1]
    first = np.argmax(reversed_below, axis=-1)
    found = reversed_below.any(axis=-1) & (first > 0) & ((light - dark)[..., 0] >= _MIN_CONTRAST)
    j_below = n_across - 1 - first
    j_above = np.minimum(j_below + 1, n_across - 1)
    rows = profile.reshape(-1, n_across)
    index = np.arange(len(rows))
    i_below = rows[index, j_below.ravel()].reshape(j_below.shape)
    i_above = rows[index, j_above.ravel()].reshape(j_above.shape)
    fraction = (level[..., 0] - i_below) / np.where(i_above > i_below, i_above - i_below, 1.0)
    d = across[j_below] + np.clip(fraction, 0.0, 1.0) * (across[1] - across[0])
    points = base + (d * half)[..., None] * outward[:, :, None, :]
    return points, found


def refine_corners(
    gray: NDArray[np.uint8],
    corners_px: Array,
    cells: int,
    camera: CameraModel | None = None,
    passes: tuple[Pass, ...] = COARSE_PASSES + FINE_PASSES,
) -> tuple[Array, Array, NDArray[np.bool_]]:
    """Refined corners of (M, 4, 2) quads whose sides span `cells` cells (border included),
    with the given passes.

    Returns the corners in distorted pixels, in ideal (undistorted) pixels, and which markers
    were refined (the others keep their input corners). A pass that fails for a marker (an
    edge not found, say a dark neighbour where its white margin should be) leaves that
    marker's corners as the previous pass left them.
    """
    lens = Undistorter(camera)
    corners_px = np.asarray(corners_px, dtype=np.float64).reshape(-1, 4, 2)
    ideal = lens.undistort(corners_px)
    ok = np.zeros(len(ideal), dtype=bool)
    if len(ideal) == 0:
        return corners_px, ideal, ok
    for one_pass in passes:
        points, found = _edge_points(gray, ideal, cells, one_pass, lens)
        normal, c, enough = _fit_lines(points, found)
        new = _intersect(np.roll(normal, 1, axis=1), np.roll(c, 1, axis=1), normal, c)
        side = np.linalg.norm(ideal - np.roll(ideal, -1, axis=1), axis=-1).mean(axis=1)
        moved = np.linalg.norm(new - ideal, axis=-1).max(axis=1)
        good = enough.all(axis=1) & np.isfinite(new).all(axis=(1, 2))
        good &= moved < one_pass[0] * side / cells + 1.0
        ideal = np.where(good[:, None, None], new, ideal)
        ok |= good
    refined = np.where(ok[:, None, None], lens.distort(ideal), corners_px)
    return refined, ideal, ok
