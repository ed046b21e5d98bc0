"""Driver of the original RoboEye firmware's byte protocol (FACTS.md; RoboEye V).

Every command byte comes back as an echo and every transition as (previous, next); READY
sends the 6 joint bytes on entry. A trajectory is a packet (traj_type, N, delta_t_ms, N x 6
bytes) echoed whole: the driver compares the echo and answers 1 (execute) or 0 (discard),
so a corrupted packet never runs. The protocol has no status query, no e-stop and no
sequence numbers: status is what the driver tracked; estop raises NotSupported.
"""

from __future__ import annotations

import asyncio
from collections.abc import Sequence

from roboeye.control.driver import ArmState, Lifecycle, StreamDriver, state_name
from roboeye.control.errors import (
    FirmwareReset,
    LinkLost,
    LinkTimeout,
    MotionFailed,
    NotSupported,
    ProtocolError,
)
from roboeye.control.frames import State, TrajType
from roboeye.control.transport import LinkFactory

N_STATES = 10
MAX_POINTS = 170
START_BYTES = 11  # n_states, max_points, home[6], three delays


class LegacyRoboEyeDriver(StreamDriver):
    name = "roboeye-legacy"

    def __init__(
        self,
        factory: LinkFactory,
        reset_wait_s: float = 2.0,
        reply_timeout_s: float = 1.0,
        motion_timeout_s: float = 30.0,
    ) -> None:
        super().__init__(factory)
        self.reset_wait_s = reset_wait_s
        self.reply_timeout_s = reply_timeout_s
        self.motion_timeout_s = motion_timeout_s
        self.state: State | None = None
        self.home_deg: tuple[int, ...] | None = None
        self.joints: tuple[int, ...] | None = None
        self._lock = asyncio.Lock()

    # ------------------------------------------------------------------ link
    async def connect(self) -> ArmState:
        reader = await self._open()
        # A real Uno reboots on port open: its START bytes and (START, NOP) come within the
        # wait. If they do not (the board was already running), assume it waits in NOP.
        try:
            start = await reader.read_exact(START_BYTES + 2, self.reset_wait_s)
        except TimeoutError:
            reader.drop_pending()
            self.state = State.NOP
        else:
            if start[0] != N_STATES or start[-2:] != bytes((State.START, State.NOP)):
                raise ProtocolError(f"roboeye-legacy: unexpected start bytes {start.hex()}")
            self.home_deg = tuple(start[2:8])
            self.state = State.NOP
        self.lifecycle = Lifecycle.ACTIVE
        return await self.status()

    async def _read(self, n: int, timeout_s: float, what: str) -> bytes:
        assert self._reader is not None
        try:
            return await self._reader.read_exact(n, timeout_s)
        except TimeoutError:
            raise LinkTimeout(f"roboeye-legacy: no {what} within {timeout_s:g} s") from None

    async def _send(self, data: bytes) -> None:
        if self._reader is None:
            raise LinkLost("roboeye-legacy driver is not connected")
        await self._reader.link.write(data)

    async def _command(self, byte: int) -> None:
        assert self._reader is not None
        stale = self._reader.drop_pending()  # nothing unrequested is ever a reply
        if stale.startswith(bytes((N_STATES, MAX_POINTS))):
            self.state = State.NOP
            raise FirmwareReset("roboeye-legacy: the firmware restarted (START bytes)")
        await self._send(bytes((byte,)))
        echo = await self._read(1, self.reply_timeout_s, f"echo of command {byte}")
        if echo[0] != byte:
            raise ProtocolError(f"roboeye-legacy: command {byte} echoed as {echo[0]}")

    async def _transition(self, expected: set[State], timeout_s: float) -> State:
        pair = await self._read(2, timeout_s, "transition")
        previous, nxt = pair
        if previous != self.state:
            if previous == State.START:
                self.state = State.START
                raise FirmwareReset("roboeye-legacy: the firmware restarted")
            raise ProtocolError(
                f"roboeye-legacy: transition {previous}->{nxt} but the driver was in "
                f"{state_name(self.state)}"
            )
        try:
            self.state = State(nxt)
        except ValueError:
            raise ProtocolError(f"roboeye-legacy: unknown state {nxt}") from None
        if self.state not in expected:
            raise MotionFailed(f"roboeye-legacy: went to {self.state.name}")
        return self.state

    async def _enter_ready(self, timeout_s: float) -> None:
        await self._transition({State.READY}, timeout_s)
        self.joints = tuple(await self._read(6, self.reply_timeout_s, "joint bytes"))

    def _require(self, *states: State) -> None:
        if self.state not in states:
            names = ", ".join(s.name for s in states)
            raise MotionFailed(
                f"roboeye-legacy: needs state {names}, the arm is in {state_name(self.state)}"
            )

    # ------------------------------------------------------------------ commands
    async def status(self) -> ArmState:
        return ArmState(state_name(self.state), self.joints)

    async def initialize(self) -> ArmState:
        async with self._lock:
            self._require(State.NOP)
            await self._command(1)
            await self._transition({State.INITIALIZE}, self.reply_timeout_s)
            await self._enter_ready(self.motion_timeout_s)
        return await self.status()

    async def home(self) -> ArmState:
        async with self._lock:
            self._require(State.READY)
            await self._command(2)
            await self._transition({State.KEYPOINTS_TRAJECTORY}, self.reply_timeout_s)
            await self._enter_ready(self.motion_timeout_s)
        return await self.status()

    async def _execute(
        self, traj_type: TrajType, points: Sequence[Sequence[int]], delta_t_ms: int
    ) -> ArmState:
        if not 1 <= len(points) <= MAX_POINTS:
            raise ValueError(f"roboeye-legacy: 1..{MAX_POINTS} points, got {len(points)}")
        if not 0 < delta_t_ms <= 255:
            raise ValueError(f"roboeye-legacy: delta_t_ms must fit a byte, got {delta_t_ms}")
        if any(len(p) != 6 or not all(0 <= v <= 180 for v in p) for p in points):
            raise ValueError("roboeye-legacy: each point needs 6 servo degrees in 0..180")
        packet = bytes((traj_type, len(points), delta_t_ms)) + b"".join(bytes(p) for p in points)
        async with self._lock:
            self._require(State.READY)
            await self._command(1)
            await self._transition({State.LOAD_TRAJECTORY}, self.reply_timeout_s)
            await self._send(packet)
            echo = await self._read(len(packet), self.reply_timeout_s, "trajectory echo")
            await self._command(1 if echo == packet else 0)
            if echo != packet:
                await self._enter_ready(self.reply_timeout_s)
                raise MotionFailed("roboeye-legacy: trajectory echo differs; not executed")
            running = State.POINTWISE_TRAJECTORY if traj_type == 1 else State.KEYPOINTS_TRAJECTORY
            await self._transition({running}, self.reply_timeout_s)
            await self._enter_ready(self.motion_timeout_s)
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
            await self._command(0)
            await self._transition({State.RELEASE}, self.reply_timeout_s)
            await self._transition({State.NOP}, self.motion_timeout_s)
        return await self.status()

    async def estop(self) -> ArmState:
        raise NotSupported("the original RoboEye firmware has no e-stop command")
