"""A real daemon process on the simulated world (`roboeye run --sim --fast`), for the console's
tests: started, stopped (SIGTERM, or SIGKILL) and restarted on the same socket."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from roboeye.daemon.client import ApiClient

#: A smaller camera than the default 1080p keeps the simulated world quick on two cores.
SIM_ARGS = ("--fast", "--seed", "3", "--resolution", "960x540")
START_TIMEOUT_S = 120.0


class LiveDaemon:
    def __init__(self, tmp_path: Path) -> None:
        self.socket_path = tmp_path / "api.sock"
        self.state_dir = tmp_path / "state"
        self.log_path = tmp_path / "daemon.log"
        self.process: subprocess.Popen[bytes] | None = None

    def start(self) -> None:
        with self.log_path.open("ab") as log:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "roboeye.cli", "run", "--sim", *SIM_ARGS,
                 "--socket", str(self.socket_path), "--state-dir", str(self.state_dir)],
                stdout=log, stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        deadline = time.monotonic() + START_TIMEOUT_S
        while not self.socket_path.exists():
            if self.process.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the daemon did not start:\n{self.log_path.read_text()}")
            time.sleep(0.1)

    def stop(self, sig: int = signal.SIGTERM) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(sig)
            try:
                self.process.wait(60)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(10)
        self.process = None

    async def request(self, op: str, **fields: object) -> object:
        async with ApiClient(self.socket_path) as client:
            return await client.request(op, **fields)

    async def wait_ready(self, timeout_s: float = START_TIMEOUT_S) -> dict:
        """The status once the arm link is up and the camera has produced tracks."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            status = await self.request("status")
            objects = (await self.request("objects"))["objects"]
            if status.get("ready") and status["link"].get("connected") and objects:
                return status
            await asyncio.sleep(0.3)
        raise TimeoutError(f"the daemon was not ready:\n{self.log_path.read_text()[-3000:]}")
