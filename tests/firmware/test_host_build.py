"""The firmware's host-side checks: native unit tests, a short fuzz run, the Uno size limits."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from .simlink import BRACCIO_ELF, FIRMWARE_DIR, FUZZER, HOST_TEST, PCA9685_ELF, require_build

pytestmark = pytest.mark.firmware

FLASH_LIMIT = 32256  # 32 KB minus the Uno's 512-byte bootloader
RAM_SIZE = 2048
STACK_HEADROOM = 512


def test_native_unit_tests_pass() -> None:
    require_build(HOST_TEST)
    result = subprocess.run([str(HOST_TEST)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    summary = re.search(r"(\d+) tests, 0 failed", result.stdout)
    assert summary and int(summary.group(1)) >= 25, result.stdout


def test_short_fuzz_run_finds_no_crash(tmp_path: Path) -> None:
    require_build(FUZZER)
    corpus = tmp_path / "corpus"
    shutil.copytree(FIRMWARE_DIR / "fuzz" / "seeds", corpus)
    result = subprocess.run(
        [str(FUZZER), "-runs=20000", "-max_len=512", "-print_final_stats=1", str(corpus)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    executed = re.search(r"stat::number_of_executed_units: (\d+)", result.stderr)
    assert executed and int(executed.group(1)) >= 20000, result.stderr[-2000:]


@pytest.mark.parametrize("elf", [BRACCIO_ELF, PCA9685_ELF], ids=["braccio", "pca9685"])
def test_firmware_fits_an_uno(elf: Path) -> None:
    require_build(elf)
    out = subprocess.run(["avr-size", str(elf)], capture_output=True, text=True, check=True)
    text, data, bss = (int(v) for v in out.stdout.splitlines()[1].split()[:3])
    assert text + data <= FLASH_LIMIT
    assert RAM_SIZE - (data + bss) >= STACK_HEADROOM
