"""Driver of the Visarm firmware's ASCII protocol (FACTS.md; Visarm III-A).

`SET a1 .. a6` replies `OK` (or `READY`, by firmware version) after the motion; `GET`
replies `ANGLES a1 .. a6`. Debug lines (`RAW: '...'`, `COUNT=n`) are skipped. Opening the
port resets the Uno: connect waits `reset_wait_s`, drops what the bootloader printed and
checks with GET. The firmware has no states, trajectory buffer, release or e-stop: a
trajectory is one SET per point (each SET moves the servos one after the other at the
firmware's own speed, so `delta_t_ms` cannot apply), release and e-stop raise NotSupported.
Angles are Visarm's own, -90..90 (the visarm profile's servo degrees).
"""

from __future__ import annotations

import asyncio
from collections.abc import Sequence

from roboeye.control.driver import ArmState, Lifecycle, StreamDriver
from roboeye.control.errors import LinkLost, LinkTimeout, NotSupported, ProtocolError
from roboeye.control.transport import LinkFactory

N_VALUES = 6
SECONDS_PER_DEGREE = 0.049


def _is_debug(line: str) -> bool:
    return not line or line.startswith("RAW:") or line.startswith("COUNT=")


class VisarmDriver(StreamDriver):
    name = "visarm"

    def __init__(
        self,
        factory: LinkFactory,
        home_deg: Sequence[int] = (0, 0, 0, 0, 0, 65),
        reset_wait_s: float = 2.0,
        reply_timeout_s: float = 1.0,
    ) -> None:
        super().__init__(factory)
        self.home_deg = tuple(home_deg)
        self.reset_wait_s = reset_wait_s
        self.reply_timeout_s = reply_timeout_s
        self._angles: tuple[float, ...] | None = None
        self._lock = asyncio.Lock()

    async def connect(self) -> ArmState:
        reader = await self._open()
        await asyncio.sleep(self.reset_wait_s)  # the Uno reboots when the port opens
        await reader.drain(0.05)
        self.lifecycle = Lifecycle.ACTIVE
        return await self.status()

    async def _exchange(self, command: str, timeout_s: float, expect: tuple[str, ...]) -> str:
        """Send one line; return the first non-debug reply starting with one of `expect`."""
        if self._reader is None:
            raise LinkLost("visarm driver is not connected")
        async with self._lock:
            await self._reader.link.write(command.encode() + b"\n")
            loop = asyncio.get_running_loop()
            deadline = loop.time() + timeout_s
            while True:
                try:
                    line = await self._reader.read_line(deadline - loop.time())
                except TimeoutError:
                    raise LinkTimeout(
                        f"visarm: no reply to {command!r} within {timeout_s:g} s"
                    ) from None
                if _is_debug(line) or (line == "READY" and "READY" not in expect):
                    continue
                if line.startswith("ERR"):
                    raise ProtocolError(f"visarm refused {command!r}: {line}")
                if line.split()[0] in expect:
                    return line
                raise ProtocolError(f"visarm: unexpected reply {line!r} to {command!r}")

    def _state(self) -> ArmState:
        return ArmState("READY", self._angles)

    async def status(self) -> ArmState:
        line = await self._exchange("GET", self.reply_timeout_s, ("ANGLES",))
        try:
            angles = tuple(float(v) for v in line.split()[1:])
        except ValueError:
            angles = ()
        if len(angles) != N_VALUES:
            raise ProtocolError(f"visarm: malformed reply {line!r} to GET")
        self._angles = angles
        return self._state()

    async def _set(self, point: Sequence[int]) -> None:
        if len(point) != N_VALUES or not all(isinstance(v, int) for v in point):
            raise ValueError(f"visarm SET needs {N_VALUES} integer angles, got {point!r}")
        current = self._angles or (0.0,) * N_VALUES
        travel = sum(abs(t - c) for t, c in zip(point, current, strict=True)) + 180
        timeout = self.reply_timeout_s + travel * SECONDS_PER_DEGREE * 1.5
        await self._exchange("SET " + " ".join(map(str, point)), timeout, ("OK", "READY"))
        self._angles = tuple(float(max(-90, min(90, v))) for v in point)

    async def initialize(self) -> ArmState:
        return await self.status()  # no power stage to switch: it is ready once booted

    async def home(self) -> ArmState:
        await self._set(self.home_deg)
        return await self.status()

    async def execute_keypoints(
        self, points_servo_deg: Sequence[Sequence[int]], delta_t_ms: int
    ) -> ArmState:
        for point in points_servo_deg:
            await self._set(point)
        return await self.status()

    async def execute_pointwise(
        self, points_servo_deg: Sequence[Sequence[int]], delta_t_ms: int
    ) -> ArmState:
        return await self.execute_keypoints(points_servo_deg, delta_t_ms)

    async def release(self) -> ArmState:
        raise NotSupported("the Visarm firmware has no release command")

    async def estop(self) -> ArmState:
        raise NotSupported("the Visarm firmware has no e-stop (it replies only after a motion)")
