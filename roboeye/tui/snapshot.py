"""What the console last heard from the daemon, and the small formatting helpers the panes share."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass
class DaemonSnapshot:
    """One poll's replies (docs/API.md shapes); empty until the daemon has answered once."""

    status: dict[str, Any] = field(default_factory=dict)
    objects: list[dict[str, Any]] = field(default_factory=list)
    tasks: list[dict[str, Any]] = field(default_factory=list)
    profiles: dict[str, dict[str, Any]] = field(default_factory=dict)

    def section(self, name: str) -> dict[str, Any]:
        value = self.status.get(name)
        return value if isinstance(value, dict) else {}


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
