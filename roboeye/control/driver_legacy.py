"""Driver of the original RoboEye firmware's byte protocol (FACTS.md "RoboEye's firmware";
its faithful emulator is roboeye.sim.emulator_legacy).

Byte order, as the firmware's source sends it: a command byte is echoed, a transition comes
as (previous, next), READY sends the 6 joint bytes after its transition. A trajectory
(type, N, delta_t_ms, N x 6 bytes) is echoed whole and followed AT ONCE by the transition to
POINTWISE (5) or KEYPOINTS (6); only then does the firmware read the check byte: 1 runs it,
anything else sends it to ERROR_STATE. The driver compares the echo and answers 1 only when
it is exact, so a corrupted packet never runs (the firmware is then in ERROR_STATE and must
be released). `home` is the firmware's command 2: a FORCED home, every servo written home at
once without interpolation.

The protocol has no status query, no e-stop and no sequence numbers. A board that reboots
when the port opens (a USB Uno) sends its 11 boot bytes and (START, NOP); one that does not
(reopened while running) sends nothing, and then the state is UNKNOWN: the driver never
assumes NOP. From UNKNOWN only commands whose byte does what was asked or nothing are sent:
`move`/`pointwise` use the load command 3 (NOP, ERROR_STATE and END ignore it), `home` the
byte 2 (ignored there too); `initialize` (1) and `release` (0) are refused, since in READY 1
starts a load and in NOP 0 ends the firmware. Whenever a reply is missing or not the one the
source sends, the state becomes UNKNOWN and the positions unknown.
"""

from __future__ import annotations

import asyncio
from collections.abc import Sequence
from dataclasses import dataclass

from roboeye.control.driver import ArmState, Lifecycle, StreamDriver, state_name
from roboeye.control.errors import (
    FirmwareReset,
    LinkTimeout,
    MotionFailed,
    NotSupported,
    ProtocolError,
)
from roboeye.control.frames import State, TrajType
from roboeye.control.transport import BufferedReader, LinkFactory

N_JOINTS = 6
MAX_POINTS = 170
BANNER_BYTES = 11  # n_joints, max_points, home[6], start / initialise / release delays (s)
CMD_RELEASE = 0
CMD_INITIALIZE = 1
CMD_FORCED_HOME = 2
CMD_LOAD = 3  # READY loads on 1 or 3-8; 3 is ignored by NOP, ERROR_STATE and END
CHECK_RUN = 1
CHECK_DISCARD = 0
MARGIN_S = 1.0  # on top of the firmware's own delays


@dataclass(frozen=True)
class Banner:
    """The 11 bytes the firmware sends when it boots."""

    n_joints: int
    max_points: int
    home_deg: tuple[int, ...]
    start_s: int
    initialize_s: int
    release_s: int

    @classmethod
    def decode(cls, data: bytes) -> Banner:
        return cls(data[0], data[1], tuple(data[2:8]), data[8], data[9], data[10])


DEFAULT_BANNER = Banner(N_JOINTS, MAX_POINTS, (87, 81, 99, 95, 90, 0), 1, 6, 1)


class StateUnknown(MotionFailed):
    """The driver cannot tell the firmware's state, so it will not send this command."""


class LegacyRoboEyeDriver(StreamDriver):
    name = "roboeye-legacy"

    def __init__(
        self,
        factory: LinkFactory,
        reset_wait_s: float = 2.0,
        reply_timeout_s: float = 1.0,
        step_margin: float = 1.5,
        time_scale: float = 1.0,
    ) -> None:
        super().__init__(factory)
        self.reset_wait_s = reset_wait_s
        self.reply_timeout_s = reply_timeout_s
        self.step_margin = step_margin  # motion timeouts: expected time x this + margin
        self.time_scale = time_scale  # the firmware's delays stretched (a slow simulator)
        self.state: State | None = None
        self.banner: Banner | None = None
        self.joints: tuple[int, ...] | None = None
        self.unknown_reason = "not connected"
        self._lock = asyncio.Lock()

    @property
    def home_deg(self) -> tuple[int, ...] | None:
        return self.banner.home_deg if self.banner else None

    @property
    def _delays(self) -> Banner:
        return self.banner or DEFAULT_BANNER

    # ------------------------------------------------------------------ link
    async def connect(self) -> ArmState:
        reader = await self._open()
        self.lifecycle = Lifecycle.ACTIVE
        self._lose("no boot bytes when the port opened: the board did not reboot")
        try:
            first = await reader.read_exact(1, self.reset_wait_s)
        except TimeoutError:
            return await self.status()
        await self._boot(first)
        return await self.status()

    async def _boot(self, first: bytes) -> None:
        """The board rebooted: its banner (unless the open flushed it), then (START, NOP)."""
        assert self._reader is not None
        if first[0] == State.START:  # only the transition: the banner went before we opened
            head = first
        else:
            head = first + await self._read(BANNER_BYTES - 1, self.reply_timeout_s, "boot bytes")
            banner = Banner.decode(head)
            if (banner.n_joints, banner.max_points) != (N_JOINTS, MAX_POINTS):
                self._lose("unexpected boot bytes")
                raise ProtocolError(f"roboeye-legacy: unexpected boot bytes {head.hex()}")
            self.banner = banner
            head = b""
        wait_s = self._firmware_s(self._delays.start_s)
        pair = head + await self._read(2 - len(head), wait_s, "START -> NOP after the boot bytes")
        if pair != bytes((State.START, State.NOP)):
            self._lose("unexpected bytes after the boot")
            raise ProtocolError(f"roboeye-legacy: expected START -> NOP, got {pair.hex()}")
        self.state = State.NOP

    def _firmware_s(self, delay_s: float) -> float:
        """How long to wait for something that takes the firmware `delay_s`."""
        return delay_s * self.time_scale + self.reply_timeout_s + MARGIN_S

    def _lose(self, reason: str) -> None:
        """The firmware's state and position are no longer known."""
        self.state = None
        self.joints = None
        self.unknown_reason = reason

    async def _read(self, n: int, timeout_s: float, what: str) -> bytes:
        assert self._reader is not None
        try:
            return await self._reader.read_exact(n, timeout_s)
        except TimeoutError:
            got = self._reader.drop_pending()
            self._lose(f"no {what}")
            raise LinkTimeout(
                f"roboeye-legacy: no {what} within {timeout_s:g} s"
                + (f" (got {got.hex()})" if got else "")
                + "; the arm's state is now unknown"
            ) from None

    async def _expect(self, expected: bytes, timeout_s: float, what: str) -> None:
        got = await self._read(len(expected), timeout_s, what)
        if got != expected:
            self._lose(f"unexpected reply to {what}")
            raise ProtocolError(
                f"roboeye-legacy: {what}: expected {expected.hex()}, got {got.hex()}; the "
                "arm's state is now unknown"
            )

    def _reader_or_fail(self) -> BufferedReader:
        if self._reader is None:
            raise StateUnknown("roboeye-legacy driver is not connected")
        return self._reader

    async def _send(self, data: bytes) -> None:
        await self._reader_or_fail().link.write(data)

    def _check_unrequested(self) -> None:
        """Nothing unrequested is a reply; a reboot shows as its boot bytes."""
        stale = self._reader_or_fail().drop_pending()
        if stale:
            self._lose(f"unrequested bytes {stale.hex()}")
            if stale.startswith(bytes((N_JOINTS, MAX_POINTS))):
                raise FirmwareReset("roboeye-legacy: the firmware restarted (boot bytes); "
                                    "reconnect")
            raise ProtocolError(f"roboeye-legacy: unrequested bytes {stale.hex()}; the "
                                "arm's state is now unknown")

    def _require(self, *states: State | None) -> None:
        if self.state in states:
            return
        if self.state is None:
            raise StateUnknown(
                f"roboeye-legacy: the arm's state is unknown ({self.unknown_reason}); this "
                "command could do something else in another state: reset the board and "
                "connect again (`home`, `move` and `pointwise` are safe to try from READY)"
            )
        names = ", ".join(s.name for s in states if s is not None)
        raise MotionFailed(
            f"roboeye-legacy: needs state {names}, the arm is in {state_name(self.state)}"
        )

    async def _command(self, byte: int, nxt: State, timeout_s: float | None = None) -> None:
        """Send a command byte; expect its echo and the transition (state, nxt)."""
        self._check_unrequested()
        previous = self.state
        await self._send(bytes((byte,)))
        echo = await self._read(1, self.reply_timeout_s, f"echo of command {byte}")
        if echo[0] != byte:
            self._lose(f"command {byte} echoed as {echo[0]}")
            raise ProtocolError(f"roboeye-legacy: command {byte} echoed as {echo[0]}; the "
                                "arm's state is now unknown")
        await self._transition(previous, nxt, timeout_s or self.reply_timeout_s)

    async def _transition(self, previous: State | None, nxt: State, timeout_s: float) -> None:
        pair = await self._read(2, timeout_s, f"transition to {nxt.name}")
        if previous is not None and pair[0] != previous:
            self._lose(f"transition {pair.hex()}")
            raise ProtocolError(f"roboeye-legacy: transition {pair[0]}->{pair[1]}, expected "
                                f"{previous.name}->{nxt.name}; the arm's state is now unknown")
        try:
            reached = State(pair[1])
        except ValueError:
            self._lose(f"transition {pair.hex()}")
            raise ProtocolError(f"roboeye-legacy: unknown state {pair[1]}") from None
        self.state = reached
        if reached is not nxt:
            self.joints = None if reached is not State.READY else self.joints
            raise MotionFailed(f"roboeye-legacy: went to {reached.name}, expected {nxt.name}")

    async def _joint_bytes(self, expected: Sequence[int] | None) -> None:
        """READY sends the 6 current joint bytes after its transition."""
        joints = tuple(await self._read(N_JOINTS, self.reply_timeout_s, "joint bytes"))
        if expected is not None and joints != tuple(expected):
            self._lose(f"READY reported {list(joints)}")
            raise ProtocolError(f"roboeye-legacy: READY reported {list(joints)}, expected "
                                f"{list(expected)}")
        self.joints = joints

    # ------------------------------------------------------------------ commands
    async def status(self) -> ArmState:
        error = None if self.state is not None else self.unknown_reason
        return ArmState(state_name(self.state), self.joints, error)

    async def initialize(self) -> ArmState:
        async with self._lock:
            self._require(State.NOP)
            await self._command(CMD_INITIALIZE, State.INITIALIZE)
            wait_s = self._firmware_s(self._delays.initialize_s)
            await self._transition(State.INITIALIZE, State.READY, wait_s)
            await self._joint_bytes(self.home_deg)
        return await self.status()

    async def home(self) -> ArmState:
        """The firmware's FORCED home: every servo jumps to home, no interpolation."""
        async with self._lock:
            self._require(State.READY, None)
            await self._command(CMD_FORCED_HOME, State.READY)
            await self._joint_bytes(self.home_deg)
        return await self.status()

    def _motion_s(self, traj_type: int, points: Sequence[Sequence[int]], delta_t_ms: int) -> float:
        """How long the firmware takes: pointwise, N x delta_t; keypoints, per keypoint the
        largest joint travel (at least 1 step) x delta_t."""
        if traj_type == TrajType.POINTWISE:
            steps = len(points)
        else:
            steps, current = 0, self.joints
            for point in points:
                travel = (max(abs(a - b) for a, b in zip(point, current, strict=True))
                          if current is not None else 255)
                steps += max(1, travel)
                current = tuple(point)
        return steps * delta_t_ms / 1000

    async def _execute(
        self, traj_type: TrajType, points: Sequence[Sequence[int]], delta_t_ms: int
    ) -> ArmState:
        if not 1 <= len(points) <= MAX_POINTS:
            raise ValueError(f"roboeye-legacy: 1..{MAX_POINTS} points, got {len(points)}")
        if not 0 < delta_t_ms <= 255:
            raise ValueError(f"roboeye-legacy: delta_t_ms must fit a byte, got {delta_t_ms}")
        if any(len(p) != N_JOINTS or not all(0 <= v <= 180 for v in p) for p in points):
            raise ValueError("roboeye-legacy: each point needs 6 servo degrees in 0..180")
        packet = bytes((traj_type, len(points), delta_t_ms)) + b"".join(bytes(p) for p in points)
        running = (State.POINTWISE_TRAJECTORY if traj_type == TrajType.POINTWISE
                   else State.KEYPOINTS_TRAJECTORY)
        async with self._lock:
            self._require(State.READY, None)
            motion_s = self._motion_s(traj_type, points, delta_t_ms)
            await self._command(CMD_LOAD, State.LOAD_TRAJECTORY)
            await self._send(packet)
            echo = await self._read(len(packet) + 2, self.reply_timeout_s, "trajectory echo")
            if echo[-2:] != bytes((State.LOAD_TRAJECTORY, running)):
                self._lose(f"after the trajectory: {echo[-2:].hex()}")
                raise ProtocolError(
                    f"roboeye-legacy: trajectory echo without LOAD -> {running.name} "
                    f"({echo.hex()}); the arm's state is now unknown (not executed)"
                )
            self.state = running
            if echo[:-2] != packet:
                await self._command(CHECK_DISCARD, State.ERROR_STATE)
                self.joints = None
                raise MotionFailed("roboeye-legacy: trajectory echo differs; discarded, not "
                                   "executed (the firmware is in ERROR_STATE: release it)")
            await self._command(CHECK_RUN, State.READY,
                                self._firmware_s(motion_s * self.step_margin))
            await self._joint_bytes(points[-1])
        return await self.status()

    async def execute_keypoints(
        self, points_servo_deg: Sequence[Sequence[int]], delta_t_ms: int
    ) -> ArmState:
        return await self._execute(TrajType.KEYPOINTS, points_servo_deg, delta_t_ms)

    async def execute_pointwise(
        self, points_servo_deg: Sequence[Sequence[int]], delta_t_ms: int
    ) -> ArmState:
        return await self._execute(TrajType.POINTWISE, points_servo_deg, delta_t_ms)

    async def release(self) -> ArmState:
        async with self._lock:
            self._require(State.READY, State.ERROR_STATE)
            await self._command(CMD_RELEASE, State.RELEASE)
            self.joints = None  # detached: no servo holds a position
            wait_s = self._firmware_s(self._delays.release_s)
            await self._transition(State.RELEASE, State.NOP, wait_s)
        return await self.status()

    async def estop(self) -> ArmState:
        raise NotSupported("the original RoboEye firmware has no e-stop command")
