"""Calibration patterns (checkerboard, ChArUco) and finding their corners in an image.

Board frame, for both patterns: origin at the bottom-left corner as printed (checkerboard:
the bottom-left inner corner; ChArUco: the bottom-left outer corner of the squares), x to
the right along the rows, y up, z out of the printed face. So a board lying on the table
gives a world frame with z up and the board in the first quadrant.

A checkerboard has no marked corner: its corners are ordered so that the board is seen from
its face and its x axis runs left to right in the image (a 180-degree turn of the board
moves the origin).
Use ChArUco (or markers) when the world origin must not depend on how the board is seen.

Corners are refined by a blurred-saddle model fit (roboeye.calibration.saddles) after
OpenCV's cornerSubPix: on webcam-like views (blur, noise, JPEG, tilted boards) cornerSubPix
alone is off by about 0.05 px median, enough to move the principal point by a pixel and the
focal length by 0.1 %; the saddle fit brings that to about 0.01 px
(benchmarks/calibration.py, docs/BENCHMARKS.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from roboeye.calibration.saddles import refine_saddles
from roboeye.camera_model import CameraModel
from roboeye.errors import UserError

Array = NDArray[np.float64]

#: Fewest ChArUco corners that make a view usable (calibrateCamera needs >= 4 non-collinear).
MIN_CHARUCO_CORNERS = 6
#: Corner refinements: OpenCV's cornerSubPix alone, or followed by the saddle-model fit.
REFINEMENTS = ("saddle", "cornersubpix")


def _check_refinement(refinement: str) -> None:
    if refinement not in REFINEMENTS:
        raise ValueError(f"refinement {refinement!r}: expected one of {', '.join(REFINEMENTS)}")


@dataclass(frozen=True)
class PatternView:
    """Corners of a pattern found in one image: board-frame points and their pixels."""

    object_points_m: Array  # (N, 3), z = 0
    image_points_px: Array  # (N, 2)


@dataclass(frozen=True)
class CheckerboardPattern:
    inner_cols: int
    inner_rows: int
    square_m: float

    def describe(self) -> str:
        return f"{self.inner_cols}x{self.inner_rows} checkerboard of {self.square_m * 1e3:g} mm"

    def board_points_m(self) -> Array:
        """All inner corners in the board frame, row by row from the top row as printed."""
        j, i = np.meshgrid(np.arange(self.inner_cols), np.arange(self.inner_rows))
        x = j.reshape(-1) * self.square_m
        y = (self.inner_rows - 1 - i.reshape(-1)) * self.square_m
        return np.column_stack([x, y, np.zeros_like(x)])

    def detect(self, gray: np.ndarray, refinement: str = "saddle") -> PatternView | None:
        """The classic detector first (a millisecond), the slower SB detector if it fails;
        then cornerSubPix, then (by default) the saddle-model fit."""
        _check_refinement(refinement)
        size = (self.inner_cols, self.inner_rows)
        found, corners = cv2.findChessboardCorners(
            gray, size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        )
        if not found:
            found, corners = cv2.findChessboardCornersSB(gray, size,
                                                         flags=cv2.CALIB_CB_NORMALIZE_IMAGE)
            if not found:
                return None
        criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
        corners = cv2.cornerSubPix(gray, corners.astype(np.float32), (4, 4), (-1, -1), criteria)
        grid = corners.reshape(self.inner_rows, self.inner_cols, 2).astype(float)
        points_m = self.board_points_m()
        pixels = _canonical_order(grid).reshape(-1, 2)
        if refinement == "saddle":
            pixels, _ = refine_saddles(gray, pixels, points_m[:, :2] / self.square_m)
        return PatternView(points_m, pixels)


def _canonical_order(grid: Array) -> Array:
    """Corner grid (rows, cols, 2) ordered as the printed board seen from its face (board y
    up appears as image up, so z points at the camera), the first row's x running left to
    right in the image."""
    along_row = np.mean(grid[:, -1] - grid[:, 0], axis=0)
    up = np.mean(grid[0] - grid[-1], axis=0)
    if along_row[0] * up[1] - along_row[1] * up[0] > 0:  # mirrored: seen from behind
        grid = grid[:, ::-1]
    if grid[-1, -1, 0] < grid[0, 0, 0]:
        grid = grid[::-1, ::-1]
    return grid


@dataclass(frozen=True)
class CharucoPattern:
    squares_x: int
    squares_y: int
    square_m: float
    marker_m: float
    dictionary: str  # OpenCV name, e.g. "DICT_4X4_50"

    def describe(self) -> str:
        return (
            f"{self.squares_x}x{self.squares_y} ChArUco of {self.square_m * 1e3:g} mm squares, "
            f"{self.marker_m * 1e3:g} mm {self.dictionary} markers"
        )

    def board(self) -> cv2.aruco.CharucoBoard:
        return cv2.aruco.CharucoBoard(
            (self.squares_x, self.squares_y), self.square_m, self.marker_m,
            opencv_dictionary(self.dictionary),
        )

    def detect(self, gray: np.ndarray, refinement: str = "saddle") -> PatternView | None:
        """OpenCV's ChArUco detector (corners by marker homography and cornerSubPix), then
        (by default) the saddle-model fit, which leaves out the markers' pixels."""
        _check_refinement(refinement)
        board = self.board()
        corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(gray)
        if ids is None or len(ids) < MIN_CHARUCO_CORNERS:
            return None
        ids = np.asarray(ids).reshape(-1)
        opencv_points = np.asarray(board.getChessboardCorners(), dtype=float)[ids]
        pixels = np.asarray(corners, dtype=float).reshape(-1, 2)
        if refinement == "saddle":
            gap_squares = (self.square_m - self.marker_m) / (2.0 * self.square_m)
            pixels, _ = refine_saddles(gray, pixels, opencv_points[:, :2] / self.square_m,
                                       gap_squares)
        # OpenCV's ChArUco frame has y down from the top edge and z into the board.
        height_m = self.squares_y * self.square_m
        points = np.column_stack([
            opencv_points[:, 0], height_m - opencv_points[:, 1], np.zeros(len(ids))
        ])
        return PatternView(points, pixels)


Pattern = CheckerboardPattern | CharucoPattern


def opencv_dictionary(name: str) -> cv2.aruco.Dictionary:
    """An OpenCV predefined ArUco/AprilTag dictionary by its DICT_* name."""
    key = name if name.startswith("DICT_") else f"DICT_{name.upper()}"
    if not hasattr(cv2.aruco, key):
        raise UserError(f"dictionary {name!r}: not an OpenCV dictionary (e.g. DICT_4X4_50)")
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, key))


def square_corners(length_m: float) -> Array:
    """Marker corners TL, TR, BR, BL in the marker frame (x right, y up, z out)."""
    h = length_m / 2.0
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


def detect_markers(
    image: np.ndarray, dictionary: str, method: str = "opencv",
    camera: CameraModel | None = None,
) -> dict[int, Array]:
    """Corners (4, 2) TL, TR, BR, BL of every marker found, by id, with the project's
    detector (`method` "opencv" or "roboeye"; the camera lets "roboeye" undistort)."""
    from roboeye.vision.detector import MarkerDetector

    result = MarkerDetector(dictionary, method=method, camera=camera).detect(image)
    return {marker.marker_id: np.asarray(marker.corners_px, dtype=float)
            for marker in result.markers}
