"""Slots of a place that takes several objects (a box, a bin), and the runner's memory of
what it put there.

A slot is taken when an object is seen on it, or when the runner put an object on it that the
camera has not seen since: a short cube between taller ones can be hidden from a fixed camera,
and a slot that only looks free must not get a second object stacked on the first.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from numpy.typing import NDArray

from roboeye.daemon.perception import SeenObject

Array = NDArray[np.float64]

#: Slots in units of the slot spacing: the centre, its four neighbours, then the corners.
SLOT_OFFSETS = ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, 1), (1, -1), (-1, -1))


def slot_centres_m(centre_robot_m: Array, spacing_m: float) -> list[Array]:
    """Every slot of a place (robot frame, on the place's plane), in the order they fill."""
    return [centre_robot_m + np.array([dx * spacing_m, dy * spacing_m, 0.0])
            for dx, dy in SLOT_OFFSETS]


class PlacedMemory:
    """Where this daemon put objects (robot frame), by world-model key, since it started."""

    def __init__(self) -> None:
        self._placed_robot_m: dict[str, Array] = {}

    def remember(self, key: str, xyz_robot_m: Array) -> None:
        self._placed_robot_m[key] = np.asarray(xyz_robot_m, dtype=float).copy()

    def forget(self, key: str) -> None:
        self._placed_robot_m.pop(key, None)

    def put_on(self, key: str, centre_robot_m: Array, spacing_m: float) -> bool:
        """This daemon put the object on one of the place's slots."""
        xyz = self._placed_robot_m.get(key)
        return xyz is not None and any(np.linalg.norm(xyz[:2] - slot[:2]) <= spacing_m / 2
                                       for slot in slot_centres_m(centre_robot_m, spacing_m))

    def taken_xy_m(self, world: Iterable[SeenObject], exclude: str | None) -> list[Array]:
        """Where objects stand: those seen, and those placed here and not seen since."""
        world = list(world)
        seen = {o.key for o in world}
        taken = [o.xyz_m[:2] for o in world if o.key != exclude]
        taken += [xyz[:2] for key, xyz in self._placed_robot_m.items()
                  if key not in seen and key != exclude]
        return taken

    def free_slots_m(self, centre_robot_m: Array, spacing_m: float,
                     world: Iterable[SeenObject], exclude: str | None) -> list[Array]:
        """The place's slots with nothing on them, in filling order (`exclude`, the object
        being placed, does not take a slot it already stands on)."""
        taken = self.taken_xy_m(world, exclude)
        return [slot for slot in slot_centres_m(centre_robot_m, spacing_m)
                if all(np.linalg.norm(xy - slot[:2]) > spacing_m / 2 for xy in taken)]
