"""Real-time safety of the Braccio firmware in simavr: e-stop mid-trajectory, watchdog.

The e-stop is checked on the recorded pulses against the firmware's own clock: from the
STATUS sent right behind the ESTOP (same write), every later servo frame shows the pose held
at the e-stop, and that pose is at most one interpolation step from the last frame before.
"""

from __future__ import annotations

import time

import pytest

from roboeye.control.frames import ErrorCode, MsgType, Nak, State, Status, encode_frame

from .simlink import BRACCIO_ELF, read_pulse_frames, running
from .trajectories import deviation, held_position, keypoint_path, match_path

pytestmark = pytest.mark.firmware

HOME = (90, 90, 90, 90, 90, 73)
RELEASE_POSE = (90, 90, 90, 90, 90, 10)


def test_estop_mid_trajectory_stops_within_one_step(tmp_path) -> None:
    pulses = tmp_path / "pulses.csv"
    target = (10, 140, 40, 150, 30, 20)
    with running(BRACCIO_ELF, pulses) as sim:
        sim.initialize()
        sim.load(2, [target], 30, 7)
        sim.clear_events()
        sim.ack(MsgType.TRAJ_EXEC, sim.exec_payload([target], 7))
        while sim.status().progress < 40:  # well into the base's 85-degree move
            time.sleep(0.05)
        estop, query = sim.next_seq(), sim.next_seq()
        stop_then_query = encode_frame(estop, MsgType.ESTOP, b"")
        sim.write(stop_then_query + encode_frame(query, MsgType.STATUS, b""))
        assert sim.reply(estop).msg_type == MsgType.ACK
        at_stop = Status.decode(sim.reply(query).payload)
        assert at_stop.state == State.ERROR_STATE and at_stop.last_error == ErrorCode.ESTOP
        held = at_stop.joints
        assert held not in (HOME, target)  # stopped mid-way
        done = sim.wait_traj_done(7)
        assert done.result == ErrorCode.ESTOP and done.joints == held
        event = sim.wait_state(State.ERROR_STATE)
        assert (event.previous, event.error) == (State.KEYPOINTS_TRAJECTORY, ErrorCode.ESTOP)

        sim.wait_sim_ms(1000)  # the arm must stay where it stopped
        later = sim.status()
        assert later.joints == held and later.state == State.ERROR_STATE
        frames = read_pulse_frames(pulses)
        before = [f for f in frames if f.t_us < at_stop.uptime_ms * 1000 - 1000]
        # uptime (millis()) lags the pulses' clock by up to a millisecond: +2 ms is surely
        # after the stop
        after = [f for f in frames if f.t_us > (at_stop.uptime_ms + 2) * 1000]
        assert len(after) >= 40
        # Before the stop the servos were on the commanded path ...
        match_path(before[-60:], keypoint_path(HOME, [target]))
        # ... and after it no further step: every frame at the held pose.
        assert all(deviation(f, held) <= 1.0 for f in after)
        assert max(abs(h - j) for h, j in zip(held_position(after), held, strict=True)) <= 0.5
        assert deviation(before[-1], held) <= 1.0 + 1.0  # at most one step (+ jitter)

        assert sim.nak(MsgType.HOME) == Nak(ErrorCode.BAD_STATE, State.ERROR_STATE)
        sim.clear_events()
        assert sim.ack(MsgType.RELEASE).state == State.RELEASE
        sim.wait_state(State.NOP)
        assert sim.status().joints == RELEASE_POSE


def test_watchdog_holds_when_the_host_falls_silent() -> None:
    with running(BRACCIO_ELF) as sim:
        start = sim.status().uptime_ms
        sim.heartbeat(False)
        sim.clear_events()
        assert sim.ack(MsgType.INITIALIZE).state == State.INITIALIZE
        event = sim.wait_state(State.ERROR_STATE, timeout=30)  # no frame may be sent meanwhile
        assert (event.previous, event.error) == (State.INITIALIZE, ErrorCode.WATCHDOG)
        status = sim.status()
        assert status.last_error == ErrorCode.WATCHDOG
        assert status.uptime_ms - start >= 1000  # watchdog_ms of silence, by the firmware clock
        assert status.joints == RELEASE_POSE  # the move home never started
