"""The Braccio firmware in simavr moves as commanded: soft start, keypoints, pointwise.

Checked from the recorded servo pulses (simulated timestamps): the servos follow the
commanded path to within 1 degree, the final targets included.
"""

from __future__ import annotations

import itertools
import statistics
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from roboeye.control.frames import ACK_DUPLICATE, MsgType, State, TrajDone

from .simlink import (
    BRACCIO_ELF,
    PulseFrame,
    SimFirmware,
    read_edges,
    read_pulse_frames,
    running,
)
from .trajectories import deviation, frames_between, held_position, keypoint_path, match_path

pytestmark = pytest.mark.firmware

HOME = (90, 90, 90, 90, 90, 73)
RELEASE_POSE = (90, 90, 90, 90, 90, 10)
SOFT_START_MS = 6000
MOVE_STEP_MS = 20
HOLD_MS = 300  # firmware time holding the end pose: 15 frames


@dataclass
class ReadyArm:
    sim: SimFirmware
    pulses: Path
    soft_start: Path
    init_start_ms: int
    ready_ms: int
    held_until_ms: int  # the home pose is held, untouched by any test, until then


@pytest.fixture(scope="module")
def arm(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ReadyArm]:
    logs = tmp_path_factory.mktemp("pulses")
    pulses, soft_start = logs / "pulses.csv", logs / "pin12.csv"
    with running(BRACCIO_ELF, pulses, soft_start=soft_start) as sim:
        start = sim.status().uptime_ms
        sim.initialize()
        ready_ms = sim.status().uptime_ms
        yield ReadyArm(sim, pulses, soft_start, start, ready_ms, sim.wait_sim_ms(HOLD_MS))


@dataclass
class Run:
    start_ms: int  # just before TRAJ_EXEC
    done_ms: int  # just after TRAJ_DONE
    frames: list[PulseFrame]  # pulses of the run
    held: tuple[float, ...]  # the pose held after it (median over its frames)
    done: TrajDone


def run_trajectory(arm: ReadyArm, traj_type: int, points, delta_t_ms: int, traj_id: int) -> Run:
    """Loads and runs a trajectory, lets the arm hold the end pose for a while, back home."""
    sim = arm.sim
    sim.load(traj_type, points, delta_t_ms, traj_id)
    start_ms = sim.status().uptime_ms
    sim.clear_events()
    ack = sim.ack(MsgType.TRAJ_EXEC, sim.exec_payload(points, traj_id))
    assert ack.flags == 0 and ack.state in (State.POINTWISE_TRAJECTORY, State.KEYPOINTS_TRAJECTORY)
    done = sim.wait_traj_done(traj_id)
    done_ms = sim.status().uptime_ms
    hold_end_ms = sim.wait_sim_ms(HOLD_MS)
    assert sim.status().state == State.READY
    sim.home()
    frames = read_pulse_frames(arm.pulses)
    held = held_position(frames_between(frames, done_ms, hold_end_ms))
    return Run(start_ms, done_ms, frames_between(frames, start_ms, done_ms), held, done)


def test_initialize_soft_start_then_home(arm: ReadyArm) -> None:
    steps = HOME[5] - RELEASE_POSE[5]  # only the gripper moves: 10 -> 73
    assert arm.ready_ms - arm.init_start_ms >= SOFT_START_MS + steps * MOVE_STEP_MS
    frames = read_pulse_frames(arm.pulses)
    assert frames and frames[0].t_us >= arm.init_start_ms * 1000  # no pulses before INITIALIZE
    soft = frames_between(frames, arm.init_start_ms, arm.init_start_ms + SOFT_START_MS - 50)
    assert len(soft) > 200  # 50 Hz pulses during the soft start, holding the release pose
    assert all(deviation(f, RELEASE_POSE) <= 1.0 for f in soft)
    after = frames_between(frames, arm.init_start_ms, arm.ready_ms)
    assert match_path(after, keypoint_path(RELEASE_POSE, [HOME])) <= 1.0
    # Exactness (no stop-one-short): the pose held after READY, as in the trajectory tests.
    # The last frame before READY may still show the step before the last one.
    held = held_position(frames_between(frames, arm.ready_ms, arm.held_until_ms))
    assert max(abs(h - t) for h, t in zip(held, HOME, strict=True)) <= 0.5


def test_soft_start_waveform_on_pin_12(arm: ReadyArm) -> None:
    """80 us high / 450 us low until 2 s, then 75 / 430 (76 with 2 us ticks) until 6 s, then
    HIGH; LOW before INITIALIZE. Medians: single edges move with interrupt latency."""
    edges = read_edges(arm.soft_start)
    start_us = arm.init_start_ms * 1000
    assert all(level == 0 for t, level in edges if t < start_us)
    ramp = [(t, level) for t, level in edges if t >= start_us]
    first_us = ramp[0][0]
    phases: dict[tuple[int, int], list[int]] = {(1, 0): [], (1, 1): [], (2, 0): [], (2, 1): []}
    for (t, level), (t_next, _) in itertools.pairwise(ramp):
        elapsed_us = t - first_us
        if elapsed_us < SOFT_START_MS * 1000 - 1000:
            phases[(1 if elapsed_us < 2_000_000 else 2, level)].append(t_next - t)
    assert statistics.median(phases[(1, 1)]) == pytest.approx(80, abs=2)
    assert statistics.median(phases[(1, 0)]) == pytest.approx(450, abs=2)
    assert statistics.median(phases[(2, 1)]) == pytest.approx(76, abs=2)
    assert statistics.median(phases[(2, 0)]) == pytest.approx(430, abs=2)
    assert len(phases[(1, 1)]) > 3000 and len(phases[(2, 1)]) > 6000  # the whole ramp ran
    last_us, last_level = ramp[-1]
    assert last_level == 1  # HIGH: servo power on, and it stays on
    assert last_us - first_us == pytest.approx(SOFT_START_MS * 1000, abs=20_000)


def test_keypoints_follow_the_path_to_the_final_target(arm: ReadyArm) -> None:
    keypoints = [
        (120, 60, 100, 90, 90, 30),
        (118, 62, 100, 80, 100, 73),
        (60, 120, 80, 100, 80, 50),
    ]
    run = run_trajectory(arm, 2, keypoints, 30, traj_id=101)
    assert run.done.result == 0 and run.done.joints == keypoints[-1]
    path = keypoint_path(HOME, keypoints)
    assert len(run.frames) >= len(path) * 30 // 20 - 5  # every step held 30 ms: >= 1 frame
    assert match_path(run.frames, path) <= 1.0
    # The base overshoots past 120 to 125, and past 60 to 55, then comes back.
    assert any(deviation(f, (125, 90, 90, 90, 90, 73)) <= 1.0 for f in run.frames)
    assert min(f.deg[0] for f in run.frames) == pytest.approx(55, abs=1.0)
    # The final target exactly, on every joint: no stop-one-degree-short.
    assert max(abs(h - t) for h, t in zip(run.held, keypoints[-1], strict=True)) <= 0.5


def test_pointwise_points_are_written_in_order(arm: ReadyArm) -> None:
    points = [(90 + 3 * i, 90 - 2 * i, 90, 90 + i, 90, 73 - 2 * i) for i in range(20)]
    run = run_trajectory(arm, 1, points, 30, traj_id=102)
    assert run.done.result == 0 and run.done.joints == points[-1]
    # Each frame shows one of the points (within 1 degree), visiting all of them in order.
    nearest = [
        min(range(len(points)), key=lambda i, f=f: deviation(f, points[i])) for f in run.frames
    ]
    assert all(deviation(f, points[i]) <= 1.0 for f, i in zip(run.frames, nearest, strict=True))
    assert list(dict.fromkeys(nearest)) == list(range(len(points)))
    assert max(abs(h - t) for h, t in zip(run.held, points[-1], strict=True)) <= 0.5


def test_retransmitted_or_repeated_trajectory_never_runs_twice(arm: ReadyArm) -> None:
    sim = arm.sim
    keypoints = [(100, 90, 90, 90, 90, 60)]
    sim.load(2, keypoints, 10, 103)
    payload = sim.exec_payload(keypoints, 103)
    sim.clear_events()
    seq = sim.send(MsgType.TRAJ_EXEC, payload)
    first = sim.reply(seq)
    assert sim.request(MsgType.TRAJ_EXEC, payload, seq=seq) == first  # stored reply
    sim.wait_traj_done(103)
    sim.wait_state(State.READY)  # the run's own end, which may come just after TRAJ_DONE
    sim.clear_events()
    repeated = sim.ack(MsgType.TRAJ_EXEC, payload)  # new seq, same traj_id
    assert repeated.flags & ACK_DUPLICATE and repeated.state == State.READY
    sim.wait_sim_ms(500)  # room for a wrongful second run to show itself
    after = sim.status()
    assert after.state == State.READY and after.running_traj_id == 0
    assert after.last_done_traj_id == 103 and after.joints == keypoints[0]
    assert sim.event_list(MsgType.TRAJ_DONE) == [] and sim.event_list(MsgType.STATE) == []
    sim.home()
