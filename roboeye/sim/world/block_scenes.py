"""Seeded scenes of colour blocks on the table, with ground truth in the world frame.

Blocks are the renderer's prisms: 6 colours x 2 sizes (Armlab's 25 and 38 mm) x 5 shapes
(cube, cuboid, triangle, arch, cylinder). Every footprint polygon has its area centroid at
the prism origin, so the ground-truth centroid is the top-face centre
`T_world_prism @ (0, 0, height)`. Lighting conditions cover +-40 % brightness and
colour-temperature shifts (per-channel gains, as a warm or cool lamp).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from roboeye.camera_model import CameraModel
from roboeye.geometry import look_at, make_transform, rot_z
from roboeye.sim.render.renderer import Lighting, Prism, Scene

Array = NDArray[np.float64]

#: Saturated toy-block colours (BGR, 8-bit).
BLOCK_COLOURS_BGR: dict[str, tuple[int, int, int]] = {
    "red": (40, 30, 200),
    "orange": (20, 120, 235),
    "yellow": (30, 205, 225),
    "green": (60, 165, 40),
    "blue": (195, 95, 25),
    "purple": (150, 40, 125),
}
#: Edge of the cube of each size class (Armlab's blocks; profiles/objects/blocks.toml).
BLOCK_SIZES_M: dict[str, float] = {"small": 0.025, "large": 0.038}
SHAPES = ("cube", "cuboid", "triangle", "arch", "cylinder")

#: Lighting conditions: name -> (brightness, colour-temperature gains B, G, R).
LIGHTING_CONDITIONS: dict[str, tuple[float, tuple[float, float, float]]] = {
    "nominal": (1.0, (1.0, 1.0, 1.0)),
    "bright+40%": (1.4, (1.0, 1.0, 1.0)),
    "dark-40%": (0.6, (1.0, 1.0, 1.0)),
    "warm": (1.0, (0.75, 0.95, 1.15)),  # tungsten-like: less blue, more red
    "cool": (1.0, (1.15, 1.0, 0.8)),  # daylight/LED-like: more blue
    "dark-40%+warm": (0.6, (0.75, 0.95, 1.15)),
    "bright+40%+cool": (1.4, (1.15, 1.0, 0.8)),
}


def _centred(polygon: Array) -> Array:
    """The polygon shifted so its area centroid is the origin (counter-clockwise)."""
    x, y = polygon[:, 0], polygon[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2.0
    centroid = np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6.0 * area)
    polygon = polygon - centroid
    return polygon if area > 0 else polygon[::-1]


def footprint_polygon(shape: str, edge_m: float) -> Array:
    """Top view (N, 2) of a block of the given shape and cube edge, centroid at the origin."""
    e = edge_m
    if shape == "cube":
        return _centred(np.array([[-e, -e], [e, -e], [e, e], [-e, e]]) / 2.0)
    if shape == "cuboid":
        return _centred(np.array([[-e, -e / 2], [e, -e / 2], [e, e / 2], [-e, e / 2]]))
    if shape == "triangle":
        side = 1.3 * e
        angles = np.pi / 2 + np.arange(3) * 2 * np.pi / 3
        return _centred(side / np.sqrt(3) * np.column_stack([np.cos(angles), np.sin(angles)]))
    if shape == "cylinder":
        angles = np.linspace(0.0, 2 * np.pi, 64, endpoint=False)
        return _centred(e / 2 * np.column_stack([np.cos(angles), np.sin(angles)]))
    if shape == "arch":  # a 2e x e bar with a semicircular notch in one long side: a "U"
        radius = 0.4 * e
        arc = np.linspace(np.pi, 0.0, 24)  # counter-clockwise walk: the notch bulges inwards
        notch = np.column_stack([radius * np.cos(arc), -e / 2 + radius * np.sin(arc)])
        outline = [[-e, -e / 2], *notch.tolist(), [e, -e / 2], [e, e / 2], [-e, e / 2]]
        return _centred(np.array(outline))
    raise ValueError(f"shape {shape!r}: expected one of {', '.join(SHAPES)}")


@dataclass(frozen=True)
class BlockTruth:
    colour: str
    shape: str
    size: str
    centroid_world: Array  # top-face centre (3,)
    yaw_rad: float
    height_m: float  # of this block's top face above the table
    prism_index: int  # into scene.prisms (renderer label = 1 + index)


def block_prism(
    colour: str,
    shape: str,
    size: str,
    xy_world: Sequence[float],
    yaw_rad: float,
    base_z_m: float = 0.0,
) -> Prism:
    T_world_prism = make_transform(rot_z(yaw_rad), [xy_world[0], xy_world[1], base_z_m])
    return Prism(
        footprint_polygon(shape, BLOCK_SIZES_M[size]),
        BLOCK_SIZES_M[size],  # as tall as its cube edge
        T_world_prism,
        BLOCK_COLOURS_BGR[colour],
    )


#: Three stacks (world xy -> blocks bottom first, each a colour and a size): one block, two,
#: three, squared up as Armlab stacks them (the bottom large block's top face hidden whole).
THREE_STACKS: dict[tuple[float, float], list[tuple[str, str]]] = {
    (0.09, 0.05): [("green", "large")],
    (-0.09, 0.05): [("red", "large"), ("blue", "small")],
    (0.0, -0.06): [("yellow", "large"), ("purple", "large"), ("orange", "small")],
}


def stack_prisms(stacks: dict[tuple[float, float], list[tuple[str, str]]]
                 ) -> tuple[list[Prism], dict[str, tuple[int, float]]]:
    """The stacks' cubes, and by colour each block's level (0 at the bottom) and the height
    of its top face."""
    prisms, truth = [], {}
    for xy, stack in stacks.items():
        base = 0.0
        for level, (colour, size) in enumerate(stack):
            prisms.append(block_prism(colour, "cube", size, xy, 0.0, base_z_m=base))
            base += BLOCK_SIZES_M[size]
            truth[colour] = (level, base)
    return prisms, truth


def truth_of(prism: Prism, colour: str, shape: str, size: str, index: int) -> BlockTruth:
    T = prism.T_world_prism
    top = T @ np.array([0.0, 0.0, prism.height_m, 1.0])
    yaw = float(np.arctan2(T[1, 0], T[0, 0]))
    return BlockTruth(colour, shape, size, top[:3], yaw, float(top[2]), index)


def lighting(condition: str) -> Lighting:
    brightness, gains = LIGHTING_CONDITIONS[condition]
    return Lighting(brightness=brightness, colour_temperature_gain_bgr=gains)


def overhead_camera(
    width: int = 1280,
    height: int = 720,
    focal_px: float = 900.0,
    height_m: float = 0.7,
    tilt_deg: float = 10.0,
) -> tuple[CameraModel, Array]:
    """A webcam `height_m` above the table looking at its centre, `tilt_deg` off vertical
    (Armlab's overhead camera, Visarm's survey pose). Returns the camera and T_cam_world."""
    K = [[focal_px, 0, width / 2 - 0.5], [0, focal_px, height / 2 - 0.5], [0, 0, 1]]
    eye = [0.0, -height_m * np.tan(np.radians(tilt_deg)), height_m]
    return CameraModel(width, height, K), look_at(eye, [0.0, 0.0, 0.0])


def all_block_kinds(shapes: Sequence[str] = SHAPES) -> list[tuple[str, str, str]]:
    """Every (colour, shape, size) combination."""
    return list(itertools.product(BLOCK_COLOURS_BGR, shapes, BLOCK_SIZES_M))


def block_grid_scene(
    rng: np.random.Generator,
    kinds: Sequence[tuple[str, str, str]],
    condition: str = "nominal",
    area_m: tuple[float, float] = (0.77, 0.44),
    cell_m: float = 0.11,
) -> tuple[Scene, list[BlockTruth]]:
    """Blocks on a jittered grid (shuffled cells, random yaw, +-1 cm): 9 cm between
    cells at least, more than any footprint (the large cuboid's diagonal is 85 mm)."""
    cols, rows = int(area_m[0] // cell_m), int(area_m[1] // cell_m)
    if len(kinds) > cols * rows:
        raise ValueError(f"{len(kinds)} blocks do not fit a {cols} x {rows} grid")
    cells = rng.permutation(cols * rows)[: len(kinds)]
    prisms, truths = [], []
    for index, ((colour, shape, size), cell) in enumerate(zip(kinds, cells, strict=True)):
        centre = np.array(
            [
                (cell % cols + 0.5) * cell_m - cols * cell_m / 2,
                (cell // cols + 0.5) * cell_m - rows * cell_m / 2,
            ]
        )
        xy = centre + rng.uniform(-0.01, 0.01, 2)
        prism = block_prism(colour, shape, size, xy, float(rng.uniform(-np.pi, np.pi)))
        prisms.append(prism)
        truths.append(truth_of(prism, colour, shape, size, index))
    return Scene(prisms=prisms, lighting=lighting(condition)), truths


def stacked_pair(
    bottom: tuple[str, str, str],
    top: tuple[str, str, str],
    xy_world: Sequence[float],
    yaw_rad: float = 0.0,
) -> tuple[list[Prism], list[BlockTruth]]:
    """A block standing on another (top's base on bottom's top face), both with truth."""
    lower = block_prism(*bottom, xy_world, yaw_rad)
    upper = block_prism(*top, xy_world, yaw_rad + 0.3, base_z_m=lower.height_m)
    return [lower, upper], [truth_of(lower, *bottom, 0), truth_of(upper, *top, 1)]
