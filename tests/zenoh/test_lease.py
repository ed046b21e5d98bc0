"""A jog over Zenoh holds a lease: when its client goes silent (here: SIGSTOP, the TCP
connection still open, as with a laptop lid closed or a cable cut), the cell stops the arm
within 0.5 s; a jog without a live lease is refused. The cell is the real one with its real
Zenoh session and the real server request handling; only the arm is a stand-in whose jog
runs until it is stopped, and the client is a real process."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from roboeye.control.driver import ArmState
from roboeye.daemon.arm import ArmOwnership
from roboeye.daemon.estop import EStopLatch
from roboeye.daemon.events import EventBus
from roboeye.daemon.server import ApiServer
from roboeye.daemon.zenoh_config import ZenohConfig

from ..daemon.conftest import PROJECT_DIR, daemon_env
from .ports import free_endpoint

zenoh = pytest.importorskip("zenoh")


class EndlessJogArm:
    """A jog that moves until stop_if_moving() (the firmware's e-stop) ends it."""

    def __init__(self) -> None:
        self.ownership = ArmOwnership()
        self.moving = False
        self.started = asyncio.Event()
        self.stopped_at: float | None = None
        self._stop = asyncio.Event()

    async def ensure_ready(self) -> None:
        return None

    async def jog(self, joint: Any, step_deg: float) -> ArmState:
        self.moving = True
        self.started.set()
        await self._stop.wait()
        self.moving = False
        return ArmState("ERROR_STATE", (90.0,) * 6)

    async def stop_if_moving(self) -> None:
        if self.moving:
            self.stopped_at = time.monotonic()
            self._stop.set()

    def live_servo_deg(self) -> None:
        return None


class StatusServer(ApiServer):
    """The real request handling; a status without the daemon's pipeline behind it."""

    async def op_status(self, request: dict[str, Any]) -> dict[str, Any]:
        return {"fsm": {"state": "NOP"}, "ready": True, "estop": self.d.latch.to_json(),
                "task": None, "link": {"connected": True}}


CLIENT = """
import asyncio, sys
from roboeye.daemon.zenoh_client import ZenohApiClient
async def main():
    async with ZenohApiClient([sys.argv[1]], "bench") as client:
        print("connected", flush=True)
        print(await client.request("jog", joint=0, step_deg=40), flush=True)
asyncio.run(main())
"""


def _stand_in_daemon(tmp_path: Path, endpoint: str) -> SimpleNamespace:
    """What a cell needs of its daemon: the event bus, the endless-jog arm, the latch, the
    zenoh config listening on `endpoint` and the real request handling."""
    bus = EventBus()
    daemon = SimpleNamespace(bus=bus, arm=EndlessJogArm(),
                             latch=EStopLatch.load(Path(tmp_path), bus),
                             config=SimpleNamespace(zenoh=ZenohConfig(
                                 enabled=True, cell="bench", listen=(endpoint,))))
    daemon.server = StatusServer(daemon, tmp_path / "unused.sock")
    return daemon


async def test_a_silent_jogging_client_stops_the_arm_within_half_a_second(tmp_path) -> None:
    from roboeye.daemon.zenoh_cell import ZenohCell

    endpoint = free_endpoint()
    daemon = _stand_in_daemon(tmp_path, endpoint)
    bus = daemon.bus
    faults = bus.subscribe(["fault"])
    cell = ZenohCell(daemon)
    await cell.start()
    client = subprocess.Popen([sys.executable, "-c", CLIENT, endpoint], cwd=PROJECT_DIR,
                              env=daemon_env(), stdout=subprocess.PIPE, text=True)
    try:
        # Without a lease a jog is refused at once (the request's own JSON error).
        reply = await asyncio.to_thread(_get, endpoint, "jog", b'{"joint": 0, "step_deg": 5}')
        assert reply["error"]["code"] == "lease_required", reply
        await _until_jogging(daemon.arm, client)
        await asyncio.sleep(1.0)  # the lease is kept alive while the client runs
        assert daemon.arm.stopped_at is None
        os.kill(client.pid, signal.SIGSTOP)
        silent_at = time.monotonic()
        while daemon.arm.stopped_at is None and time.monotonic() - silent_at < 5:
            await asyncio.sleep(0.01)
        assert daemon.arm.stopped_at is not None, "the arm was not stopped"
        assert daemon.arm.stopped_at - silent_at <= 0.5
        fault = await asyncio.wait_for(faults.queue.get(), 5)
        assert fault["data"]["fault"] == "lease_expired"
    finally:
        client.kill()
        client.wait()
        await cell.close()


async def _until_jogging(arm: EndlessJogArm, client: subprocess.Popen, timeout_s: float = 60
                         ) -> None:
    """The client's jog reached the arm; a client that ended first fails with its output."""
    deadline = time.monotonic() + timeout_s
    while not arm.started.is_set():
        if client.poll() is not None:
            pytest.fail(f"the client ended (exit {client.returncode}) before its jog ran: "
                        f"{client.stdout.read() if client.stdout else ''}")
        assert time.monotonic() < deadline, "the jog did not reach the arm"
        await asyncio.sleep(0.05)


async def test_a_jog_sent_before_its_lease_s_first_heartbeat_arrives_still_runs(tmp_path):
    """The lease's first heartbeat and the jog travel apart, and the cell may see the jog
    first (on a loaded machine): the client asks again while its lease is new, and the jog
    runs (it was refused, "lease_required", and the client gave up)."""
    from roboeye.daemon.zenoh_cell import ZenohCell
    from roboeye.daemon.zenoh_client import ZenohApiClient

    endpoint = free_endpoint()
    daemon = _stand_in_daemon(tmp_path, endpoint)
    cell = ZenohCell(daemon)
    await cell.start()
    client = await ZenohApiClient([endpoint], "bench").connect()
    declare = client.session.declare_publisher

    def late_first_beat(key: str) -> Any:  # the first heartbeat lost on its way
        publisher = declare(key)
        return SimpleNamespace(put=lambda payload, _sent=[]: (
            publisher.put(payload) if _sent else _sent.append(None)))

    client.session = SimpleNamespace(declare_publisher=late_first_beat,
                                     get=client.session.get, close=client.session.close)
    jog = asyncio.ensure_future(client.request("jog", joint=0, step_deg=40))
    try:
        await asyncio.wait_for(daemon.arm.started.wait(), 20)
    finally:
        await daemon.arm.stop_if_moving()
        await asyncio.wait_for(jog, 20)
        await client.close()
        await cell.close()


def _get(endpoint: str, op: str, payload: bytes) -> dict[str, Any]:
    import json

    from roboeye.daemon.zenoh_client import client_session

    session = client_session([endpoint])
    try:
        for answer in session.get(f"roboeye/bench/api/{op}", payload=payload, timeout=10):
            return json.loads((answer.ok or answer.err).payload.to_bytes())
    finally:
        session.close()
    raise AssertionError("no reply")
