"""The API socket against malformed and hostile input: error replies, the daemon stays up and
keeps serving, and stops cleanly on SIGTERM (exit 0). Also READY=1 / WATCHDOG=1 to
$NOTIFY_SOCKET and the socket's mode."""

from __future__ import annotations

import asyncio
import json
import random
import socket as pysocket
import stat
from pathlib import Path

from .conftest import SMALL, daemon_env, start_daemon


async def _exchange(path: Path, payload: bytes, replies: int, timeout_s: float = 20.0
                    ) -> list[dict]:
    reader, writer = await asyncio.open_unix_connection(str(path), limit=16 << 20)
    try:
        writer.write(payload)
        await writer.drain()
        out = []
        for _ in range(replies):
            line = await asyncio.wait_for(reader.readline(), timeout_s)
            assert line, "the daemon closed the connection"
            out.append(json.loads(line))
        return out
    finally:
        writer.close()


def _errors(replies: list[dict]) -> list[str]:
    return [r["error"]["code"] for r in replies if not r["ok"]]


def test_hostile_requests_get_error_replies_and_the_daemon_keeps_serving(tmp_path) -> None:
    notify = tmp_path / "notify.sock"
    listener = pysocket.socket(pysocket.AF_UNIX, pysocket.SOCK_DGRAM)
    listener.bind(str(notify))
    listener.settimeout(60)
    env = daemon_env(NOTIFY_SOCKET=str(notify), WATCHDOG_USEC="1000000")
    daemon = start_daemon(tmp_path, *SMALL, env=env)
    try:
        assert stat.S_IMODE(daemon.socket.stat().st_mode) == 0o660
        messages = set()
        while not {"READY=1", "WATCHDOG=1"} <= messages:
            messages |= set(listener.recv(4096).decode().split("\n"))

        rng = random.Random(12)
        garbage = bytes(rng.randrange(256) for _ in range(5000)).replace(b"\n", b"") + b"\n"
        cases = [
            garbage,
            b"{not json}\n",
            b"[1, 2, 3]\n",
            b'{"id": 7}\n',
            b'{"id": 8, "op": "no_such_op"}\n',
            b"[" * 200000 + b"]" * 200000 + b"\n",
            b'{"id": 9, "op": "tasks_add", "tasks": [{"kind": "fly"}]}\n',
            b'{"id": 10, "op": "jog", "joint": 0, "step_deg": 1e308}\n',
            b'{"id": 11, "op": "task_cancel", "task_id": "x"}\n',
            b'{"id": 12, "op": "profile_update", "name": "cube-1", '
            b'"fields": {"offset_z_mm": NaN}}\n',
            b'\xff\xfe{"op": "status"}\n',
        ]
        replies = asyncio.run(_exchange(daemon.socket, b"".join(cases), len(cases)))
        assert len(_errors(replies)) == len(cases)
        by_id = {r["id"]: r for r in replies if r["id"] is not None}
        assert by_id[8]["error"]["code"] == "bad_request" and "no_such_op" in \
            by_id[8]["error"]["message"]
        assert "kind" in by_id[9]["error"]["message"]
        assert "step_deg" in by_id[10]["error"]["message"]

        # A line over 1 MiB: one error, the rest of it is skipped, the next line is served.
        huge = b'{"id": 1, "op": "status", "pad": "' + b"x" * (3 << 20) + b'"}\n'
        follow = b'{"id": 2, "op": "status"}\n'
        replies = asyncio.run(_exchange(daemon.socket, huge + follow, 2))
        assert replies[0]["ok"] is False and "longer than" in replies[0]["error"]["message"]
        assert replies[1]["id"] == 2 and replies[1]["ok"]

        # Random byte strings over fresh connections, some cut mid-line.
        for _ in range(20):
            blob = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 3000)))
            with pysocket.socket(pysocket.AF_UNIX, pysocket.SOCK_STREAM) as s:
                s.connect(str(daemon.socket))
                s.sendall(blob)
        status = daemon.request("status")
        assert status["ok"] and status["result"]["fsm"]["state"] != "UNKNOWN"
        assert daemon.proc.poll() is None
    finally:
        code = daemon.stop()
        listener.close()
    assert code == 0, daemon.log.read_text()[-2000:]
    assert any(e.get("event") == "stopped" for e in daemon.log_lines())
