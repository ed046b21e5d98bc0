"""ROI extraction (RoboEye III-A): point sets of candidate regions in a grey image.

"adaptth-moore": Matlab-style adaptive threshold (pixel is white when above
(1.6 - sensitivity) x the local statistic), then boundary tracing of the dark regions
(cv2.findContours, Suzuki's border following, which visits the same pixels as Moore-neighbour
tracing with Jacob's stopping criterion). "canny-dfs": Canny edges, then 8-connected
components (cv2.connectedComponentsWithStats labels exactly the components a DFS finds).

Both run on the search image (optionally downscaled) and return ROIs in full-resolution pixel
coordinates (float, OpenCV convention).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np
from numpy.typing import NDArray

from roboeye.vision.params import RoboEyeParams

#: The local statistic is smooth at the neighbourhood's scale: compute it on an image reduced
#: to about this many pixels across the neighbourhood, then resize it back.
_STAT_SAMPLES_PER_WINDOW = 8


def search_downscale(params: RoboEyeParams, width: int) -> int:
    if params.search_downscale is not None:
        return max(1, int(params.search_downscale))
    return 2 if width >= 1280 else 1


def default_neighborhood(shape: tuple[int, int]) -> tuple[int, int]:
    """Matlab's adaptthresh default: 2 * floor(size / 16) + 1 per dimension."""
    return 2 * (shape[0] // 16) + 1, 2 * (shape[1] // 16) + 1


def local_statistic(gray: NDArray[np.uint8], statistic: str, neighborhood: tuple[int, int]):
    """Local mean / Gaussian-weighted mean / median of `gray` over `neighborhood` (rows, cols)."""
    h, w = gray.shape
    reduce = max(1, min(min(neighborhood) // _STAT_SAMPLES_PER_WINDOW, h, w))
    # INTER_AREA is several times faster by an integer factor: reduce the largest part of
    # the image that is a whole number of blocks, and replicate the last rows and columns.
    size = (w // reduce, h // reduce)
    small = cv2.resize(
        gray[: size[1] * reduce, : size[0] * reduce], size, interpolation=cv2.INTER_AREA
    )
    rows = max(1, neighborhood[0] // reduce) | 1
    cols = max(1, neighborhood[1] // reduce) | 1
    if statistic == "mean":
        stat = cv2.blur(small, (cols, rows), borderType=cv2.BORDER_REPLICATE)
    elif statistic == "gaussian":
        stat = cv2.GaussianBlur(
            small,
            (cols, rows),
            sigmaX=(cols - 1) / 6,
            sigmaY=(rows - 1) / 6,
            borderType=cv2.BORDER_REPLICATE,
        )
    else:
        stat = cv2.medianBlur(small, max(3, min(rows, cols, 255) | 1))
    if reduce == 1:
        return stat
    stat = cv2.resize(stat, (size[0] * reduce, size[1] * reduce), interpolation=cv2.INTER_LINEAR)
    right, bottom = w - stat.shape[1], h - stat.shape[0]
    if right or bottom:
        stat = cv2.copyMakeBorder(stat, 0, bottom, 0, right, cv2.BORDER_REPLICATE)
    return stat


def adaptive_threshold(
    gray: NDArray[np.uint8], params: RoboEyeParams, window_ratio: float = 1.0
) -> NDArray[np.uint8]:
    """255 where the pixel is dark (not above (1.6 - sensitivity) x local statistic), else 0;
    `window_ratio` scales the neighbourhood."""
    rows, cols = params.adaptth_neighborhood or default_neighborhood(gray.shape)
    neighborhood = (max(3, int(rows * window_ratio)) | 1, max(3, int(cols * window_ratio)) | 1)
    stat = local_statistic(gray, params.adaptth_statistic, neighborhood)
    factor = 1.6 - params.adaptth_sensitivity
    threshold = cv2.convertScaleAbs(stat, alpha=factor)  # saturates at 255
    return cv2.compare(gray, threshold, cv2.CMP_LE)


def _to_full(points_search: NDArray, scale: int) -> NDArray[np.float64]:
    points = points_search.astype(np.float64)
    return points if scale == 1 else (points + 0.5) * scale - 0.5


def extract_adaptth_moore(
    gray_search: NDArray[np.uint8], params: RoboEyeParams, scale: int
) -> list[NDArray[np.float64]]:
    """Ordered boundaries (N, 2) of the dark regions with at least roi_size_th points,
    traced under the large window and (if set) the small one. The two run in parallel
    threads: OpenCV releases the GIL, as its own detector uses both cores."""
    min_points = max(8, params.roi_size_th // scale)
    max_points = max_boundary_points(params, gray_search.shape)

    def trace(ratio: float) -> list[NDArray[np.float64]]:
        binary = adaptive_threshold(gray_search, params, ratio)
        # Outer boundaries of the dark regions only: a hole's boundary (a white region) is
        # never a marker's black border.
        contours, hierarchy = cv2.findContours(binary, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
        if hierarchy is None:
            return []
        points = np.fromiter(map(len, contours), dtype=np.intp, count=len(contours))
        keep = (hierarchy[0, :, 3] < 0) & (points >= min_points) & (points <= max_points)
        return [_to_full(contours[i].reshape(-1, 2), scale) for i in np.flatnonzero(keep)]

    if params.adaptth_small_window_ratio <= 0:
        return trace(1.0)
    small = _second_thread().submit(trace, params.adaptth_small_window_ratio)
    return trace(1.0) + small.result()


_POOL: list[ThreadPoolExecutor] = []


def _second_thread() -> ThreadPoolExecutor:
    """One worker thread kept for the process: starting a thread per frame costs more than
    the small window's trace saves."""
    if not _POOL:
        _POOL.append(ThreadPoolExecutor(max_workers=1, thread_name_prefix="roi-extraction"))
    return _POOL[0]


def max_boundary_points(params: RoboEyeParams, shape: tuple[int, int]) -> int:
    """More boundary pixels than this cannot trace a quad with sides <= roi_side_th_high
    (8-connected tracing visits at most 2 pixels per pixel of side length, both ways round)."""
    return int(8 * params.roi_side_th_high * np.hypot(*shape)) + 8


def canny_edges(
    gray_search: NDArray[np.uint8], params: RoboEyeParams, scale: int = 1
) -> NDArray[np.uint8]:
    """Canny with thresholds relative to the largest gradient magnitude (Matlab's `edge`),
    after a Gaussian of sigma sqrt(2) full-resolution pixels (Matlab's default)."""
    smooth = cv2.GaussianBlur(gray_search, (0, 0), np.sqrt(2.0) / scale)
    dx = cv2.Sobel(smooth, cv2.CV_16S, 1, 0)
    dy = cv2.Sobel(smooth, cv2.CV_16S, 0, 1)
    magnitude = cv2.magnitude(dx.astype(np.float32), dy.astype(np.float32))
    top = float(magnitude.max()) or 1.0
    return cv2.Canny(dx, dy, params.canny_th_low * top, params.canny_th_high * top, L2gradient=True)


def extract_canny_dfs(
    gray_search: NDArray[np.uint8], params: RoboEyeParams, scale: int
) -> list[NDArray[np.float64]]:
    """Pixel sets (N, 2), unordered, of the 8-connected edge components that are big enough
    and whose bounding box could hold a marker."""
    edges = canny_edges(gray_search, params, scale)
    _, labels, stats, _ = cv2.connectedComponentsWithStats(edges, connectivity=8)
    min_points = max(8, params.roi_size_th // scale)
    diag = float(np.hypot(*gray_search.shape))
    max_box = params.roi_side_th_high * diag * 1.5
    min_box = max(params.roi_side_th_low * diag, 3.0)
    _, _, w, h, area = stats[1:].T
    big_enough = (area >= min_points) & (np.maximum(w, h) <= max_box)
    keep = np.flatnonzero(big_enough & (np.minimum(w, h) >= min_box)) + 1
    rois = []
    for label in keep:
        x0, y0, w0, h0 = stats[label, :4]
        ys, xs = np.nonzero(labels[y0 : y0 + h0, x0 : x0 + w0] == label)
        rois.append(_to_full(np.column_stack([xs + x0, ys + y0]), scale))
    return rois


def extract_rois(gray: NDArray[np.uint8], params: RoboEyeParams) -> list[NDArray[np.float64]]:
    """ROIs of a full-resolution grey image with the configured method."""
    scale = search_downscale(params, gray.shape[1])
    small = gray
    if scale > 1:
        h, w = gray.shape
        small = cv2.resize(gray, (w // scale, h // scale), interpolation=cv2.INTER_AREA)
    if params.roi_extraction_method == "canny-dfs":
        return extract_canny_dfs(small, params, scale)
    return extract_adaptth_moore(small, params, scale)
