"""Emulator of the Visarm firmware's ASCII protocol (FACTS.md, Visarm III-A), for its driver.

Newline-terminated lines at 115200: `SET a1 .. a6` (integers, clamped to -90..90; each servo
moved in turn at about 1 degree per 49 ms; the reply, `OK` or `READY` by version, comes
after the motion), `GET` -> `ANGLES a1 .. a6` (one decimal), `ERR BAD_FORMAT`,
`ERR UNKNOWN_CMD`. Boot prints `READY` after the reset delay; every received line is echoed
as a debug line `RAW: '...'`, and SET prints `COUNT=n` (the number of values parsed).
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass

from roboeye.sim.emulator_base import ScriptedEmulator


@dataclass(frozen=True)
class VisarmConfig:
    boot_s: float = 2.0  # the Uno's bootloader delay after a reset
    step_s: float = 0.049  # per degree, one servo at a time
    set_reply: str = "OK"  # "READY" in another version of the firmware
    start_deg: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 65.0)  # resting at home


class VisarmEmulator(ScriptedEmulator[str]):
    #: Called with the servo angles (gripper last) every time the firmware writes them.
    on_servo_write: Callable[[tuple[float, ...]], None] | None = None

    def __init__(self, send: Callable[[bytes], None], config: VisarmConfig | None = None):
        super().__init__(send)
        self.config = config or VisarmConfig()
        self.angles_deg = list(self.config.start_deg)
        self.set_commands: list[tuple[int, ...]] = []
        self._buffer = bytearray()
        self.reset()

    def reset(self) -> None:
        """Opening the port resets the Uno: input is lost, READY comes after the boot delay."""
        self._buffer.clear()
        super().reset()

    def _line(self, text: str) -> None:
        self._send(text.encode() + b"\r\n")

    def receive(self, data: bytes) -> None:
        self._buffer += data
        while b"\n" in self._buffer:
            raw, _, rest = bytes(self._buffer).partition(b"\n")
            self._buffer[:] = rest
            self._queue.put_nowait(raw.decode(errors="replace").strip())

    async def _run(self) -> None:
        await asyncio.sleep(self.config.boot_s)
        while not self._queue.empty():  # bytes sent while booting went to the bootloader
            self._queue.get_nowait()
        self._line("READY")
        while True:
            line = await self._queue.get()
            self._line(f"RAW: '{line}'")
            words = line.split()
            if not words:
                continue
            if words[0] == "GET" and len(words) == 1:
                self._line("ANGLES " + " ".join(f"{a:.1f}" for a in self.angles_deg))
            elif words[0] == "SET":
                await self._set(words[1:])
            else:
                self._line("ERR UNKNOWN_CMD")

    async def _set(self, words: list[str]) -> None:
        try:
            values = [int(w) for w in words]
        except ValueError:
            values = []
        self._line(f"COUNT={len(values)}")
        if len(values) != len(self.angles_deg):
            self._line("ERR BAD_FORMAT")
            return
        targets = [max(-90, min(90, v)) for v in values]
        self.set_commands.append(tuple(targets))
        for i, target in enumerate(targets):
            while round(self.angles_deg[i]) != target:
                self.angles_deg[i] += 1 if target > self.angles_deg[i] else -1
                if self.on_servo_write is not None:
                    self.on_servo_write(tuple(self.angles_deg))
                await asyncio.sleep(self.config.step_s)
        self._line(self.config.set_reply)
