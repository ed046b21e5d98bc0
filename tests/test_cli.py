"""The `roboeye` dispatcher: usage errors, and a reader that goes away early."""

from __future__ import annotations

import subprocess
import sys

from roboeye.cli import main
from tests.conftest import DATA_DIR


def test_unknown_command_is_a_one_line_usage_error(capsys) -> None:
    try:
        main(["no-such-command"])
    except SystemExit as exit_:
        assert exit_.code == 2
    err = capsys.readouterr().err
    assert err.startswith("roboeye: error:") and err.count("\n") == 1


def test_output_into_a_closed_pipe_ends_quietly() -> None:
    images = sorted(str(p) for p in (DATA_DIR / "rendered-sample").glob("*.jpg"))
    detect = subprocess.Popen(
        [sys.executable, "-m", "roboeye.cli", "detect", *images, "--dictionary", "DICT_4X4_50",
         "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert detect.stdout is not None
    detect.stdout.readline()
    detect.stdout.close()  # as `| head -1` does
    _, stderr = detect.communicate(timeout=120)
    assert b"Traceback" not in stderr and detect.returncode == 1
