"""The bridge's PCA9685 against the NXP datasheet: a probe sketch (firmware/sim/
pca9685_probe.cpp) drives it over the simulated I2C bus and prints what it reads back;
the bridge's channel log shows what the outputs did. Register reads, auto-increment (and
its roll-overs), PRE_SCALE only while asleep, ALL_LED, the all-call address, sleep and
RESTART, and the software reset through the general call address."""

from __future__ import annotations

import os
import select
import subprocess
import termios
import time
import tty
from pathlib import Path

import pytest

from .simlink import BUILD, RUN, read_pca9685_widths, require_build

pytestmark = pytest.mark.firmware

PROBE_ELF = BUILD / "sim" / "pca9685-probe.elf"
PERIOD_US = (121 + 1) * 4096 / 25.0


def run_probe(log: Path, timeout_s: float = 60.0) -> tuple[dict[str, str], list[str]]:
    require_build(PROBE_ELF)
    bridge = subprocess.Popen([str(RUN), str(PROBE_ELF), "--pca9685", str(log)],
                              stdout=subprocess.PIPE, text=True)
    assert bridge.stdout is not None
    fd = os.open(bridge.stdout.readline().strip(), os.O_RDWR | os.O_NOCTTY)
    try:
        tty.setraw(fd, termios.TCSANOW)
        out, deadline = b"", time.monotonic() + timeout_s
        while b"DONE" not in out:
            assert time.monotonic() < deadline, f"probe did not finish: {out!r}"
            if select.select([fd], [], [], 0.5)[0]:
                out += os.read(fd, 4096)
    finally:
        os.close(fd)
        bridge.terminate()
        bridge.wait(10)
    lines = out.decode().split()
    values = dict(line.split("=", 1) for line in lines if "=" in line)
    return values, lines


def test_registers_read_back_as_the_datasheet_says(tmp_path: Path) -> None:
    values, _ = run_probe(tmp_path / "pca.csv")
    assert values["power_on"] == "11"  # MODE1 at power-on: SLEEP, ALLCALL
    assert values["no_ai_defaults"] == "04" * 5  # without AI the pointer stays
    assert values["defaults"] == "04E2E4E8E0"  # MODE2, SUBADR1-3, ALLCALLADR
    assert values["prescale_default"] == "1E"
    assert values["prescale_asleep"] == "79"  # 121 written while asleep ...
    assert values["prescale_awake"] == "79"  # ... and a write while awake is blocked
    assert values["no_ai_on_l"] == "01" and values["no_ai_same_reg"] == "0101"
    assert values["led0"] == "00006601"
    assert values["wrap_mode1"] == "21"  # past LED15_OFF_H the pointer is MODE1
    assert values["prescale_then_mode1"] == "7921"  # from PRE_SCALE it rolls over to 0
    assert values["all_led_reads_0"] == "00000000"
    assert values["led0_after_all_led"] == "00000010"  # ALL_LED loaded every LEDn
    assert values["allcall_ack"] == "0" and values["allcall_off_nack"] != "0"
    assert values["asleep_restart"] == "B0"  # asleep with a channel on: RESTART reads 1
    assert values["awake_restart"] == "A0"
    assert values["restarted"] == "20"  # writing 1 cleared it
    assert values["swrst_ack"] == "0"
    assert (values["after_swrst"], values["prescale_after_swrst"]) == ("11", "1E")


def test_outputs_follow_sleep_restart_all_led_and_the_software_reset(tmp_path: Path) -> None:
    log_path = tmp_path / "pca.csv"
    run_probe(log_path)
    log = read_pca9685_widths(log_path)
    changes = [(channel, counts) for _, channel, _, counts in log]
    assert changes == [
        (0, 0x166),  # LED0 written with auto-increment: 358 counts
        (0, 0),  # ALL_LED full off
        (1, 0x134),  # through the all-call address; the NACKed write changed nothing
        (1, 0),  # asleep: the oscillator is off (and waking does not restart it) ...
        (1, 0x134),  # ... until RESTART is written
        (1, 0),  # software reset: every register at its power-on value
    ]
    widths = [width for _, _, width, counts in log if counts]
    assert widths == [round(c * PERIOD_US / 4096) for c in (0x166, 0x134, 0x134)]
