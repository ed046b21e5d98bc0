"""The real firmware ELF in simavr (firmware/sim/run), driven over its pseudo-terminal.

Test helper only: frames go through the project codec (roboeye.control.frames); a reader
thread decodes replies and events; a heartbeat thread feeds the firmware's watchdog while
it moves. Timeouts are wall-clock and generous (simulated time may run slower than wall
time); timing assertions use the firmware's own clock (STATUS uptime_ms) or the recorded
pulses' simulated timestamps, never the wall clock.
"""

from __future__ import annotations

import contextlib
import os
import queue
import select
import shutil
import subprocess
import termios
import threading
import time
import tty
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from roboeye.control.frames import (
    Ack,
    Banner,
    Frame,
    FrameDecoder,
    MsgType,
    Nak,
    State,
    StateEvent,
    Status,
    TrajBegin,
    TrajData,
    TrajDone,
    TrajExec,
    encode_frame,
    points_crc,
)

FIRMWARE_DIR = Path(__file__).resolve().parents[2] / "firmware"
RUN = FIRMWARE_DIR / "sim" / "run"
BUILD = FIRMWARE_DIR / "build"
BRACCIO_ELF = BUILD / "roboeye-braccio.elf"
PCA9685_ELF = BUILD / "roboeye-pca9685.elf"
BRIDGE = BUILD / "sim" / "bridge"
HOST_TEST = BUILD / "host" / "test_core"
FUZZER = BUILD / "fuzz" / "fuzz_link"

#: Braccio servo pins in joint order: base, shoulder, elbow, wrist pitch, wrist roll, gripper.
SERVO_PINS = (11, 10, 9, 6, 5, 3)
REPLY_TYPES = (MsgType.ACK, MsgType.NAK, MsgType.STATUS_REPLY)
TOOLCHAIN = ("avr-gcc", "avr-size", "clang++", "simavr")


def require_build(*paths: Path) -> None:
    """Fail (never skip) with the fix when the toolchain or a build output is missing."""
    missing_tools = [tool for tool in TOOLCHAIN if shutil.which(tool) is None]
    if missing_tools:
        raise AssertionError(
            f"firmware toolchain missing ({', '.join(missing_tools)}): install the Debian packages"
            " gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev libelf-dev clang"
            " libclang-rt-14-dev (`make test` as root does), then `make -C firmware`"
        )
    missing = [str(p) for p in paths if not p.exists()]
    if missing:
        raise AssertionError(f"firmware build outputs missing: {missing}: run `make -C firmware`")


def width_to_deg(width_us: float) -> float:
    """Inverse of the Servo library's map: 544 us at 0 degrees to 2400 us at 180 degrees."""
    return (width_us - 544.0) * 180.0 / (2400.0 - 544.0)


@dataclass(frozen=True)
class PulseFrame:
    """One 20 ms servo frame: the six pulses starting with the base's, in degrees."""

    t_us: int
    deg: tuple[float, ...]

    def rounded(self) -> tuple[int, ...]:
        return tuple(round(d) for d in self.deg)


def read_edges(path: Path) -> list[tuple[int, int]]:
    """The bridge's pin-12 log: (sim_time_us, level), one per edge."""
    return [(int(t), int(v)) for t, v in (line.split(",") for line in path.read_text().split())]


def read_pca9685_widths(path: Path) -> list[tuple[int, int, int, int]]:
    """The emulated PCA9685's log: (sim_time_us, channel, width_us, counts), one per change
    of an output (counts of 4096 high per period; 0 when off)."""
    if not path.exists():
        return []
    rows = (line.split(",") for line in path.read_text().splitlines())
    return [(int(t), int(ch), int(w), int(c)) for t, ch, w, c in rows]


def read_pulse_frames(path: Path) -> list[PulseFrame]:
    """Groups the bridge's CSV pulses (sim_time_us,pin,width_us) into complete frames."""
    frames: list[PulseFrame] = []
    current: dict[int, float] = {}
    start = 0
    if not path.exists():
        return frames
    for line in path.read_text().splitlines():
        t_text, pin_text, width_text = line.split(",")
        pin, t_us = int(pin_text), int(t_text)
        if pin == SERVO_PINS[0]:
            current, start = {}, t_us
        current[pin] = width_to_deg(float(width_text))
        if pin == SERVO_PINS[-1] and len(current) == len(SERVO_PINS):
            frames.append(PulseFrame(start, tuple(current[p] for p in SERVO_PINS)))
    return frames


#: The bridge prints its pty at once; on a loaded machine one start once printed nothing for
#: the whole test timeout (never seen twice in a row): a start gets this long, then another.
BRIDGE_START_S = 60.0


def _start_bridge(args: list[str], attempts: int = 2) -> tuple[subprocess.Popen, str]:
    """The bridge process and the pty it printed on its first line; a start that prints
    nothing in BRIDGE_START_S is killed (never left behind) and tried once more."""
    line = ""
    for _ in range(attempts):
        proc = subprocess.Popen(args, stdout=subprocess.PIPE, text=True)
        assert proc.stdout is not None
        ready, _, _ = select.select([proc.stdout], [], [], BRIDGE_START_S)
        line = proc.stdout.readline().strip() if ready else ""
        if line.startswith("/dev/"):
            return proc, line
        proc.kill()
        proc.wait(10)
    raise AssertionError(f"bridge printed {line!r} instead of a pty ({attempts} starts of "
                         f"{BRIDGE_START_S:g} s)")


class SimFirmware:
    """One firmware in simavr and the host end of its serial line."""

    def __init__(
        self,
        elf: Path,
        pulses: Path | None = None,
        pca9685: Path | None = None,
        soft_start: Path | None = None,
    ) -> None:
        require_build(elf, BRIDGE)
        args = [str(RUN), str(elf)] + (["--pulses", str(pulses)] if pulses else [])
        args += ["--pca9685", str(pca9685)] if pca9685 else []
        args += ["--soft-start", str(soft_start)] if soft_start else []
        self.pulses_path = pulses
        self._proc, self.pty = _start_bridge(args)
        self._fd = os.open(self.pty, os.O_RDWR | os.O_NOCTTY)
        tty.setraw(self._fd, termios.TCSANOW)  # TCSAFLUSH would drop the queued banner
        self._decoder = FrameDecoder()
        self._inbox: queue.Queue[Frame] = queue.Queue()
        self.events: list[Frame] = []  # every non-reply frame, in arrival order
        self._events_lock = threading.Lock()
        self._seq = 0
        self._write_lock = threading.Lock()
        self._stop = threading.Event()
        self._heartbeat = threading.Event()
        self._threads = [
            threading.Thread(target=self._read_loop, daemon=True),
            threading.Thread(target=self._heartbeat_loop, daemon=True),
        ]
        for t in self._threads:
            t.start()
        self._wait_boot()

    def _wait_boot(self, timeout: float = 30.0) -> None:
        """Bytes sent before the firmware enables its UART are lost: wait for the banner."""
        deadline = time.monotonic() + timeout
        while not self.event_list(MsgType.BANNER):
            if time.monotonic() > deadline:
                self.close()
                raise AssertionError(f"no boot banner from {self.pty} within {timeout} s")
            time.sleep(0.02)

    # ------------------------------------------------------------------------- plumbing
    def _read_loop(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self._fd], [], [], 0.05)
            if not ready:
                continue
            try:
                data = os.read(self._fd, 4096)
            except OSError:
                return
            for frame in self._decoder.feed(data):
                if frame.msg_type in REPLY_TYPES:
                    self._inbox.put(frame)
                else:
                    with self._events_lock:
                        self.events.append(frame)

    def _heartbeat_loop(self) -> None:
        while not self._stop.wait(0.1):
            if self._heartbeat.is_set():
                self.send(MsgType.HEARTBEAT)

    def close(self) -> None:
        self._stop.set()
        self._proc.terminate()
        self._proc.wait(timeout=10)
        with contextlib.suppress(OSError):
            os.close(self._fd)

    def next_seq(self) -> int:
        with self._write_lock:
            self._seq = self._seq % 255 + 1
            return self._seq

    def write(self, data: bytes) -> None:
        with self._write_lock:
            os.write(self._fd, data)

    def send(self, msg_type: int, payload: bytes = b"", seq: int | None = None) -> int:
        seq = self.next_seq() if seq is None else seq
        self.write(encode_frame(seq, msg_type, payload))
        return seq

    def heartbeat(self, on: bool) -> None:
        if on:
            self._heartbeat.set()
        else:
            self._heartbeat.clear()

    # ---------------------------------------------------------------------------- replies
    def reply(self, seq: int, timeout: float = 10.0) -> Frame:
        """The next reply carrying this seq (heartbeat ACKs and stale replies are skipped)."""
        deadline = time.monotonic() + timeout
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise AssertionError(f"no reply to seq {seq} within {timeout} s")
            try:
                frame = self._inbox.get(timeout=remaining)
            except queue.Empty:
                continue
            if frame.seq == seq:
                return frame

    def request(self, msg_type: int, payload: bytes = b"", seq: int | None = None) -> Frame:
        return self.reply(self.send(msg_type, payload, seq))

    def ack(self, msg_type: int, payload: bytes = b"", seq: int | None = None) -> Ack:
        frame = self.request(msg_type, payload, seq)
        assert frame.msg_type == MsgType.ACK, f"{MsgType(msg_type).name}: {frame}"
        return Ack.decode(frame.payload)

    def nak(self, msg_type: int, payload: bytes = b"", seq: int | None = None) -> Nak:
        frame = self.request(msg_type, payload, seq)
        assert frame.msg_type == MsgType.NAK, f"{MsgType(msg_type).name}: {frame}"
        return Nak.decode(frame.payload)

    def status(self) -> Status:
        frame = self.request(MsgType.STATUS)
        assert frame.msg_type == MsgType.STATUS_REPLY, f"STATUS: {frame}"
        return Status.decode(frame.payload)

    def wait_sim_ms(self, ms: int, timeout: float = 60.0) -> int:
        """Lets `ms` of firmware time pass (by its own clock) and returns the uptime reached:
        a wall-clock sleep gives a simulation that falls behind on a loaded machine less."""
        target = self.status().uptime_ms + ms
        deadline = time.monotonic() + timeout
        while (uptime := self.status().uptime_ms) < target:
            if time.monotonic() > deadline:
                raise AssertionError(f"firmware clock at {uptime} ms, {target} ms not reached "
                                     f"within {timeout} s")
            time.sleep(0.05)
        return uptime

    # ----------------------------------------------------------------------------- events
    def clear_events(self) -> None:
        """Forgets the events seen so far, before a command whose events we wait for."""
        with self._events_lock:
            self.events.clear()

    def event_list(self, msg_type: int) -> list[Frame]:
        with self._events_lock:
            return [f for f in self.events if f.msg_type == msg_type]

    def banner(self, timeout: float = 10.0) -> Banner:
        frame = self._wait_event(lambda f: f.msg_type == MsgType.BANNER, timeout)
        return Banner.decode(frame.payload)

    def wait_state(self, state: State, timeout: float = 60.0) -> StateEvent:
        def entered(frame: Frame) -> bool:
            if frame.msg_type != MsgType.STATE:
                return False
            return StateEvent.decode(frame.payload).next == state

        return StateEvent.decode(self._wait_event(entered, timeout).payload)

    def wait_traj_done(self, traj_id: int, timeout: float = 60.0) -> TrajDone:
        def done(frame: Frame) -> bool:
            if frame.msg_type != MsgType.TRAJ_DONE:
                return False
            return TrajDone.decode(frame.payload).traj_id == traj_id

        return TrajDone.decode(self._wait_event(done, timeout).payload)

    def _wait_event(self, match, timeout: float) -> Frame:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._events_lock:
                for frame in self.events:
                    if match(frame):
                        self.events.remove(frame)
                        return frame
            time.sleep(0.02)
        raise AssertionError(f"event not seen within {timeout} s; events: {self.events}")

    # ------------------------------------------------------------------------- procedures
    def initialize(self) -> None:
        """NOP -> INITIALIZE (soft start, move home) -> READY, with heartbeats."""
        self.heartbeat(True)
        self.clear_events()
        assert self.ack(MsgType.INITIALIZE).state == State.INITIALIZE
        self.wait_state(State.READY)

    def home(self) -> None:
        """READY -> keypoint move home (in KEYPOINTS_TRAJECTORY) -> READY."""
        self.clear_events()
        assert self.ack(MsgType.HOME).state == State.KEYPOINTS_TRAJECTORY
        self.wait_state(State.READY)

    def load(
        self, traj_type: int, points: Sequence[Sequence[int]], delta_t_ms: int, traj_id: int
    ) -> None:
        begin = TrajBegin(traj_type, len(points), delta_t_ms, traj_id).encode()
        assert self.ack(MsgType.TRAJ_BEGIN, begin).state == State.LOAD_TRAJECTORY
        for start in range(0, len(points), 10):
            chunk = tuple(tuple(p) for p in points[start : start + 10])
            assert self.ack(MsgType.TRAJ_DATA, TrajData(start, chunk).encode()).state == (
                State.LOAD_TRAJECTORY
            )

    def exec_payload(self, points: Sequence[Sequence[int]], traj_id: int) -> bytes:
        return TrajExec(traj_id, points_crc(points)).encode()


@contextlib.contextmanager
def running(
    elf: Path,
    pulses: Path | None = None,
    pca9685: Path | None = None,
    soft_start: Path | None = None,
) -> Iterator[SimFirmware]:
    sim = SimFirmware(elf, pulses, pca9685, soft_start)
    try:
        yield sim
    finally:
        sim.close()
