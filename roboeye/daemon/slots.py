"""Slots of a place that takes several objects (a box, a bin), and the runner's memory of
what it put there.

A place is a square on the table (its size and turn from the config): a slot is used only
when the whole footprint of the object put on it lies inside the place, whatever way the
object lands turned (its footprint's circle); a place smaller than the object offers its
centre alone. An object counts as on its place when its centre, as the camera sees it, is
inside the square.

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

#: Rings of slots about a place's centre at most (9 x 9 slots): a large place with a small
#: spacing does not make the slot choice slow.
MAX_RINGS = 4
#: Room for rounding when a footprint touches a place's edge exactly (metres).
EDGE_EPS_M = 1e-9
#: A block put this close to the height it is seen at stands where it was put: two blocks
#: cannot share a spot at one height, so the one seen is the one put there (by a new key).
SAME_HEIGHT_M = 0.005


@dataclass(frozen=True)
class PlaceArea:
    """A place's footprint on the table: a square of side `side_m` about `centre_robot_m`
    (robot frame, on the place's plane), its sides turned `yaw_rad` about the robot's z."""

    centre_robot_m: Array
    side_m: float
    yaw_rad: float = 0.0

    def _axes(self) -> Array:
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        return np.array([[c, s], [-s, c]])

    def local_xy(self, xyz_robot_m: Array) -> Array:
        """A point's horizontal offset from the centre, along the place's sides."""
        return self._axes() @ (np.asarray(xyz_robot_m, float)[:2] - self.centre_robot_m[:2])

    def contains(self, xyz_robot_m: Array, radius_m: float = 0.0) -> bool:
        """The point (with a circle of this radius about it) is inside the square."""
        reach = self.side_m / 2 - radius_m + EDGE_EPS_M
        return bool(np.all(np.abs(self.local_xy(xyz_robot_m)) <= reach))

    def error_m(self, xyz_robot_m: Array) -> float:
        """The point's horizontal distance from the centre."""
        return float(np.linalg.norm(np.asarray(xyz_robot_m, float)[:2]
                                    - self.centre_robot_m[:2]))

    def slot_centres_m(self, spacing_m: float, radius_m: float) -> list[Array]:
        """The slots a footprint of this radius fits on (a grid `spacing_m` apart along the
        sides, centre first, then ring by ring, at most MAX_RINGS); the centre alone when none
        fits."""
        room = self.side_m / 2 - radius_m
        n = min(MAX_RINGS, math.floor(room / spacing_m + 1e-9)) if room >= 0 else 0
        steps = sorted(((i, j) for i in range(-n, n + 1) for j in range(-n, n + 1)),
                       key=lambda ij: (max(abs(ij[0]), abs(ij[1])), abs(ij[0]) + abs(ij[1])))
        back = self._axes().T  # the place's axes to the robot's
        return [self.centre_robot_m + np.array([*(back @ (spacing_m * np.array(ij))), 0.0])
                for ij in steps]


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


def seen_on_plane(camera_m: Array, top_m: Array, plane_z_m: float) -> Array:
    """Where the camera's ray through `top_m` meets the plane z = `plane_z_m`: where a block
    whose top is at `top_m` is located when taken to stand on the table (its top that high)."""
    along = np.asarray(top_m, float) - camera_m
    if abs(along[2]) < 1e-9:  # level with the camera: never on a table below it
        return np.asarray(top_m, float)
    return camera_m + (plane_z_m - camera_m[2]) / along[2] * along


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


@dataclass(frozen=True)
class Placing:
    """The object being put on a place, as the slot choice needs it."""

    key: str  # its world-model key: it does not take a slot it already stands on
    radius_m: float  # its footprint's circle (any way it lands turned)
    top_height_m: float  # its top face above the place
    top_half_m: float  # half the width of the top face the camera must see


class PlacedMemory:
    """Where this daemon put objects (robot frame), by world-model key, since it started."""

    def __init__(self) -> None:
        self._placed: dict[str, Footprint] = {}

    def remember(self, key: str, placed: Footprint) -> None:
        self._placed[key] = placed

    def forget(self, key: str) -> None:
        self._placed.pop(key, None)

    def put_on(self, key: str, area: PlaceArea) -> bool:
        """This daemon put the object on the place (its centre inside the place)."""
        placed = self._placed.get(key)
        return placed is not None and area.contains(placed.top_robot_m)

    def standing_by_key(self, world: Iterable[SeenObject], exclude: str | None,
                        camera_m: Array | None = None) -> dict[str, Footprint]:
        """The objects on the table, by key: those seen, and those placed and not seen since.
        A block is located on the plane of its top as if it stood on the table: one this
        daemon put higher (on another) and sees where the camera would see it (`camera_m`,
        robot frame) keeps where it was put, at its height (as its placement check measured
        it), under the key it is seen by now (tracking may give it a new one)."""
        world = list(world)
        placed = {k: p for k, p in self._placed.items() if k != exclude}
        out: dict[str, Footprint] = {}
        for obj in world:
            key = self._put_there(obj, placed, camera_m)
            footprint = footprint_of(obj)
            if key is not None:
                spot = placed.pop(key)
                if spot.top_robot_m[2] >= obj.xyz_m[2] + SAME_HEIGHT_M:  # on another block
                    footprint = spot
            if obj.key != exclude:  # the excluded one takes its placed twin out too
                out[obj.key] = footprint
        seen = {o.key for o in world}
        out.update({key: p for key, p in placed.items() if key not in seen})
        return out

    @staticmethod
    def _put_there(obj: SeenObject, placed: dict[str, Footprint], camera_m: Array | None
                   ) -> str | None:
        """The key of a block of `obj`'s colour that this daemon put where the camera would
        see it where it sees `obj` (at the same place when `camera_m` is not known): as high
        as `obj` is located (on the table: a new track of the same block) or higher (on
        another block)."""
        if obj.kind != "block":
            return None
        colour = obj.key.split("#")[0]  # "block:<colour>#<track>" (perception.py)
        for key, spot in placed.items():
            if key.split("#")[0] != colour or spot.top_robot_m[2] < obj.xyz_m[2] - SAME_HEIGHT_M:
                continue
            where = (spot.top_robot_m if camera_m is None
                     else seen_on_plane(camera_m, spot.top_robot_m, float(obj.xyz_m[2])))
            if np.linalg.norm(where[:2] - obj.xyz_m[:2]) <= footprint_of(obj).radius_m:
                return key
        return None

    def standing(self, world: Iterable[SeenObject], exclude: str | None) -> list[Footprint]:
        """The objects on the table: those seen, and those placed and not seen since."""
        return list(self.standing_by_key(world, exclude).values())

    def on_area(self, area: PlaceArea, world: Iterable[SeenObject], exclude: str | None
                ) -> list[Footprint]:
        """The standing objects whose footprint reaches onto the place."""
        return [o for o in self.standing(world, exclude)
                if area.contains(o.top_robot_m, -o.radius_m)]

    def free_slots_m(self, area: PlaceArea, spacing_m: float, world: Iterable[SeenObject],
                     placing: Placing, camera: SlotCamera | None) -> list[Array]:
        """The place's slots (those the object's footprint fits on) with nothing on them: no
        other object's footprint overlaps the object's there, nor stands within half a
        spacing of it. Those where the camera will see its top come first, each group in
        filling order."""
        others = self.standing(world, placing.key)
        free = [slot for slot in area.slot_centres_m(spacing_m, placing.radius_m)
                if all(np.linalg.norm(o.top_robot_m[:2] - slot[:2])
                       > max(spacing_m / 2, o.radius_m + placing.radius_m) for o in others)]
        if camera is None:
            return free
        seen = [camera.sees_top(np.add(slot, [0.0, 0.0, placing.top_height_m]),
                                placing.top_half_m, others) for slot in free]
        return ([s for s, v in zip(free, seen, strict=True) if v]
                + [s for s, v in zip(free, seen, strict=True) if not v])
