"""Two presses for what moves the arm or resets a safety state: the first asks, the second
within `window_s` acts (a deliberate act, not a stray key)."""

from __future__ import annotations

import time
from dataclasses import dataclass


@dataclass
class TwoPress:
    window_s: float = 3.0
    _asked_s: float | None = None

    def confirmed(self) -> bool:
        """False on a first press (the caller asks again), True on the second in time."""
        now = time.monotonic()
        if self._asked_s is None or now - self._asked_s > self.window_s:
            self._asked_s = now
            return False
        self._asked_s = None
        return True
