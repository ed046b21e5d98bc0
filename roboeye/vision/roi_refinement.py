"""ROI refinement (RoboEye III-B): four corners per ROI, and the quadrilateral validations.

"geometric": the extreme points of the ROI along the image axes, and along the axes of a
45-degree rotated replica (needed when the quad's sides are parallel to the image axes); the
valid candidate with the larger area wins. "rdp": Ramer-Douglas-Peucker (cv2.approxPolyDP) on
the ordered boundary (the convex hull for the unordered pixel sets of "canny-dfs").

Quads come out clockwise on screen (image y down), float pixels.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from roboeye.vision.params import RoboEyeParams


def _segment_argmin(key: NDArray, starts: NDArray[np.intp], segment: NDArray[np.intp]):
    """Index of the first minimum of `key` within each segment of a concatenation."""
    mins = np.minimum.reduceat(key, starts)
    hits = np.flatnonzero(key == mins[segment])
    # The hits ascend, and so do their segments: each segment's first hit is where it changes.
    first = np.flatnonzero(np.diff(segment[hits], prepend=-1))
    return hits[first]


def order_clockwise(quads: NDArray[np.float64]) -> NDArray[np.float64]:
    """The same corners, per (..., 4, 2) quad, ordered clockwise on screen (y down)."""
    centre = quads.mean(axis=-2, keepdims=True)
    angles = np.arctan2(quads[..., 1] - centre[..., 1], quads[..., 0] - centre[..., 0])
    return np.take_along_axis(quads, np.argsort(angles, axis=-1)[..., None], axis=-2)


def geometric_candidates(
    rois: list[NDArray[np.float64]],
) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
    """Corner candidates (Q, 4, 2) of every ROI and the ROI each came from: the extreme
    points along the image axes and along the axes of the 45-degree rotated replica."""
    lengths = np.array([len(r) for r in rois])
    points = np.concatenate(rois)
    segment = np.repeat(np.arange(len(rois)), lengths)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    u, v = points[:, 0], points[:, 1]
    quads, owners = [], []
    # The rotated replica u' = (u + v)/sqrt2, v' = (v - u)/sqrt2 (scale is irrelevant); its
    # extreme points are brought back by taking the same indices in the original ROI.
    for uu, vv in ((u, v), (u + v, v - u)):
        big = (np.abs(uu).max() + np.abs(vv).max() + 1.0) * 4.0
        keys = (  # min u (then min v), min v (then max u), max u (then max v), max v (min u)
            uu * big + vv,
            vv * big - uu,
            -(uu * big + vv),
            -(vv * big - uu),
        )
        idx = np.stack([_segment_argmin(k, starts, segment) for k in keys], axis=1)
        distinct = np.all(np.diff(np.sort(idx, axis=1), axis=1) > 0, axis=1)
        quads.append(order_clockwise(points[idx[distinct]]))
        owners.append(np.flatnonzero(distinct))
    return np.concatenate(quads), np.concatenate(owners)


def rdp_corners(points: NDArray[np.float64], ordered: bool, rdp_th: float) -> NDArray[np.float64]:
    """Vertices of the RDP approximation with epsilon = rdp_th x diag(ROI bounding box)."""
    curve = points.astype(np.float32).reshape(-1, 1, 2)
    if not ordered:
        curve = cv2.convexHull(curve)
    extent = curve.reshape(-1, 2).max(axis=0) - curve.reshape(-1, 2).min(axis=0)
    epsilon = rdp_th * float(np.hypot(*extent))
    approx = cv2.approxPolyDP(curve, epsilon, closed=True).reshape(-1, 2).astype(np.float64)
    return order_clockwise(approx) if len(approx) == 4 else approx


def validate_quads(
    quads: NDArray[np.float64], params: RoboEyeParams, image_diag: float, pitch_px: float = 1.0
) -> NDArray[np.bool_]:
    """Which (Q, 4, 2) clockwise quads pass every check of III-B (side lengths, internal
    angles, their sum, parallelism of opposite sides).

    `pitch_px`: the contour's pixel size in these coordinates (the search's downscale). A
    corner off by one contour pixel turns a side by up to atan(pitch / length) at each end, so
    the parallelism tolerance grows by that for both opposite sides: a 25 px marker traced at
    half resolution (12 px sides) was rejected at 10 degrees while OpenCV found it."""
    if len(quads) == 0:
        return np.zeros(0, dtype=bool)
    edges = np.roll(quads, -1, axis=1) - quads  # edge i: corner i -> i+1
    lengths = np.linalg.norm(edges, axis=2)
    low = params.roi_side_th_low * image_diag
    ok = np.all((lengths >= low) & (lengths <= params.roi_side_th_high * image_diag), axis=1)
    prev = np.roll(edges, 1, axis=1)  # edge arriving at corner i
    cross = prev[..., 0] * edges[..., 1] - prev[..., 1] * edges[..., 0]
    dot = np.einsum("qij,qij->qi", prev, edges)
    turn = np.degrees(np.arctan2(cross, dot))  # positive = clockwise turn on screen
    interior = 180.0 - turn
    in_range = (interior >= params.roi_angle_th_low) & (interior <= params.roi_angle_th_high)
    ok &= np.all(in_range, axis=1)
    ok &= np.abs(interior.sum(axis=1) - 360.0) <= params.roi_sum_angles_tol
    unit = edges / np.maximum(lengths[..., None], 1e-9)
    for a, b in ((0, 2), (1, 3)):
        cos = np.abs(np.einsum("qi,qi->q", unit[:, a], unit[:, b]))
        quantisation = np.degrees(2.0 * np.arctan(pitch_px / np.minimum(lengths[:, a],
                                                                          lengths[:, b])))
        tolerance = params.roi_parallelism_tol + quantisation
        ok &= np.degrees(np.arccos(np.clip(cos, 0.0, 1.0))) <= tolerance
    return ok


def refine_rois(
    rois: list[NDArray[np.float64]],
    params: RoboEyeParams,
    image_shape: tuple[int, int],
    ordered: bool = True,
    pitch_px: float = 1.0,
) -> NDArray[np.float64]:
    """(Q, 4, 2) valid quads from the ROIs (at most one per ROI); `pitch_px` as in
    validate_quads."""
    image_diag = float(np.hypot(*image_shape[:2]))
    if not rois:
        return np.zeros((0, 4, 2))
    if params.roi_refinement_method == "rdp":
        found = [(i, rdp_corners(points, ordered, params.rdp_th)) for i, points in enumerate(rois)]
        found = [(i, c) for i, c in found if len(c) == 4]
        if not found:
            return np.zeros((0, 4, 2))
        owners = np.array([i for i, _ in found])
        stacked = np.stack([c for _, c in found])
    else:
        stacked, owners = geometric_candidates(rois)
    valid = validate_quads(stacked, params, image_diag, pitch_px)
    area = 0.5 * np.abs(
        np.sum(
            stacked[:, :, 0] * np.roll(stacked[:, :, 1], -1, axis=1)
            - np.roll(stacked[:, :, 0], -1, axis=1) * stacked[:, :, 1],
            axis=1,
        )
    )
    candidates = np.flatnonzero(valid)
    if len(candidates) == 0:
        return np.zeros((0, 4, 2))
    # The largest valid candidate of each ROI.
    ranked = candidates[np.lexsort((-area[candidates], owners[candidates]))]
    _, first = np.unique(owners[ranked], return_index=True)
    return unique_quads(stacked[np.sort(ranked[first])])


def unique_quads(quads: NDArray[np.float64], tolerance_px: float = 2.0) -> NDArray[np.float64]:
    """Drop quads whose every corner is within tolerance of an earlier quad's (the same
    region traced under two thresholds)."""
    if len(quads) < 2:
        return quads
    # Only quads whose centres are within the tolerance can match (the centre is the mean of
    # the corners, whatever the start corner): pairs (later, earlier).
    centres = quads.mean(axis=1)
    near = np.linalg.norm(centres[:, None] - centres[None], axis=-1) <= tolerance_px + 1e-9
    later, earlier = np.nonzero(np.tril(near, k=-1))
    if len(later) == 0:
        return quads
    # Corners of two traces of one region match up to a cyclic shift of the start corner.
    shifted = np.stack([np.roll(quads[earlier], s, axis=1) for s in range(4)], axis=1)
    dist = np.linalg.norm(quads[later][:, None] - shifted, axis=-1).max(axis=-1)
    keep = np.ones(len(quads), dtype=bool)
    keep[later[dist.min(axis=-1) <= tolerance_px]] = False
    return quads[keep]
