"""What the console last heard from the daemon, and the small formatting helpers the panes share."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any


@dataclass
class DaemonSnapshot:
    """One poll's replies (docs/API.md shapes); empty until the daemon has answered once."""

    status: dict[str, Any] = field(default_factory=dict)
    objects: list[dict[str, Any]] = field(default_factory=list)
    tasks: list[dict[str, Any]] = field(default_factory=list)
    profiles: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: Unix time the daemon stopped answering; None while it answers. What the panes show
    #: then is the last they heard, marked as such.
    stale_since: float | None = None

    def section(self, name: str) -> dict[str, Any]:
        value = self.status.get(name)
        return value if isinstance(value, dict) else {}

    def seen_ago_s(self, item: dict[str, Any]) -> float | None:
        """Seconds since the object was last detected, on the daemon's clock (`seen_t_s`
        against the status' `t_s`); None if the daemon did not say."""
        now, seen = self.status.get("t_s"), item.get("seen_t_s")
        if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in (now, seen)):
            return None
        return max(0.0, float(now) - float(seen))  # type: ignore[arg-type]

    def stale_note(self) -> str:
        """'' while the daemon answers; else what a stale value is, for a pane's first line."""
        if self.stale_since is None:
            return ""
        return f"STALE: last known at {clock(self.stale_since)}, the daemon is unreachable"


def clock(unix_s: float) -> str:
    return time.strftime("%H:%M:%S", time.localtime(unix_s))


def shown(value: Any) -> str:
    """A value for the screen: '-' for none, never Python's 'None'."""
    return "-" if value is None else str(value)


def number(value: Any, digits: int = 1, unit: str = "") -> str:
    """A number for a table cell; '-' when the daemon did not say."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return "-"
    text = f"{value:.{digits}f}"
    if text.startswith("-") and float(text) == 0:
        text = text[1:]  # no "-0" for a value that rounds to zero
    return text + unit


def vector(values: Any, digits: int = 1) -> str:
    if not isinstance(values, list | tuple) or not values:
        return "-"
    return " ".join(number(v, digits) for v in values)
