"""The tracker imports nothing on its first frames that the daemon did not import at start:
the daemon tracks on its event loop, and a module imported there (scipy.stats, for the
chi-square gate, took a second on a loaded machine) stalled the loop while the arm made its
first move, long enough for the firmware's 1 s watchdog to stop it."""

from __future__ import annotations

import json
import subprocess
import sys

PROGRAM = r"""
import json, sys
import numpy as np
import roboeye.daemon.simrun, roboeye.daemon.supervisor  # what `roboeye run` imports
from roboeye.geometry import make_transform
from roboeye.tracking.manager import MarkerTracker
from roboeye.tracking.measurement import PoseMeasurement

before = set(sys.modules)
tracker = MarkerTracker()
rng = np.random.default_rng(1)
for k in range(60):  # long enough for the gates and the noise learning to run
    T = make_transform(np.eye(3), [0.2 + 0.001 * k, rng.normal(0, 0.001), 0.02])
    tracker.update(k / 30, [PoseMeasurement(4, T, np.eye(6) * 1e-6)])
print(json.dumps(sorted(set(sys.modules) - before)))
"""


def test_the_first_frames_import_no_module() -> None:
    done = subprocess.run([sys.executable, "-c", PROGRAM], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout.splitlines()[-1]) == []
