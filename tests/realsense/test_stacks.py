"""Block stacks measured by depth from the RealSense source: the depth of the software
device's recording, through the source's filters and alignment, into the blocks module."""

from __future__ import annotations

from itertools import combinations_with_replacement

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from roboeye.sim.render.renderer import Scene
from roboeye.sim.world.block_scenes import BLOCK_SIZES_M, THREE_STACKS, stack_prisms
from roboeye.vision.blocks import BlockDetector
from roboeye.vision.blocks_depth import STACK_TOLERANCE_M, hidden_blocks
from roboeye.vision.blocks_profile import load_colour_profile

from .conftest import colour_camera, config_for, read_frames, recording, rendered

SIZES = sorted(BLOCK_SIZES_M.values())


def test_stacks_of_one_two_and_three_blocks_are_measured_by_depth(tmp_path) -> None:
    prisms, truth = stack_prisms(THREE_STACKS)
    # 0.5 mm of depth noise (a D435 at 0.7 m, 848x480); at 1 mm a lone block's top face is
    # sometimes too rough to judge (blocks_depth's limit, in the realsense notes)
    _, _, pairs = rendered(Scene(prisms=prisms), noise_m=0.0005, n=4)
    path = recording(tmp_path, pairs, depth_unit_m=1e-3)  # a D400's unit
    frame = read_frames(config_for(path, temporal_filter=True))[1][-1]

    camera, T_cam_world = colour_camera()
    result = BlockDetector(load_colour_profile("default"), camera, T_cam_world).detect(
        frame.image_bgr, frame.depth_m)
    assert result.problem is None
    got = {b.colour: b for b in result.blocks}
    # every block whose top shows; yellow's is covered whole by purple (counted from purple)
    assert set(truth) - {"yellow"} <= set(got) <= set(truth)
    for colour, block in got.items():
        level, top_m = truth[colour]
        assert block.stack_level == level, colour
        # noise, 1 mm units and the align's nearest-wins at a narrow visible ring: a few mm,
        # far below the 25 mm that separate two levels
        assert abs(block.height_m - top_m) < 0.005, (colour, block.height_m, top_m)


@given(st.lists(st.sampled_from(SIZES), min_size=0, max_size=4),
       st.floats(-0.002, 0.002))
def test_a_gap_under_a_block_counts_the_fewest_blocks_that_fill_it(stack, error_m) -> None:
    n = hidden_blocks(sum(stack) + error_m, SIZES)
    assert n <= len(stack)
    fits = [c for c in combinations_with_replacement(SIZES, n)
            if abs(sum(c) - sum(stack) - error_m) < STACK_TOLERANCE_M]
    assert fits or n == 0
    assert (n >= 1) == bool(stack)  # a stack of at most MAX_HIDDEN always fits
    assert np.isclose(hidden_blocks(0.0, SIZES), 0)
