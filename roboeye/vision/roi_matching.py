"""ROI matching (RoboEye III-C): read each quad's cells and look them up in the dictionary.

Per quad: Otsu's threshold over its padded bounding box, the homography from the quad to a
roi_h_side x roi_h_side square (warpPerspective), the square downsampled to the (n + 2) x
(n + 2) cell grid (mean grey of each cell's central half) and binarised with the Otsu
threshold, the black border checked, and the n x n data cells matched over four rotations by
Hamming distance. (Averaging grey before thresholding, rather than after, keeps cells of
2 px or less readable when blur mixes neighbours.)
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from roboeye.vision.dictionary import Dictionary
from roboeye.vision.params import RoboEyeParams


@dataclass(frozen=True)
class Match:
    corners_px: NDArray[np.float64]  # (4, 2) TL, TR, BR, BL of the marker
    marker_id: int
    hamming: int
    quad_index: int  # which input quad
    order: NDArray[np.intp]  # corners_px = quads[quad_index][order]


def read_cells(
    gray: NDArray[np.uint8], quad: NDArray[np.float64], cells: int, params: RoboEyeParams
) -> NDArray[np.uint8] | None:
    """(cells, cells) grid of 0/1 (1 = white) seen through the clockwise `quad`, or None
    when the bounding box has too little contrast to hold a marker."""
    h, w = gray.shape
    pad = params.roi_bb_padding
    x0, y0 = np.maximum(np.floor(quad.min(axis=0)).astype(int) - pad, 0)
    x1, y1 = np.minimum(np.ceil(quad.max(axis=0)).astype(int) + pad + 1, (w, h))
    crop = gray[y0:y1, x0:x1]
    if crop.size < 16:
        return None
    threshold, _ = cv2.threshold(crop, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    bright = crop > threshold
    if bright.all() or not bright.any():
        return None
    if float(crop[bright].mean()) - float(crop[~bright].mean()) < params.roi_min_contrast:
        return None
    side = params.roi_h_side
    square = np.array([[0, 0], [side, 0], [side, side], [0, side]], dtype=np.float32)
    # Quad corners are pixel centres: the square's edges are at -0.5 and side - 0.5.
    H = cv2.getPerspectiveTransform((quad - (x0, y0)).astype(np.float32), square - 0.5)
    warped = cv2.warpPerspective(crop, H, (side, side), flags=cv2.INTER_LINEAR)
    integral = cv2.integral(warped)
    cell = side / cells
    starts = np.arange(cells) * cell
    lo = np.round(starts + cell / 4).astype(int)
    hi = np.maximum(np.round(starts + 3 * cell / 4).astype(int), lo + 1)
    sums = (
        integral[hi[:, None], hi[None, :]]
        - integral[lo[:, None], hi[None, :]]
        - integral[hi[:, None], lo[None, :]]
        + integral[lo[:, None], lo[None, :]]
    )
    area = (hi - lo)[:, None] * (hi - lo)[None, :]
    return (sums > area * threshold).astype(np.uint8)


def border_errors(grid: NDArray[np.uint8]) -> int:
    """White cells in the outer ring (the border must be black)."""
    return int(grid.sum() - grid[1:-1, 1:-1].sum())


def match_rois(
    gray: NDArray[np.uint8],
    quads: NDArray[np.float64],
    dictionary: Dictionary,
    params: RoboEyeParams,
) -> list[Match]:
    """Dictionary markers among the quads, corners reordered TL, TR, BR, BL."""
    n = dictionary.marker_size
    ring = 4 * (n + 1)
    grids, kept = [], []
    for q, quad in enumerate(quads):
        grid = read_cells(gray, quad, n + 2, params)
        if grid is not None and border_errors(grid) <= params.roi_border_errors_max * ring:
            grids.append(grid[1:-1, 1:-1])
            kept.append(q)
    if not grids:
        return []
    ids, rotations, distances = dictionary.match(np.stack(grids))
    max_distance = min(params.roi_hamming_th, dictionary.max_correction_bits)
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

    def key(m: Match) -> tuple[int, float]:
        return m.hamming, -float(np.ptp(m.corners_px[:, 0]) * np.ptp(m.corners_px[:, 1]))

    kept: list[Match] = []
    for match in sorted(matches, key=key):
        centre = match.corners_px.mean(axis=0)
        size = float(np.linalg.norm(match.corners_px[0] - match.corners_px[2]))
        if all(np.linalg.norm(centre - k.corners_px.mean(axis=0)) > 0.3 * size for k in kept):
            kept.append(match)
    return kept
