"""Slots of a place that takes several objects (a box, a bin), and the runner's memory of
what it put there.

A slot is taken when an object is seen on it, or when the runner put an object on it that the
camera has not seen since: a short cube between taller ones can be hidden from a fixed camera,
and a slot that only looks free must not get a second object stacked on the first. Among the
free slots, those where the camera will see the object's top (in the image, over its
neighbours) come first: a placement the camera cannot check cannot be verified or corrected.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from roboeye.camera_model import CameraModel
from roboeye.daemon.perception import SeenObject
from roboeye.geometry import invert_transform, transform_points

Array = NDArray[np.float64]

#: Slots in units of the slot spacing: the centre, its four neighbours, then the corners.
SLOT_OFFSETS = ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, 1), (1, -1), (-1, -1))


def slot_centres_m(centre_robot_m: Array, spacing_m: float) -> list[Array]:
    """Every slot of a place (robot frame, on the place's plane), in the order they fill."""
    return [centre_robot_m + np.array([dx * spacing_m, dy * spacing_m, 0.0])
            for dx, dy in SLOT_OFFSETS]


@dataclass(frozen=True)
class Footprint:
    """An object standing on the table, as an occluder: its top face centre (robot frame) and
    the radius of its footprint."""

    top_robot_m: Array
    radius_m: float


def footprint_of(obj: SeenObject) -> Footprint:
    radius = obj.profile.grasp_width_m / 2 * math.sqrt(2) if obj.profile else 0.025
    return Footprint(obj.xyz_m.copy(), radius)


def _hits_box(start: Array, end: Array, low: Array, high: Array) -> bool:
    """The segment start-end passes through the axis-aligned box (slab method)."""
    direction = end - start
    t0, t1 = 0.0, 1.0
    for axis in range(3):
        if abs(direction[axis]) < 1e-12:
            if not low[axis] <= start[axis] <= high[axis]:
                return False
            continue
        a = (low[axis] - start[axis]) / direction[axis]
        b = (high[axis] - start[axis]) / direction[axis]
        t0, t1 = max(t0, min(a, b)), min(t1, max(a, b))
        if t0 > t1:
            return False
    return True


def _top_corners(top_robot_m: Array, half_width_m: float) -> list[Array]:
    return [np.add(top_robot_m, [dx * half_width_m, dy * half_width_m, 0.0])
            for dx in (-1, 1) for dy in (-1, 1)]


def visible_top(camera_robot_m: Array, top_robot_m: Array, half_width_m: float,
                others: Iterable[Footprint]) -> bool:
    """The camera sees every corner of a top face (of this half width) past the others,
    each taken as a box as wide as its footprint's circle."""
    corners = _top_corners(top_robot_m, half_width_m)
    for other in others:
        r = other.radius_m
        low = np.array([other.top_robot_m[0] - r, other.top_robot_m[1] - r, 0.0])
        high = np.array([other.top_robot_m[0] + r, other.top_robot_m[1] + r,
                         other.top_robot_m[2]])
        if any(_hits_box(camera_robot_m, corner, low, high) for corner in corners):
            return False
    return True


@dataclass(frozen=True)
class SlotCamera:
    """The fixed camera as the slot choice needs it: where it is and what it frames."""

    T_robot_cam: Array
    model: CameraModel
    margin_px: float = 40.0

    def sees_top(self, top_robot_m: Array, half_width_m: float,
                 others: Iterable[Footprint]) -> bool:
        """The top face is in the image (away from its border) and not hidden by the others."""
        corners = transform_points(invert_transform(self.T_robot_cam),
                                   np.array(_top_corners(top_robot_m, half_width_m)))
        if np.any(corners[:, 2] <= 0.0):
            return False
        uv = self.model.project_points(corners)
        m = self.margin_px
        framed = bool(np.all(uv >= m) and np.all(uv[:, 0] <= self.model.width - 1 - m)
                      and np.all(uv[:, 1] <= self.model.height - 1 - m))
        return framed and visible_top(self.T_robot_cam[:3, 3], top_robot_m, half_width_m,
                                      others)


class PlacedMemory:
    """Where this daemon put objects (robot frame), by world-model key, since it started."""

    def __init__(self) -> None:
        self._placed: dict[str, Footprint] = {}

    def remember(self, key: str, placed: Footprint) -> None:
        self._placed[key] = placed

    def forget(self, key: str) -> None:
        self._placed.pop(key, None)

    def put_on(self, key: str, centre_robot_m: Array, spacing_m: float) -> bool:
        """This daemon put the object on one of the place's slots."""
        placed = self._placed.get(key)
        return placed is not None and any(
            np.linalg.norm(placed.top_robot_m[:2] - slot[:2]) <= spacing_m / 2
            for slot in slot_centres_m(centre_robot_m, spacing_m))

    def standing(self, world: Iterable[SeenObject], exclude: str | None) -> list[Footprint]:
        """The objects on the table: those seen, and those placed and not seen since."""
        world = list(world)
        seen = {o.key for o in world}
        return ([footprint_of(o) for o in world if o.key != exclude]
                + [p for key, p in self._placed.items() if key not in seen and key != exclude])

    def free_slots_m(self, centre_robot_m: Array, spacing_m: float, world: Iterable[SeenObject],
                     placing_key: str, top: tuple[float, float], camera: SlotCamera | None
                     ) -> list[Array]:
        """The place's slots with nothing on them (the object being placed does not take a
        slot it already stands on); those where the camera will see its top (height, half
        width) come first, each group in filling order."""
        others = self.standing(world, placing_key)
        free = [slot for slot in slot_centres_m(centre_robot_m, spacing_m)
                if all(np.linalg.norm(o.top_robot_m[:2] - slot[:2]) > spacing_m / 2
                       for o in others)]
        if camera is None:
            return free
        height, half = top
        seen = [camera.sees_top(np.add(slot, [0.0, 0.0, height]), half, others) for slot in free]
        return ([s for s, v in zip(free, seen, strict=True) if v]
                + [s for s, v in zip(free, seen, strict=True) if not v])
