"""The PCA9685 build in simavr, against the bridge's emulated PCA9685 at I2C address 0x40.

Channel widths come from the board's registers as the firmware writes them over Wire:
counts 102..512 of 4096 at 50 Hz for servo degrees 0..180 (Visarm's -90..+90).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from roboeye.control.frames import Capability, MsgType, State

from .simlink import PCA9685_ELF, read_pca9685_widths, running
from .trajectories import keypoint_path

pytestmark = pytest.mark.firmware

PERIOD_US = (121 + 1) * 4096 / 25.0  # prescale 121 at 25 MHz: 50 Hz
#: Firmware time a pose is held before its widths are read: a STATUS can come back within
#: a millisecond of the last I2C write, and its uptime (millis()) lags the log's clock by up
#: to one, so its own uptime may precede the write.
HOLD_MS = 20


def width_to_deg(width_us: float) -> float:
    return (width_us * 4096 / PERIOD_US - 102) * 180 / (512 - 102)


def widths_at(log: list[tuple[int, int, int, int]], t_us: int) -> list[int]:
    """The width of channels 0..5 at a simulated time (0 = off)."""
    widths = [0] * 16
    for t, channel, width, _ in log:
        if t <= t_us:
            widths[channel] = width
    return widths[:6]


def test_pca9685_build_drives_the_board(tmp_path: Path) -> None:
    log_path = tmp_path / "pca9685.csv"
    with running(PCA9685_ELF, pca9685=log_path) as sim:
        banner = sim.banner()
        assert banner.capabilities == (
            Capability.POINTWISE | Capability.KEYPOINTS | Capability.WATCHDOG | Capability.PCA9685
        )
        assert banner.max_points == 140
        start = sim.status().uptime_ms
        sim.initialize()
        ready = sim.status()
        assert ready.joints == banner.home
        assert ready.uptime_ms - start < 3000  # no 6 s soft start on this board
        ready_ms = sim.wait_sim_ms(HOLD_MS)
        target = (100, 80, 90, 120, 60, 170)
        sim.load(2, [target], 10, 1)
        sim.clear_events()
        sim.ack(MsgType.TRAJ_EXEC, sim.exec_payload([target], 1))
        assert sim.wait_traj_done(1).joints == target
        done = sim.status()
        done_ms = sim.wait_sim_ms(HOLD_MS)
        path = keypoint_path(banner.home, [target], banner.limit_min[0], banner.limit_max[0])
        assert done.progress == len(path) - 1
        sim.clear_events()
        sim.ack(MsgType.RELEASE)
        sim.wait_state(State.NOP)
        released_ms = sim.wait_sim_ms(HOLD_MS)
    log = read_pca9685_widths(log_path)
    assert widths_at(log, start * 1000) == [0] * 6  # off until INITIALIZE
    for got, want in zip(widths_at(log, ready_ms * 1000), banner.home, strict=True):
        assert width_to_deg(got) == pytest.approx(want, abs=1.0)
    for got, want in zip(widths_at(log, done_ms * 1000), target, strict=True):
        assert width_to_deg(got) == pytest.approx(want, abs=0.3)  # counts are 0.44 deg apart
    assert widths_at(log, released_ms * 1000) == [0] * 6  # off after RELEASE
    # Interpolated: the base channel passed through every degree on the way, with overshoot.
    during = [(t, ch, w) for t, ch, w, _ in log if ready_ms * 1000 < t <= done_ms * 1000]
    base = sorted({round(width_to_deg(w)) for t, ch, w in during if ch == 0})
    assert base == list(range(91, 106))  # 90 -> 105 (overshoot) -> 100
