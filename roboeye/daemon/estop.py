"""The daemon's e-stop latch (ISO 13850): once stopped, the arm stays stopped until an operator
resumes, and resuming never moves it.

The latch is the daemon's, not the firmware's: every driver (ours, RoboEye's original,
Visarm's) gets the same refusal of every motion while it is set, including the drivers whose
firmware has no e-stop command. It is written to the state directory before the stop is
acknowledged, so a daemon killed while e-stopped comes back e-stopped.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from roboeye.daemon.events import EventBus
from roboeye.daemon.service import log
from roboeye.fileio import atomic_write_text

LATCH_FILE = "estop.json"


class EStopped(Exception):
    """A motion (or a task start) refused because the e-stop is latched.

    Not an ArmError: nothing that recovers from link faults may catch it and try again."""

    def __init__(self, what: str, source: str | None) -> None:
        super().__init__(f"{what}: e-stopped (by {source or 'an operator'}): resume first "
                         "(`roboeye resume`, or the console's resume key)")


@dataclass
class EStopLatch:
    """Set by an `estop` request from any client, cleared only by a `resume` request."""

    path: Path
    bus: EventBus
    latched: bool = False
    since_s: float | None = None  # Unix time of the stop: it outlives the daemon's clock
    source: str | None = None

    @classmethod
    def load(cls, state_dir: Path, bus: EventBus) -> EStopLatch:
        """The latch as the last daemon left it; a damaged file counts as latched (the safe
        reading: an operator resumes once more)."""
        latch = cls(state_dir / LATCH_FILE, bus)
        if not latch.path.exists():
            return latch
        try:
            saved = json.loads(latch.path.read_text(encoding="utf-8"))
            latch.latched = saved["latched"] is True
            latch.since_s = float(saved["since_s"]) if latch.latched else None
            latch.source = str(saved["source"]) if latch.latched else None
        except (OSError, ValueError, KeyError, TypeError) as error:
            latch.latched, latch.since_s = True, time.time()
            latch.source = f"unreadable {latch.path.name} ({type(error).__name__})"
        if latch.latched:
            log.warning("e-stop latched by the last run: resume to move the arm",
                        source=latch.source, since_s=latch.since_s)
        return latch

    def to_json(self) -> dict[str, Any]:
        return {"latched": self.latched, "since_s": self.since_s, "source": self.source}

    def latch(self, source: str) -> None:
        if not self.latched:
            self.latched, self.since_s, self.source = True, round(time.time(), 3), source
            self._save()
        log.warning("e-stop latched", source=self.source)
        self.bus.publish("estop", self.to_json())

    def resume(self, source: str) -> bool:
        """Clear the latch (it moves nothing); False if it was not set."""
        if not self.latched:
            return False
        self.latched, self.since_s, self.source = False, None, None
        self._save()
        log.warning("e-stop reset: the arm may move again", by=source)
        self.bus.publish("estop", {**self.to_json(), "resumed_by": source})
        return True

    def require_clear(self, what: str) -> None:
        if self.latched:
            raise EStopped(what, self.source)

    def _save(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.path, json.dumps(self.to_json()) + "\n")
