"""Shape, size and orientation of a block from its top face, as a polygon in the world.

Working in the world (metres on the plane of the top face) instead of pixels removes the
perspective: a square top stays square wherever it is in the image, and areas are real.
Shape: a concave outline (low solidity) is an arch; otherwise how much of its minimum-area
rectangle the outline fills tells rectangles (cube or cuboid by the rectangle's aspect, as
Armlab) from circles (cylinder) and triangles (with 3 vertices by polygon approximation).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: Top-face area / edge^2 of each shape of the block set (edge = the cube edge of the size
#: class): cube e x e, cuboid 2e x e, triangle equilateral of side 1.3 e, cylinder of
#: diameter e, arch a 2e x e bar with a semicircular notch of radius 0.4 e.
SHAPE_AREA_FACTORS: dict[str, float] = {
    "cube": 1.0,
    "cuboid": 2.0,
    "triangle": np.sqrt(3.0) / 4.0 * 1.3**2,
    "cylinder": np.pi / 4.0,
    "arch": 2.0 - np.pi * 0.4**2 / 2.0,
}
#: Rotations about the vertical that leave each top view unchanged (0: any angle).
SHAPE_SYMMETRY: dict[str, int] = {"cube": 4, "cuboid": 2, "triangle": 3, "cylinder": 0, "arch": 1}

_MM = 1000.0  # OpenCV's geometry runs on float32 millimetres
ARCH_MAX_SOLIDITY = 0.9  # area / convex-hull area: the U of an arch is ~0.87, a cube ~1
ARCH_MIN_SOLIDITY = 0.75
ARCH_MAX_SOLIDITY_ELONGATED = 0.94  # a 2:1 outline (cubes, cylinders, triangles are ~1:1)
ARCH_MIN_ASPECT = 1.5
RECTANGLE_MIN_FILL = 0.9  # of the minimum-area rectangle
OCCLUDED_RECTANGLE_MIN_FILL = 0.84  # still well above a circle's pi/4
CIRCLE_MIN_FILL = 0.7  # a circle fills pi/4 = 0.785
ROUND_MAX_ASPECT = 1.25
TRIANGLE_MAX_FILL = 0.62  # a triangle fills 1/2
CUBE_MAX_ASPECT = 1.4  # the cuboid is 2:1


@dataclass(frozen=True)
class TopFace:
    shape: str | None  # None: not a block shape
    centroid_xy_m: Array  # area centroid (moments)
    area_m2: float
    yaw_rad: float  # of the minimum-area rectangle's long side, within the shape's symmetry
    vertices: int


def _yaw_within_symmetry(yaw: float, symmetry: int) -> float:
    if symmetry == 0:
        return 0.0
    period = 2.0 * np.pi / symmetry
    return float((yaw + period / 2.0) % period - period / 2.0)


def classify_top_face(polygon_xy_m: Array, occluded: bool = False) -> TopFace:
    """Shape and pose of a top face outline (N, 2) in metres, from moments and approxPolyDP.

    `occluded`: the outline is the hull of what is visible of a face partly hidden by a block
    standing on it. A hidden corner can only lower the rectangle's fill, so rectangles are
    accepted from OCCLUDED_RECTANGLE_MIN_FILL, and their centre and area are the rectangle's.
    """
    points = (np.asarray(polygon_xy_m, dtype=np.float64) * _MM).astype(np.float32)
    points = points.reshape(-1, 1, 2)
    moments = cv2.moments(points)
    area_mm2 = abs(moments["m00"])
    if area_mm2 <= 0.0:
        return TopFace(None, np.full(2, np.nan), 0.0, 0.0, 0)
    centroid = np.array([moments["m10"], moments["m01"]]) / moments["m00"] / _MM
    perimeter = cv2.arcLength(points, True)
    hull_area = cv2.contourArea(cv2.convexHull(points))
    solidity = area_mm2 / hull_area if hull_area > 0 else 0.0
    vertices = len(cv2.approxPolyDP(points, 0.04 * perimeter, True))
    centre, (w, h), angle_deg = cv2.minAreaRect(points)
    long_side_yaw = np.radians(angle_deg if w >= h else angle_deg + 90.0)
    aspect = max(w, h) / max(min(w, h), 1e-9)
    # Area over the minimum-area rectangle's: square/rectangle 1, circle pi/4, triangle 1/2;
    # unlike vertex counts or perimeters it barely moves with blur and pixel staircases.
    rectangularity = area_mm2 / max(w * h, 1e-9)
    if solidity < ARCH_MIN_SOLIDITY:
        shape: str | None = None  # a star, a hand: far more concave than an arch
    elif solidity < ARCH_MAX_SOLIDITY or (
        # a notch half filled by the arch's own inner face, seen obliquely: still a 2:1
        # bar that does not fill its rectangle
        solidity < ARCH_MAX_SOLIDITY_ELONGATED
        and rectangularity < RECTANGLE_MIN_FILL
        and aspect > ARCH_MIN_ASPECT
    ):
        shape = "arch"
    elif rectangularity > (OCCLUDED_RECTANGLE_MIN_FILL if occluded else RECTANGLE_MIN_FILL):
        shape = "cube" if aspect < CUBE_MAX_ASPECT else "cuboid"
        if occluded:
            centroid, area_mm2 = np.asarray(centre, dtype=float) / _MM, w * h
    elif rectangularity > CIRCLE_MIN_FILL and aspect < ROUND_MAX_ASPECT:
        shape = "cylinder"
    elif rectangularity < TRIANGLE_MAX_FILL and vertices == 3:
        shape = "triangle"
    else:
        shape = None
    yaw = long_side_yaw
    if shape == "triangle":  # an edge only fixes it modulo 60 degrees: use a corner
        yaw = _triangle_yaw(points, centroid * _MM)
    elif shape == "arch":  # the notch side (-y of the block) has less area than the other
        towards_plus_y = centroid * _MM - np.asarray(centre)
        across = np.array([-np.sin(long_side_yaw), np.cos(long_side_yaw)])
        yaw = long_side_yaw + (np.pi if towards_plus_y @ across < 0 else 0.0)
    yaw = 0.0 if shape is None else _yaw_within_symmetry(yaw, SHAPE_SYMMETRY[shape])
    return TopFace(shape, centroid, area_mm2 / _MM**2, yaw, vertices)


def _triangle_yaw(points_mm: NDArray, centroid_mm: Array) -> float:
    """Yaw of a triangle whose corner at yaw 0 points along +y (as the block set's): the
    direction to its farthest outline point, which is a corner."""
    offsets = points_mm.reshape(-1, 2) - centroid_mm
    corner = offsets[np.argmax(np.einsum("ij,ij->i", offsets, offsets))]
    return float(np.arctan2(corner[1], corner[0]) - np.pi / 2)


def size_class(shape: str, area_m2: float, sizes_m: dict[str, float]) -> tuple[str, float]:
    """The size class whose edge is nearest (in ratio) to the edge this area implies."""
    edge = float(np.sqrt(area_m2 / SHAPE_AREA_FACTORS[shape]))
    name = min(sizes_m, key=lambda k: abs(np.log(edge / sizes_m[k])))
    return name, edge
