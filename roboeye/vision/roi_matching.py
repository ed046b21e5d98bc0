"""ROI matching (RoboEye III-C): read each quad's cells and look them up in the dictionary.

Per quad: Otsu's threshold over its padded bounding box, the homography from the quad to a
roi_h_side x roi_h_side square (the paper's DLT, as for the pose), the square downsampled to
the (n + 2) x (n + 2) cell grid (mean grey of each cell's central half) and binarised with
the Otsu threshold, the black border checked, and the n x n data cells matched over four
rotations by Hamming distance. (Averaging grey before thresholding, rather than after,
keeps cells of 2 px or less readable when blur mixes neighbours.)
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from roboeye.vision.dictionary import Dictionary
from roboeye.vision.params import RoboEyeParams
from roboeye.vision.pose import homography_dlt


@dataclass(frozen=True)
class Match:
    corners_px: NDArray[np.float64]  # (4, 2) TL, TR, BR, BL of the marker
    marker_id: int
    hamming: int
    quad_index: int  # which input quad
    order: NDArray[np.intp]  # corners_px = quads[quad_index][order]


def otsu_thresholds(
    gray: NDArray[np.uint8], quads: NDArray[np.float64], params: RoboEyeParams
) -> NDArray[np.float64]:
    """Otsu's threshold over each quad's padded bounding box (NaN for a degenerate box)."""
    h, w = gray.shape
    pad = params.roi_bb_padding
    low = np.maximum(np.floor(quads.min(axis=1)).astype(int) - pad, 0)
    high = np.minimum(np.ceil(quads.max(axis=1)).astype(int) + pad + 1, (w, h))
    out = np.full(len(quads), np.nan)
    for q, ((x0, y0), (x1, y1)) in enumerate(zip(low, high, strict=True)):
        crop = gray[y0:y1, x0:x1]
        if crop.size < 16:
            continue
        out[q], _ = cv2.threshold(crop, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    return out


def read_cells(
    gray: NDArray[np.uint8], quads: NDArray[np.float64], cells: int, params: RoboEyeParams
) -> tuple[NDArray[np.uint8], NDArray[np.bool_]]:
    """(Q, cells, cells) grids of 0/1 (1 = white) seen through the clockwise quads, and which
    quads could hold a marker (enough contrast, cells uniform).

    The warp to the roi_h_side square is evaluated only where the downsampling reads it, the
    central half of each cell, for all quads in one cv2.remap call: the same numbers as
    warpPerspective followed by cell means, without the per-quad calls.
    """
    quads = np.asarray(quads, dtype=np.float64).reshape(-1, 4, 2)
    thresholds = otsu_thresholds(gray, quads, params)
    side = float(params.roi_h_side)
    cell = side / cells
    k = max(2, round(cell / 2))  # warped pixels across a cell's central half
    offsets = cell / 4 + (np.arange(k) + 0.5) * (cell / 2) / k
    ticks = (np.arange(cells)[:, None] * cell + offsets[None]).reshape(-1) - 0.5
    gx, gy = np.meshgrid(ticks, ticks)  # warped-square pixel centres, rows = y
    square = np.array([[0.0, 0.0], [side, 0.0], [side, side], [0.0, side]]) - 0.5
    # Quad corners are pixel centres: the square's edges are at -0.5 and side - 0.5.
    H = homography_dlt(np.broadcast_to(square, quads.shape), quads)  # square -> image
    points = np.stack([gx.ravel(), gy.ravel(), np.ones(gx.size)])
    mapped = H @ points  # (Q, 3, P)
    uv = (mapped[:, :2] / mapped[:, 2:]).transpose(0, 2, 1).astype(np.float32)
    values = cv2.remap(
        gray, uv[..., 0], uv[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    ).astype(np.float64)
    samples = values.reshape(len(quads), cells, k, cells, k)
    means = samples.mean(axis=(2, 4))
    threshold = np.nan_to_num(thresholds, nan=255.0)[:, None, None]
    white = means > threshold
    # A marker's cells are uniform; a finer pattern read on this grid has cells split by its
    # own cell edges (a 5x5 print seen as 4x4 matches some code 1 time in 300 otherwise).
    agree = (samples > threshold[..., None, None]) == white[:, :, None, :, None]
    mixed = (agree.mean(axis=(2, 4)) < 0.75).sum(axis=(1, 2))
    # Contrast between the two classes of cells: a uniform patch holds no marker.
    n_white = white.sum(axis=(1, 2))
    n_black = cells * cells - n_white
    white_mean = (means * white).sum(axis=(1, 2)) / np.maximum(n_white, 1)
    black_mean = (means * ~white).sum(axis=(1, 2)) / np.maximum(n_black, 1)
    valid = (
        np.isfinite(thresholds)
        & (n_white > 0)
        & (n_black > 0)
        & (white_mean - black_mean >= params.roi_min_contrast)
        & (mixed <= params.roi_mixed_cells_max * cells * cells)
    )
    return white.astype(np.uint8), valid


def match_rois(
    gray: NDArray[np.uint8],
    quads: NDArray[np.float64],
    dictionary: Dictionary,
    params: RoboEyeParams,
) -> list[Match]:
    """Dictionary markers among the quads, corners reordered TL, TR, BR, BL."""
    n = dictionary.marker_size
    if len(quads) == 0:
        return []
    grids, valid = read_cells(gray, quads, n + 2, params)
    ring = 4 * (n + 1)
    border = grids.sum(axis=(1, 2)) - grids[:, 1:-1, 1:-1].sum(axis=(1, 2))
    kept = np.flatnonzero(valid & (border <= params.roi_border_errors_max * ring))
    if len(kept) == 0:
        return []
    grids = grids[kept, 1:-1, 1:-1]
    ids, rotations, distances = dictionary.match(grids)
    max_distance = params.roi_hamming_th
    if params.roi_error_correction_rate is not None:
        capacity = int(params.roi_error_correction_rate * dictionary.max_correction_bits)
        max_distance = min(max_distance, capacity)
    matches = []
    for q, marker_id, k, distance in zip(kept, ids, rotations, distances, strict=True):
        if distance <= max_distance:
            # Observed grid = rot90(code, k): the marker's corner i sits at quad corner i - k.
            order = (np.arange(4) - k) % 4
            matches.append(Match(quads[q][order], int(marker_id), int(distance), q, order))
    return deduplicate(matches)


def deduplicate(matches: list[Match]) -> list[Match]:
    """One match per physical marker: of overlapping matches keep the lowest Hamming
    distance, then the larger quad."""
    if len(matches) < 2:
        return matches
    corners = np.stack([m.corners_px for m in matches])
    box_area = np.ptp(corners[:, :, 0], axis=1) * np.ptp(corners[:, :, 1], axis=1)
    order = np.lexsort((-box_area, [m.hamming for m in matches]))
    centres = corners.mean(axis=1)
    size = np.linalg.norm(corners[:, 0] - corners[:, 2], axis=1)
    # near[i, j]: the centre of j is within 0.3 x the size of i of the centre of i.
    near = np.linalg.norm(centres[:, None] - centres[None], axis=-1) <= 0.3 * size[:, None]
    kept: list[int] = []
    for i in order.tolist():
        if not near[i, kept].any():
            kept.append(i)
    return [matches[i] for i in kept]
