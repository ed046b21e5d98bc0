"""The end-to-end simulated demo: camera frame, vision, planning, firmware over a pty."""

from __future__ import annotations

import re

import numpy as np
import pytest

from roboeye.cli import main
from roboeye.profiles import find_object, load_object_profiles, load_robot_profile
from roboeye.sim.tabletop import SimCube, Tabletop

from .control.conftest import start_backend


def test_demo_sorts_every_cube_into_its_bin(capsys) -> None:
    assert main(["demo", "--seed", "3"]) == 0
    out = capsys.readouterr().out
    assert "3 of 3 cubes found" in out
    assert len(re.findall(r"trajectory \d+ confirmed; grasped", out)) == 3
    assert out.rstrip().endswith("all cubes sorted")


def _world_with_one_cube() -> tuple[Tabletop, SimCube]:
    profile = load_robot_profile("braccio")
    cube_profile = find_object(load_object_profiles(), "aruco-cube-40")
    world = Tabletop.random(profile, [cube_profile], np.random.default_rng(0))
    return world, world.cubes[0]


def test_gripper_closing_away_from_a_cube_takes_nothing() -> None:
    world, cube = _world_with_one_cube()
    assert world.gripper_closes(np.array([90, 90, 90, 90, 90, 73], float)) is None
    assert not cube.held


def test_a_held_cube_keeps_its_offset_and_turns_with_the_base() -> None:
    world, cube = _world_with_one_cube()
    closed = np.array([60, 60, 70, 50, 90, 73], float)
    jaws = world.jaws_pose_world(closed, cube.obj)
    # Lifted onto something, so the jaws close 2 mm off its centre.
    cube.position_world_m = np.array([jaws[0, 3] + 0.002, jaws[1, 3], jaws[2, 3] - cube.side_m / 2])
    assert world.gripper_closes(closed) is cube
    opened = closed.copy()
    opened[0] += 30  # only the base turns: the cube swings 30 degrees about the base axis
    yaw_before = cube.yaw_rad
    world.gripper_opens(cube, closed, opened)
    assert not cube.held and cube.position_world_m[2] == 0.0
    assert np.isclose(np.degrees(cube.yaw_rad - yaw_before), 30.0)
    radius_before = np.hypot(jaws[0, 3] + 0.002, jaws[1, 3])
    assert np.isclose(np.hypot(*cube.position_world_m[:2]), radius_before, atol=1e-9)


@pytest.mark.firmware
def test_demo_drives_the_real_firmware_in_simavr(capsys, tmp_path) -> None:
    """`--port`: the same job through the real Braccio ELF in simavr instead of the emulator."""
    simavr = start_backend("simavr", tmp_path)
    try:
        assert main(["demo", "--seed", "3", "--port", simavr.path]) == 0
    finally:
        simavr.stop()
    out = capsys.readouterr().out
    assert f"firmware on {simavr.path}" in out
    assert len(re.findall(r"trajectory \d+ confirmed; grasped", out)) == 3
    assert out.rstrip().endswith("all cubes sorted")
