"""Backends for the firmware contract suite: the Python emulator and the real firmware in
simavr (Braccio and PCA9685 builds), each a subprocess serving the protocol on a pty whose
path it prints first."""

from __future__ import annotations

import asyncio
import os
import select
import subprocess
import sys
import termios
import time
import tty
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from roboeye.control.frames import Frame, FrameDecoder, MsgType, State, StateEvent, encode_frame
from roboeye.control.mirror import FirmwareMirror, MirrorConfig
from roboeye.control.transport import SerialLink, serial_factory

PROJECT_DIR = Path(__file__).resolve().parents[2]
FIRMWARE_ELF = PROJECT_DIR / "firmware" / "build" / "roboeye-braccio.elf"
PCA_ELF = PROJECT_DIR / "firmware" / "build" / "roboeye-pca9685.elf"
SIM_RUN = PROJECT_DIR / "firmware" / "sim" / "run"
BRIDGE = PROJECT_DIR / "firmware" / "build" / "sim" / "bridge"


@dataclass(frozen=True)
class Build:
    """What the banner of a firmware build reports (config.h), to check the banner against."""

    home: tuple[int, ...]
    limit_min: tuple[int, ...]
    limit_max: tuple[int, ...]
    max_points: int

    def fit(self, point: tuple[int, ...]) -> tuple[int, ...]:
        """The point moved into this build's joint limits."""
        return tuple(
            min(max(v, lo), hi)
            for v, lo, hi in zip(point, self.limit_min, self.limit_max, strict=True)
        )

    @property
    def release_pose(self) -> tuple[int, ...]:
        return (*self.home[:-1], self.limit_min[-1])


BRACCIO = Build((90, 90, 90, 90, 90, 73), (0, 15, 0, 0, 0, 10), (180, 165, 180, 180, 180, 73), 170)
# firmware/core/config.h, PCA9685 build
PCA9685 = Build(
    (90, 90, 90, 90, 90, 180), (10, 10, 0, 0, 0, 155), (180, 170, 180, 180, 180, 180), 140
)
BACKENDS = ["emulator", "simavr", "simavr-pca9685"]


@dataclass
class Backend:
    name: str
    path: str
    process: subprocess.Popen
    config: MirrorConfig
    #: seconds of wall time to allow for one second of firmware time
    slack: float
    build: Build

    def mirror(self) -> FirmwareMirror:
        return FirmwareMirror(serial_factory(self.path), self.config)

    def stop(self) -> None:
        self.process.terminate()
        try:
            self.process.wait(5)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()


def start_backend(name: str, tmp_dir: Path) -> Backend:
    build = PCA9685 if name == "simavr-pca9685" else BRACCIO
    if name == "emulator":
        command = [sys.executable, "-m", "roboeye.cli", "sim-firmware", "--soft-start-s", "0.3"]
        config, slack = MirrorConfig(reply_timeout_s=0.3), 1.0
    else:
        elf = PCA_ELF if name == "simavr-pca9685" else FIRMWARE_ELF
        missing = [p for p in (elf, SIM_RUN, BRIDGE) if not p.exists()]
        if missing:
            pytest.fail(
                f"simavr backend needs {', '.join(map(str, missing))}: run `make -C firmware`",
                pytrace=False,
            )
        command = [str(SIM_RUN), str(elf)]
        if name == "simavr-pca9685":
            command += ["--pca9685", str(tmp_dir / "pca9685.csv")]  # the board it drives
        config, slack = MirrorConfig(reply_timeout_s=0.6, time_scale=3.0), 3.0
    process = subprocess.Popen(command, stdout=subprocess.PIPE, text=True, cwd=PROJECT_DIR)
    assert process.stdout is not None
    path = process.stdout.readline().strip()
    if not path:
        process.kill()
        pytest.fail(f"{name} backend printed no pty path ({command})", pytrace=False)
    return Backend(name, path, process, config, slack, build)


@pytest.fixture(scope="module", params=BACKENDS)
def backend(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Backend]:
    """One running firmware per module and backend; tests put it in the state they need."""
    started = start_backend(request.param, tmp_path_factory.mktemp(request.param))
    yield started
    started.stop()


@pytest.fixture(params=BACKENDS)
def fresh_backend(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Backend]:
    """A just-booted firmware, for tests that leave it in a state only a reset leaves."""
    started = start_backend(request.param, tmp_path)
    yield started
    started.stop()


def read_boot_banner(path: str, timeout_s: float) -> Frame | None:
    """The BANNER frame queued since boot, read without flushing the port (pyserial's open
    and TCSAFLUSH would drop it), once the boot has ended with its STATE START -> NOP: a
    mirror opening the port before that event would rightly take it for a reset.
    Blocking: run it in a thread."""
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
    try:
        tty.setraw(fd, termios.TCSANOW)
        decoder = FrameDecoder()
        banner = None
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            ready, _, _ = select.select([fd], [], [], left)
            if ready:
                for frame in decoder.feed(os.read(fd, 4096)):
                    if frame.msg_type == MsgType.BANNER:
                        banner = frame
                    elif (frame.msg_type == MsgType.STATE and banner is not None
                          and StateEvent.decode(frame.payload).previous == State.START):
                        return banner
    finally:
        os.close(fd)
    return None


class RawClient:
    """Frames straight on the port, for the protocol checks the mirror never does."""

    def __init__(self, link: SerialLink) -> None:
        self.link = link
        self.decoder = FrameDecoder()
        self.received: list[Frame] = []

    @classmethod
    async def open(cls, path: str) -> RawClient:
        return cls(await SerialLink.open(path))

    async def send(self, data: bytes) -> None:
        await self.link.write(data)

    async def frame(self, seq: int, msg_type: int, payload: bytes = b"") -> None:
        await self.send(encode_frame(seq, msg_type, payload))

    async def wait_for(self, predicate, timeout_s: float) -> Frame | None:
        """The first frame (received before or now) matching `predicate`; consumed."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while True:
            for i, frame in enumerate(self.received):
                if predicate(frame):
                    return self.received.pop(i)
            left = deadline - loop.time()
            if left <= 0:
                return None
            try:
                data = await asyncio.wait_for(self.link.read(), left)
            except TimeoutError:
                return None
            self.received += self.decoder.feed(data)

    async def reply(self, seq: int, timeout_s: float = 2.0) -> Frame | None:
        replies = {MsgType.ACK, MsgType.NAK, MsgType.STATUS_REPLY}
        return await self.wait_for(lambda f: f.seq == seq and f.msg_type in replies, timeout_s)

    async def close(self) -> None:
        await self.link.close()
