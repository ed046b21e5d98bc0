"""Emulator of the original RoboEye firmware's byte protocol (FACTS.md, RoboEye V-A).

Every command byte is echoed; every transition is sent as the two bytes (previous, next).
START waits its delay, sends the number of states (10), the maximum of points (170), the 6
home bytes and the start/initialise/release delays in seconds (1, 6, 1), then moves to NOP.
NOP: 1 -> INITIALIZE, 0 -> END. READY sends the 6 current joint bytes on entry; 0 -> RELEASE,
2 -> go home, 1 or 3-8 -> LOAD_TRAJECTORY. The trajectory packet (traj_type, N, delta_t_ms,
N x 6 joint bytes) is echoed whole; the host answers 1 (execute) or 0 (discard); N > 170 ->
ERROR_STATE. ERROR_STATE accepts only 0 -> RELEASE. No joint-limit check, as the original.

Choices where the description is silent: "go home" runs as KEYPOINTS_TRAJECTORY and back to
READY (two transitions, then the joint bytes); a discarded packet goes back to READY; RELEASE
lasts the release delay then enters NOP.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass

from roboeye.control.frames import State
from roboeye.control.motion import joint_steps, keypoint_steps
from roboeye.sim.emulator_base import ScriptedEmulator

N_STATES = 10
MAX_POINTS = 170


@dataclass(frozen=True)
class LegacyConfig:
    home: tuple[int, ...] = (90, 90, 90, 90, 90, 73)
    start_s: float = 1.0
    initialize_s: float = 6.0
    release_s: float = 1.0
    step_ms: int = 20


class LegacyRoboEyeEmulator(ScriptedEmulator[int]):
    #: Called with the servo angles (gripper last) every time the firmware writes them.
    on_servo_write: Callable[[tuple[float, ...]], None] | None = None

    def __init__(self, send: Callable[[bytes], None], config: LegacyConfig | None = None):
        super().__init__(send)
        self.config = config or LegacyConfig()
        self.joints = tuple(self.config.home)
        self.executions: list[tuple[int, int, tuple[tuple[int, ...], ...]]] = []
        self.state = State.START
        self.reset()

    def receive(self, data: bytes) -> None:
        for byte in data:
            self._queue.put_nowait(byte)

    def _transition(self, state: State) -> None:
        self._send(bytes((self.state, state)))
        self.state = state

    async def _byte(self, echo: bool = True) -> int:
        byte = await self._queue.get()
        if echo:
            self._send(bytes((byte,)))
        return byte

    async def _move(self, steps, delta_t_ms: int) -> None:
        for joints in steps:
            await asyncio.sleep(delta_t_ms / 1000)
            self.joints = tuple(joints)
            if self.on_servo_write is not None:
                self.on_servo_write(tuple(map(float, joints)))

    def _enter_ready(self) -> None:
        self._transition(State.READY)
        self._send(bytes(self.joints))

    async def _run(self) -> None:
        cfg = self.config
        self.state = State.START
        await asyncio.sleep(cfg.start_s)
        self._send(bytes((N_STATES, MAX_POINTS, *cfg.home, 1, 6, 1)))
        self._transition(State.NOP)
        while True:
            if self.state is State.NOP:
                byte = await self._byte()
                if byte == 1:
                    self._transition(State.INITIALIZE)
                    await asyncio.sleep(cfg.initialize_s)
                    await self._move(joint_steps(self.joints, cfg.home), cfg.step_ms)
                    self._enter_ready()
                elif byte == 0:
                    self._transition(State.END)
            elif self.state is State.READY:
                byte = await self._byte()
                if byte == 0:
                    await self._release()
                elif byte == 2:
                    self._transition(State.KEYPOINTS_TRAJECTORY)
                    lo, hi = (0,) * 6, (180,) * 6
                    await self._move(keypoint_steps(self.joints, [cfg.home], lo, hi), cfg.step_ms)
                    self._enter_ready()
                elif 1 <= byte <= 8:
                    self._transition(State.LOAD_TRAJECTORY)
                    await self._load()
            elif self.state is State.ERROR_STATE:
                if await self._byte() == 0:
                    await self._release()
            else:  # END: holds until a reset
                await self._queue.get()

    async def _release(self) -> None:
        self._transition(State.RELEASE)
        await asyncio.sleep(self.config.release_s)
        self._transition(State.NOP)

    async def _load(self) -> None:
        header = [await self._byte(echo=False) for _ in range(3)]
        traj_type, n_points, delta_t_ms = header
        if n_points > MAX_POINTS:
            self._send(bytes(header))
            self._transition(State.ERROR_STATE)
            return
        data = [await self._byte(echo=False) for _ in range(6 * n_points)]
        self._send(bytes(header + data))
        confirm = await self._byte()
        points = tuple(tuple(data[i : i + 6]) for i in range(0, len(data), 6))
        if confirm != 1 or traj_type not in (1, 2) or not points:
            self._enter_ready()
            return
        self.executions.append((traj_type, delta_t_ms, points))
        if traj_type == 1:
            self._transition(State.POINTWISE_TRAJECTORY)
            await self._move(points, delta_t_ms)
        else:
            self._transition(State.KEYPOINTS_TRAJECTORY)
            lo, hi = (0,) * 6, (180,) * 6
            await self._move(keypoint_steps(self.joints, points, lo, hi), delta_t_ms)
        self._enter_ready()
