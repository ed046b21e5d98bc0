"""A socket that answers the console with replies recorded from a real daemon
(`data/daemon_replies.json`, made by `record_replies.py` against `roboeye run --sim --fast`),
so the snapshot tests see the same screen every run. Behaviour is tested against the real
daemon (test_console_live.py); this only freezes what the screens are fed."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from typing import Any

REPLIES = Path(__file__).parent / "data" / "daemon_replies.json"


class RecordedDaemon:
    def __init__(self, socket_path: Path, replies: dict[str, Any] | None = None) -> None:
        self.socket_path = socket_path
        self.replies = replies if replies is not None else json.loads(REPLIES.read_text())
        self.requests: list[dict[str, Any]] = []
        #: op -> (code, message): answered with that error reply instead (a refusal).
        self.errors: dict[str, tuple[str, str]] = {}
        self._server: asyncio.AbstractServer | None = None

    async def __aenter__(self) -> RecordedDaemon:
        self._server = await asyncio.start_unix_server(self._serve, str(self.socket_path))
        return self

    async def __aexit__(self, *exc: object) -> None:
        assert self._server is not None
        self._server.close()
        await self._server.wait_closed()

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        while line := await reader.readline():
            request = json.loads(line)
            self.requests.append(request)
            op = request.get("op")
            if op in self.errors:
                code, message = self.errors[op]
                reply = {"id": request.get("id"), "ok": False,
                         "error": {"code": code, "message": message}}
            elif op in self.replies:
                reply = {"id": request.get("id"), "ok": True, "result": self.replies[op]}
            else:
                reply = {"id": request.get("id"), "ok": False,
                         "error": {"code": "not_found", "message": f"op {op!r} not recorded"}}
            writer.write((json.dumps(reply) + "\n").encode())
            await writer.drain()
        writer.close()
