"""Block detections as tracker measurements (robot frame), and their classes for the world model.

A block's measured pose: its top-face centre, upright, turned by its yaw; the yaw is only
known within the shape's symmetry, which the filter honours (`symmetry_order`). Noise: the
detector's centroid is good to about a millimetre on the table (benchmarks/blocks.py) and
its yaw to a few degrees; a block lying on the table does not roll or pitch.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from roboeye.geometry import make_transform, rot_z
from roboeye.tracking.measurement import PoseMeasurement
from roboeye.tracking.world_model import BlockClass
from roboeye.vision.blocks_shape import SHAPE_SYMMETRY

POSITION_STD_M = (0.0015, 0.0015, 0.002)
YAW_STD_RAD = np.radians(3.0)
TILT_STD_RAD = np.radians(1.0)


class BlockLike(Protocol):
    """What the tracker reads from a block detection (roboeye.vision.blocks.Block)."""

    colour: str
    shape: str
    size: str
    centroid_world: NDArray[np.float64]
    yaw_rad: float
    edge_m: float
    height_m: float


def block_label(block: BlockLike) -> str:
    return f"{block.colour}/{block.size}/{block.shape}"


def block_class(block: BlockLike) -> BlockClass:
    """The class of a block for the world model (footprint from its shape and edge)."""
    e = block.edge_m
    footprint = {"cuboid": (2 * e, e), "arch": (2 * e, e), "triangle": (1.3 * e, 1.13 * e)}
    x, y = footprint.get(block.shape, (e, e))
    return BlockClass(block.colour, block.shape, block.size, (x, y, e))


def block_measurement(block: BlockLike, T_robot_world: ArrayLike) -> PoseMeasurement | None:
    """The tracker's measurement of one block (None if its centroid is not finite)."""
    centroid = np.asarray(block.centroid_world, dtype=float).reshape(3)
    if not np.all(np.isfinite(centroid)) or not np.isfinite(block.yaw_rad):
        return None
    T_robot_world = np.asarray(T_robot_world, dtype=float)
    T = T_robot_world @ make_transform(rot_z(block.yaw_rad), centroid)
    R = T_robot_world[:3, :3]
    position_cov = R @ np.diag(np.square(POSITION_STD_M)) @ R.T
    rotation_cov = R @ np.diag([TILT_STD_RAD**2, TILT_STD_RAD**2, YAW_STD_RAD**2]) @ R.T
    covariance = np.zeros((6, 6))
    covariance[:3, :3] = position_cov
    covariance[3:, 3:] = rotation_cov
    return PoseMeasurement(
        object_id=-1,
        T_frame_object=T,
        covariance=covariance,
        symmetry_order=SHAPE_SYMMETRY.get(block.shape, 1),
        size_m=block.edge_m,
        label=block_label(block),
    )
