"""Motion of our firmware, step by step, as PROTOCOL.md "Motion" says: the mirror uses it to
expect how long a move takes, the Python emulator to execute it, the tests to check the
simavr firmware's pulses.

Each step is the full vector of commanded servo degrees written after one `delta_t`.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

BASE_OVERSHOOT_DEG = 5

Joints = tuple[int, ...]


def _toward(current: int, target: int) -> int:
    return current + (target > current) - (target < current)


def joint_steps(start: Sequence[int], target: Sequence[int]) -> Iterator[Joints]:
    """Every joint 1 degree per step together, each stopping exactly at its target."""
    current = list(start)
    while current != list(target):
        current = [_toward(c, t) for c, t in zip(current, target, strict=True)]
        yield tuple(current)


def keypoint_steps(
    start: Sequence[int],
    keypoints: Sequence[Sequence[int]],
    limit_min: Sequence[int],
    limit_max: Sequence[int],
) -> Iterator[Joints]:
    """To each keypoint in turn: the base first (overshooting by 5 degrees, within its limits,
    when the move is longer than 5 degrees), then the other joints together."""
    current = tuple(start)
    for keypoint in keypoints:
        base_target = keypoint[0]
        distance = base_target - current[0]
        waypoints = [base_target]
        if abs(distance) > BASE_OVERSHOOT_DEG:
            overshoot = base_target + BASE_OVERSHOOT_DEG * (1 if distance > 0 else -1)
            overshoot = min(max(overshoot, limit_min[0]), limit_max[0])
            waypoints.insert(0, overshoot)
        for base in waypoints:
            for step in joint_steps(current[:1], (base,)):
                current = step + current[1:]
                yield current
        for step in joint_steps(current[1:], tuple(keypoint[1:])):
            current = current[:1] + step
            yield current


def keypoint_step_count(
    start: Sequence[int],
    keypoints: Sequence[Sequence[int]],
    limit_min: Sequence[int],
    limit_max: Sequence[int],
) -> int:
    return sum(1 for _ in keypoint_steps(start, keypoints, limit_min, limit_max))
