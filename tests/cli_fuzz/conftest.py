"""Writes the fuzz suite's counts (harness.STATS) to $ROBOEYE_FUZZ_REPORT at the end of a
run, for docs/ROBUSTNESS.md (run with `-n 0` so one process sees every case)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from .harness import STATS


def pytest_sessionfinish(session: pytest.Session) -> None:
    target = os.environ.get("ROBOEYE_FUZZ_REPORT")
    if target and STATS:
        worker = os.environ.get("PYTEST_XDIST_WORKER")
        path = Path(f"{target}.{worker}" if worker else target)
        path.write_text(json.dumps(dict(sorted(STATS.items())), indent=1) + "\n")
