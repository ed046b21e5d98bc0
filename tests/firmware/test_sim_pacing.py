"""The bridge paces simulated time to wall time and catches up a lag of at most 100 ms: on
a loaded machine the bridge is descheduled for a while, and a simulation that then raced
through all the lost time would see the host's wall-clock heartbeats bunched up, and its
host-silence watchdog would stop the arm. The stall is made here with SIGSTOP/SIGCONT."""

from __future__ import annotations

import os
import signal
import time

import pytest

from roboeye.control.frames import MsgType, State

from .simlink import BRACCIO_ELF, running

pytestmark = pytest.mark.firmware

STALL_S = 1.5  # longer than the firmware's 1 s watchdog


def test_a_stalled_simulation_neither_catches_up_nor_trips_the_watchdog() -> None:
    with running(BRACCIO_ELF) as sim:
        sim.initialize()  # heartbeats flow from here on, every 0.1 s of wall time
        target = (140, 90, 90, 90, 90, 73)  # 55 one-degree steps of 30 ms
        sim.load(2, [target], 30, 5)
        sim.clear_events()
        sim.ack(MsgType.TRAJ_EXEC, sim.exec_payload([target], 5))
        while sim.status().progress < 10:
            time.sleep(0.02)
        before = sim.status().uptime_ms
        bridge = sim._proc.pid  # firmware/sim/run execs the bridge
        os.kill(bridge, signal.SIGSTOP)
        time.sleep(STALL_S)
        os.kill(bridge, signal.SIGCONT)
        time.sleep(0.3)
        after = sim.status().uptime_ms
        # At most the wall time the bridge ran (0.3 s and the STATUS round trips) and the
        # 100 ms of catch-up, never the stall on top of it.
        assert after - before < STALL_S * 1000 * 0.5
        done = sim.wait_traj_done(5)
        assert done.result == 0 and done.joints == target
        status = sim.status()
        assert status.state == State.READY and status.last_error == 0
