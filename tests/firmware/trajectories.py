"""Expected servo paths and their comparison with recorded pulses (test oracles)."""

from __future__ import annotations

import statistics
from collections.abc import Sequence

from .simlink import PulseFrame

Joints = tuple[int, ...]
OVERSHOOT_DEG = 5


def keypoint_path(
    start: Sequence[int], keypoints: Sequence[Sequence[int]], base_min: int = 0, base_max: int = 180
) -> list[Joints]:
    """RoboEye IV-C, as PROTOCOL.md states it: the start, then every 1-degree step."""
    cur = list(start)
    path: list[Joints] = [tuple(cur)]

    def walk_base(target: int) -> None:
        while cur[0] != target:
            cur[0] += 1 if target > cur[0] else -1
            path.append(tuple(cur))

    for kp in keypoints:
        if abs(kp[0] - cur[0]) > OVERSHOOT_DEG:
            over = kp[0] + OVERSHOOT_DEG if kp[0] > cur[0] else kp[0] - OVERSHOOT_DEG
            walk_base(min(base_max, max(base_min, over)))
        walk_base(kp[0])
        while list(kp[1:]) != cur[1:]:
            for j in range(1, len(cur)):
                if cur[j] != kp[j]:
                    cur[j] += 1 if kp[j] > cur[j] else -1
            path.append(tuple(cur))
    return path


def match_path(frames: Sequence[PulseFrame], path: Sequence[Joints], tol_deg: float = 1.0) -> float:
    """Checks that the frames walk along the path in order: each within tol_deg of a path
    point, the points in non-decreasing order; returns the largest deviation seen.

    Each frame takes the earliest point at or after the previous frame's that is within
    tol_deg: if any ordered match exists, this one does, and a single jittered pulse (a
    compare meeting another interrupt, about 0.7 degrees) cannot push the match ahead of
    the frames that follow. The deviation reported is to the closest point of the run
    within tol_deg that starts there."""
    index, worst = 0, 0.0
    for frame in frames:
        while index < len(path) and deviation(frame, path[index]) > tol_deg:
            index += 1
        assert index < len(path), f"frame at {frame.t_us} us {frame.rounded()} is off the path"
        closest, ahead = deviation(frame, path[index]), index + 1
        while ahead < len(path) and (dev := deviation(frame, path[ahead])) <= tol_deg:
            closest, ahead = min(closest, dev), ahead + 1
        worst = max(worst, closest)
    return worst


def deviation(frame: PulseFrame, joints: Sequence[int]) -> float:
    return max(abs(d - j) for d, j in zip(frame.deg, joints, strict=True))


def held_position(frames: Sequence[PulseFrame]) -> tuple[float, ...]:
    """Per-joint median over frames of a held pose: robust to single-pulse jitter (a
    compare meeting another interrupt), so a 1-degree (10 us) error stays visible."""
    assert len(frames) >= 5, f"only {len(frames)} frames of the held pose"
    return tuple(statistics.median(f.deg[j] for f in frames) for j in range(len(frames[0].deg)))


def frames_between(frames: Sequence[PulseFrame], start_ms: int, end_ms: int) -> list[PulseFrame]:
    return [f for f in frames if start_ms * 1000 <= f.t_us <= end_ms * 1000]
