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


def _extremes(u: NDArray, v: NDArray) -> NDArray[np.intp]:
    """Indices of min u, min v, max u, max v with the paper's tie-breaking on the other axis."""
    key_big = (np.abs(u).max() + np.abs(v).max() + 1.0) * 4.0
    return np.array(
        [
            np.argmin(u * key_big + v),  # leftmost, topmost among ties
            np.argmin(v * key_big - u),  # topmost, rightmost among ties
            np.argmax(u * key_big + v),  # rightmost, bottommost among ties
            np.argmax(v * key_big - u),  # bottommost, leftmost among ties
        ]
    )


def order_clockwise(quad: NDArray[np.float64]) -> NDArray[np.float64]:
    """The same corners ordered clockwise on screen (positive signed area with y down)."""
    centre = quad.mean(axis=0)
    angles = np.arctan2(quad[:, 1] - centre[1], quad[:, 0] - centre[0])
    return quad[np.argsort(angles)]


def geometric_candidates(points: NDArray[np.float64]) -> list[NDArray[np.float64]]:
    """Corner candidates from the axis-aligned and the 45-degree rotated replica."""
    u, v = points[:, 0], points[:, 1]
    out = []
    # Rotating the replica by 45 degrees maps u' = (u + v)/sqrt2, v' = (v - u)/sqrt2; its
    # extreme points are brought back by taking the same indices in the original ROI.
    for uu, vv in ((u, v), (u + v, v - u)):
        idx = np.unique(_extremes(uu, vv))
        if len(idx) == 4:
            out.append(order_clockwise(points[idx]))
    return out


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
    quads: NDArray[np.float64], params: RoboEyeParams, image_diag: float
) -> NDArray[np.bool_]:
    """Which (Q, 4, 2) clockwise quads pass every check of III-B (side lengths, internal
    angles, their sum, parallelism of opposite sides)."""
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
        ok &= np.degrees(np.arccos(np.clip(cos, 0.0, 1.0))) <= params.roi_parallelism_tol
    return ok


def refine_rois(
    rois: list[NDArray[np.float64]],
    params: RoboEyeParams,
    image_shape: tuple[int, int],
    ordered: bool = True,
) -> NDArray[np.float64]:
    """(Q, 4, 2) valid quads from the ROIs (at most one per ROI)."""
    image_diag = float(np.hypot(*image_shape[:2]))
    quads: list[NDArray[np.float64]] = []
    owners: list[int] = []
    for i, points in enumerate(rois):
        if params.roi_refinement_method == "rdp":
            corners = rdp_corners(points, ordered, params.rdp_th)
            if len(corners) == 4:
                quads.append(corners)
                owners.append(i)
        else:
            for corners in geometric_candidates(points):
                quads.append(corners)
                owners.append(i)
    if not quads:
        return np.zeros((0, 4, 2))
    stacked = np.stack(quads)
    valid = validate_quads(stacked, params, image_diag)
    area = 0.5 * np.abs(
        np.sum(
            stacked[:, :, 0] * np.roll(stacked[:, :, 1], -1, axis=1)
            - np.roll(stacked[:, :, 0], -1, axis=1) * stacked[:, :, 1],
            axis=1,
        )
    )
    best: dict[int, int] = {}
    for q in np.flatnonzero(valid):
        owner = owners[q]
        if owner not in best or area[q] > area[best[owner]]:
            best[owner] = q
    return stacked[sorted(best.values())] if best else np.zeros((0, 4, 2))
