"""Writes the fuzz suite's counts (harness.STATS) to $ROBOEYE_FUZZ_REPORT at the end of a
run, for docs/ROBUSTNESS.md (run with `-n 0` so one process sees every case)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from .harness import STATS

#: Reported even when none happened: the rule says they stay at 0.
ZERO_EXPECTED = ("tracebacks", "hangs", "partial outputs", "written outside the outputs",
                 "invalid accepted")


def pytest_sessionfinish(session: pytest.Session) -> None:
    target = os.environ.get("ROBOEYE_FUZZ_REPORT")
    if target and STATS:
        worker = os.environ.get("PYTEST_XDIST_WORKER")
        path = Path(f"{target}.{worker}" if worker else target)
        counts = {key: 0 for key in ZERO_EXPECTED} | dict(STATS)
        path.write_text(json.dumps(dict(sorted(counts.items())), indent=1) + "\n")
