"""Record what a real daemon answers the console, for the snapshot tests:
`python -m tests.tui.record_replies` starts `roboeye run --sim --fast` (tests/tui/live_daemon.py),
lets it finish a home and a pick and writes data/daemon_replies.json. Run it again when the API's
shapes change, then `pytest tests/tui --snapshot-update` and look at the new pictures."""

from __future__ import annotations

import asyncio
import json
import tempfile
from pathlib import Path

from roboeye.daemon.queue import FINAL
from tests.tui.live_daemon import LiveDaemon
from tests.tui.recorded_daemon import REPLIES

#: Requests that change nothing, recorded as they are answered.
READ_OPS = ("status", "objects", "tasks_list", "profiles")


async def record(daemon: LiveDaemon) -> dict[str, object]:
    await daemon.wait_ready()
    # A home, then a pick whose planned path the plan views draw.
    _, task_id = (await daemon.request("tasks_add", tasks=[
        {"kind": "home"}, {"kind": "pick_and_place", "marker_id": 2, "place": "box"}]))["ids"]
    while (await daemon.request("task_result", task_id=task_id))["state"] not in FINAL:
        await asyncio.sleep(0.5)
    replies: dict[str, object] = {op: await daemon.request(op) for op in READ_OPS}
    replies["frame"] = await daemon.request("frame", max_width=320)
    replies["jog"] = await daemon.request("jog", joint=0, step_deg=1.0)
    replies["tasks_add"] = {"ids": [task_id + 1]}
    replies["estop"] = await daemon.request("estop")
    return replies


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        daemon = LiveDaemon(Path(tmp))
        daemon.start()
        try:
            replies = asyncio.run(record(daemon))
        finally:
            daemon.stop()
    REPLIES.write_text(json.dumps(replies, indent=1) + "\n")
    print(f"wrote {REPLIES}")


if __name__ == "__main__":
    main()
