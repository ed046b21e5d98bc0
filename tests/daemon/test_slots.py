"""Slots of a place: inside it, taken while hidden, and the ones the camera can check first;
an object on its place or not."""

from __future__ import annotations

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from roboeye.calibration.camera_file import load_camera
from roboeye.daemon.perception import SeenObject
from roboeye.daemon.slots import (
    Footprint,
    PlaceArea,
    PlacedMemory,
    Placing,
    SlotCamera,
    visible_top,
)
from roboeye.geometry import invert_transform, look_at
from roboeye.profiles import profiles_dir

CAMERA_M = np.array([-0.12, 0.0, 0.62])  # above and behind the base, as the simulated webcam
CENTRE_M = np.array([0.30, 0.05, 0.0])
SPACING_M = 0.07
BOX = PlaceArea(CENTRE_M, 0.22)  # the simulated box: 9 slots for cubes up to 50 mm


def _placing(key: str, height_m: float, half_m: float) -> Placing:
    """A cube of this height (top face half width `half_m`) being placed."""
    return Placing(key, height_m / 2 * np.sqrt(2), height_m, half_m)


def _camera(target_m=(0.19, 0.0, 0.0)) -> SlotCamera:
    """The simulated 1080p webcam at CAMERA_M looking at `target_m` (robot frame)."""
    model = load_camera(profiles_dir() / "cameras" / "sim_webcam_1080p.yaml")
    T_cam_robot = look_at(CAMERA_M, target_m)  # robot -> camera, as T_cam_world
    return SlotCamera(invert_transform(T_cam_robot), model)


def test_a_remembered_object_keeps_its_slot_until_seen_elsewhere() -> None:
    memory = PlacedMemory()
    memory.remember("marker:1", Footprint(np.add(CENTRE_M, [0, 0, 0.03]), 0.021))
    free = memory.free_slots_m(BOX, SPACING_M, [], _placing("marker:2", 0.04, 0.016), None)
    assert len(free) == 8 and not any(np.allclose(f, CENTRE_M) for f in free)
    assert memory.put_on("marker:1", BOX)
    # The object being placed again does not block its own slot.
    again = memory.free_slots_m(BOX, SPACING_M, [], _placing("marker:1", 0.03, 0.012), None)
    assert np.allclose(again[0], CENTRE_M)
    memory.forget("marker:1")
    assert not memory.put_on("marker:1", BOX)


def test_slots_the_camera_sees_come_before_hidden_ones() -> None:
    """A tall object (80 mm) at the centre hides the slot right behind it (away from the
    camera) for a short cube: that slot goes last."""
    memory = PlacedMemory()
    memory.remember("tall", Footprint(np.add(CENTRE_M, [0, 0, 0.08]), 0.035))
    free = memory.free_slots_m(BOX, SPACING_M, [], _placing("short", 0.025, 0.01), _camera())
    behind = np.add(CENTRE_M, [SPACING_M, 0.0, 0.0])  # farther from the camera along x
    assert np.allclose(free[-1], behind)
    assert not visible_top(CAMERA_M, np.add(behind, [0, 0, 0.025]), 0.01,
                           [Footprint(np.add(CENTRE_M, [0, 0, 0.08]), 0.035)])


def test_slots_out_of_the_image_come_last() -> None:
    """The camera looks away to the left of the place: slots off the image's edge go last."""
    camera = _camera(target_m=(0.30, 0.60, 0.0))
    free = PlacedMemory().free_slots_m(BOX, SPACING_M, [], _placing("cube", 0.03, 0.012),
                                       camera)
    framed = [camera.sees_top(np.add(s, [0, 0, 0.03]), 0.012, []) for s in free]
    assert 0 < sum(framed) < len(free)
    assert framed == sorted(framed, reverse=True)  # every framed slot before every other


@settings(max_examples=200, deadline=None)
@given(height=st.floats(0.01, 0.06), half=st.floats(0.005, 0.025),
       dx=st.floats(-0.2, 0.2), dy=st.floats(-0.2, 0.2), other_h=st.floats(0.005, 0.06))
def test_visibility_matches_sampled_rays(height, half, dx, dy, other_h) -> None:
    """Against a brute-force check: sample each camera-to-corner ray and test the points
    (for another object beside this one, not under it)."""
    assume(max(abs(dx), abs(dy)) > 0.02 + half + 1e-3)

    def hidden_by_sampling(radius_m: float) -> bool:
        for sx in (-1, 1):
            for sy in (-1, 1):
                corner = np.add(top, [sx * half, sy * half, 0.0])
                points = CAMERA_M + np.linspace(0, 1, 4001)[:, None] * (corner - CAMERA_M)
                if ((np.abs(points[:, 0] - other.top_robot_m[0]) <= radius_m)
                        & (np.abs(points[:, 1] - other.top_robot_m[1]) <= radius_m)
                        & (points[:, 2] >= 0.0) & (points[:, 2] <= other_h)).any():
                    return True
        return False

    top = np.add(CENTRE_M, [0.0, 0.0, height])
    other = Footprint(np.add(CENTRE_M, [dx, dy, other_h]), 0.02)
    hidden_shrunk, hidden_grown = hidden_by_sampling(0.019), hidden_by_sampling(0.021)
    if hidden_shrunk == hidden_grown:  # not a ray grazing an edge
        assert visible_top(CAMERA_M, top, half, [other]) == (not hidden_shrunk)


def _inside_square(area: PlaceArea, xy: np.ndarray) -> bool:
    """Brute force, apart from PlaceArea's own sums: the point is on the inner side of each
    of the square's four edges (its corners turned about the centre, counter-clockwise)."""
    c, s_ = np.cos(area.yaw_rad), np.sin(area.yaw_rad)
    h = area.side_m / 2
    corners = [area.centre_robot_m[:2] + np.array([c * x - s_ * y, s_ * x + c * y])
               for x, y in ((-h, -h), (h, -h), (h, h), (-h, h))]
    for a, b in zip(corners, corners[1:] + corners[:1], strict=True):
        edge, to_point = b - a, xy - a
        if edge[0] * to_point[1] - edge[1] * to_point[0] < -1e-9 * (1 + np.linalg.norm(edge)):
            return False
    return True


_AREA = st.builds(lambda side, yaw, x, y: PlaceArea(np.array([x, y, 0.01]), side, yaw),
                  st.floats(0.02, 0.5), st.floats(-np.pi, np.pi), st.floats(-0.4, 0.4),
                  st.floats(-0.4, 0.4))


@settings(max_examples=300, deadline=None)
@given(area=_AREA, spacing=st.floats(0.02, 0.12), radius=st.floats(0.005, 0.06),
       turn=st.floats(-np.pi, np.pi))
def test_every_slot_s_footprint_lies_inside_the_place(area, spacing, radius, turn) -> None:
    """Random place sizes and turns, slot spacings and object footprints: the corners of the
    object's square footprint (its circle's, turned any way) are all on the place; only the
    centre when the object does not fit; every slot that fits is offered (a full grid) up to
    MAX_RINGS, the slots a spacing apart."""
    from roboeye.daemon.slots import MAX_RINGS

    slots = area.slot_centres_m(spacing, radius)
    assert np.allclose(slots[0], area.centre_robot_m)
    half = radius / np.sqrt(2)  # the inscribed square of the footprint's circle
    corners = [np.array([np.cos(turn + k * np.pi / 2), np.sin(turn + k * np.pi / 2)])
               * half * np.sqrt(2) for k in range(4)]
    if radius > area.side_m / 2:
        assert len(slots) == 1
        return
    for slot in slots:
        assert all(_inside_square(area, slot[:2] + corner) for corner in corners)
        assert slot[2] == area.centre_robot_m[2]
    rings = min(MAX_RINGS, int(np.floor((area.side_m / 2 - radius) / spacing + 1e-9)))
    assert len(slots) == (2 * rings + 1) ** 2
    gaps = [np.linalg.norm(a[:2] - b[:2]) for i, a in enumerate(slots) for b in slots[i + 1:]]
    assert min(gaps, default=spacing) >= spacing - 1e-9


@settings(max_examples=300, deadline=None)
@given(area=_AREA, u=st.floats(-1.5, 1.5), v=st.floats(-1.5, 1.5))
def test_placed_or_not_is_decided_against_the_place_s_square(area, u, v) -> None:
    """A seen centre is on the place exactly when it is inside its (turned) square, and the
    error is its distance from the place's centre, whatever slot it was aimed at."""
    c, s_ = np.cos(area.yaw_rad), np.sin(area.yaw_rad)
    x, y = u * area.side_m / 2, v * area.side_m / 2  # along the place's sides
    point = area.centre_robot_m + np.array([c * x - s_ * y, s_ * x + c * y, 0.02])
    if abs(abs(u) - 1) > 1e-6 and abs(abs(v) - 1) > 1e-6:  # not on an edge
        assert area.contains(point) == _inside_square(area, point[:2])
        assert area.contains(point) == (max(abs(u), abs(v)) < 1)
    assert np.isclose(area.error_m(point), np.hypot(x, y))


def test_a_50_mm_bin_offers_its_centre_only_and_a_cube_70_mm_off_is_not_on_it() -> None:
    """The reported bug: the 70 mm slot grid made slots off a 50 mm bin."""
    bin_ = PlaceArea(CENTRE_M, 0.05, 0.3)
    for side_mm in (25, 30, 38, 50, 55):  # every cube and block size, and a larger one
        slots = bin_.slot_centres_m(SPACING_M, side_mm / 2000 * np.sqrt(2))
        assert len(slots) == 1 and np.allclose(slots[0], CENTRE_M)
    for off_mm in (36, 66, 70):  # the truth of the bug reports
        assert not bin_.contains(np.add(CENTRE_M, [off_mm / 1000, 0, 0]))
    assert bin_.contains(np.add(CENTRE_M, [0.02, 0, 0]))


@settings(max_examples=200, deadline=None)
@given(area=_AREA, spacing=st.floats(0.02, 0.12), radius=st.floats(0.005, 0.04),
       others=st.lists(st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3),
                                 st.floats(0.005, 0.04)), max_size=6))
def test_a_free_slot_overlaps_nothing_standing(area, spacing, radius, others) -> None:
    """Whatever stands about the place: no free slot puts the object's footprint on another
    one's (no stack by accident), and a slot is only left out when something is on it."""
    memory = PlacedMemory()
    for k, (dx, dy, r) in enumerate(others):
        memory.remember(f"o{k}", Footprint(np.add(area.centre_robot_m, [dx, dy, 0.03]), r))
    free = memory.free_slots_m(area, spacing, [], Placing("new", radius, 0.03, 0.01), None)
    standing = memory.standing([], "new")
    for slot in free:
        assert all(np.linalg.norm(o.top_robot_m[:2] - slot[:2]) > o.radius_m + radius
                   for o in standing)
    for slot in area.slot_centres_m(spacing, radius):
        if not any(np.allclose(slot, f) for f in free):
            assert any(np.linalg.norm(o.top_robot_m[:2] - slot[:2])
                       <= max(spacing / 2, o.radius_m + radius) for o in standing)


def _seen_block(key: str, xyz_m) -> SeenObject:
    T = np.eye(4)
    T[:3, 3] = xyz_m
    return SeenObject(key, "block", None, key.split(":")[1].split("#")[0], "large", T, 1.0,
                      "confirmed", 0.0, None)


def test_a_block_put_on_another_keeps_the_top_it_was_put_at() -> None:
    """The camera locates a block as if it stood on the table: one this daemon put on
    another (top 63 mm) and sees about there (on the table plane, 25 mm, a parallax away)
    stands where it was put; a block seen elsewhere, or a marker, is where it is seen."""
    memory = PlacedMemory()
    put = Footprint(np.add(CENTRE_M, [0.0, 0.0, 0.063]), 0.027)
    memory.remember("block:red#1", put)
    seen = _seen_block("block:red#1", np.add(CENTRE_M, [0.012, 0.0, 0.025]))
    assert np.allclose(memory.standing_by_key([seen], None)["block:red#1"].top_robot_m,
                       put.top_robot_m)
    moved = _seen_block("block:red#1", np.add(CENTRE_M, [0.1, 0.0, 0.025]))
    assert np.allclose(memory.standing_by_key([moved], None)["block:red#1"].top_robot_m,
                       moved.xyz_m)
    assert memory.on_area(PlaceArea(CENTRE_M, 0.05), [moved], None) == []
    assert len(memory.on_area(PlaceArea(CENTRE_M, 0.05), [seen], None)) == 1


@settings(max_examples=300, deadline=None)
@given(cam=st.tuples(st.floats(-0.2, 0.1), st.floats(-0.2, 0.2), st.floats(0.4, 0.8)),
       spot=st.tuples(st.floats(0.1, 0.35), st.floats(-0.3, 0.3)),
       height=st.floats(0.05, 0.2), seen_z=st.floats(0.02, 0.04),
       noise=st.tuples(st.floats(-0.005, 0.005), st.floats(-0.005, 0.005)),
       beside=st.floats(0.035, 0.2), track=st.integers(1, 99))
def test_a_block_put_on_a_stack_is_known_by_where_the_camera_sees_it(
        cam, spot, height, seen_z, noise, beside, track) -> None:
    """A block this daemon put on a stack (top `height` up) is located by the camera as if it
    stood on the table, a parallax off, maybe under a new track key: it stands where it was
    put (once, under the new key). Another block of its colour seen elsewhere on the table,
    (farther than its footprint radius, 25 mm, and the 5 mm noise), or a block of another
    colour there, is where it is seen."""
    from roboeye.daemon.slots import seen_on_plane

    camera = np.array(cam)
    put = Footprint(np.array([*spot, height]), 0.027)
    assume(seen_z < height - 0.005)
    memory = PlacedMemory()
    memory.remember("block:red#1", put)
    seen_at = np.add(seen_on_plane(camera, put.top_robot_m, seen_z), [*noise, 0.0])
    standing = memory.standing_by_key([_seen_block(f"block:red#{track}", seen_at)], None,
                                      camera)
    assert len(standing) == 1 and np.allclose(standing[f"block:red#{track}"].top_robot_m,
                                              put.top_robot_m)
    elsewhere = np.add(seen_at, [beside, 0.0, 0.0])
    for other in (_seen_block(f"block:red#{track}", elsewhere),
                  _seen_block("block:blue#7", seen_at)):
        standing = memory.standing_by_key([other], None, camera)
        assert np.allclose(standing[other.key].top_robot_m, other.xyz_m)


@settings(max_examples=200, deadline=None)
@given(noise=st.tuples(st.floats(-0.01, 0.01), st.floats(-0.01, 0.01)),
       dz=st.floats(-0.004, 0.004), track=st.integers(2, 99))
def test_a_block_seen_again_on_the_table_by_a_new_key_is_one_block(noise, dz, track) -> None:
    """A block put on a 50 mm bin and seen there again under a new track key (within its
    footprint radius, about its height) is one block: placing it again (by its new key) finds
    the bin free, and for anything else the bin holds one block where it is seen. The placed
    twin used to stay as a second, unseen block: the bin had no free slot for its own block,
    and `sort` failed on it."""
    bin_area = PlaceArea(CENTRE_M, 0.05)
    put = Footprint(np.add(CENTRE_M, [0.0, 0.0, 0.025]), 0.0177)
    memory = PlacedMemory()
    memory.remember("block:purple#1", put)
    seen = _seen_block(f"block:purple#{track}", np.add(put.top_robot_m, [*noise, dz]))
    placing = Placing(seen.key, 0.0177, 0.025, 0.0125)
    assert memory.free_slots_m(bin_area, SPACING_M, [seen], placing, None)
    standing = memory.standing_by_key([seen], None)
    assert list(standing) == [seen.key]
    assert np.allclose(standing[seen.key].top_robot_m, seen.xyz_m)
