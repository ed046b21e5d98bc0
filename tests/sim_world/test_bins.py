"""The default world's bins hold what they are for: with every other bin's object standing
on its own bin (a couple of millimetres off its centre, towards this one), the daemon's slot
rule still finds this bin free. Neighbouring bins used to stand so close that a 45 mm cube's
footprint circle reached the next bin's object, and `sort by marker` failed "no free slot"
on seeds 1 and 3."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roboeye.daemon.slots import Footprint, PlaceArea, PlacedMemory, Placing
from roboeye.profiles import load_robot_profile
from roboeye.sim.world.sim_world import SimWorld, SimWorldSpec

#: The daemon's default slot spacing (config runner.slot_spacing_mm).
SPACING_M = 0.07
#: How far off its bin's centre an object may land, towards the neighbour.
LANDING_ERROR_M = 0.002


def _circle_m(obj) -> float:
    """The footprint circle the daemon gives a square object (slots.footprint_of)."""
    return obj.profile.grasp_width_m / 2 * math.sqrt(2)


def _bin_of(obj) -> str:
    return f"bin-{obj.marker_id}" if obj.marker_id is not None else f"bin-{obj.colour}"


@pytest.mark.parametrize("seed", range(4))
def test_every_bin_is_free_for_its_object_with_the_others_in_theirs(seed: int) -> None:
    world = SimWorld(SimWorldSpec(load_robot_profile("braccio"), seed=seed))
    places = world.layout.places
    firsts = {}
    for obj in world.layout.objects:
        firsts.setdefault(_bin_of(obj), obj)
    assert len(firsts) == 10  # six cubes' bins and four colours'
    for name, obj in firsts.items():
        here = np.asarray(places[name].centre_world_m, float)
        memory = PlacedMemory()
        for other_name, other in firsts.items():
            if other_name == name:
                continue
            there = np.asarray(places[other_name].centre_world_m, float)
            towards = (here - there)[:2] / np.linalg.norm((here - there)[:2])
            landed = np.array([*(there[:2] + LANDING_ERROR_M * towards), other.height_m])
            memory.remember(other.name, Footprint(landed, _circle_m(other)))
        area = PlaceArea(here, places[name].side_m, places[name].yaw_rad)
        placing = Placing(obj.name, _circle_m(obj), obj.height_m, obj.profile.grasp_width_m / 2)
        assert memory.free_slots_m(area, SPACING_M, [], placing, None), (seed, name)
