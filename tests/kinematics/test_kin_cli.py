"""`roboeye fk / ik / plan / demo` through roboeye.cli.main (and one real subprocess)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from roboeye.cli import main
from roboeye.kinematics.dh import DHChain, fk
from roboeye.profiles import load_robot_profile, servo_deg_to_joints


def _json(capsys: pytest.CaptureFixture[str], argv: list[str]) -> dict:
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_fk_json_shape_and_values(capsys) -> None:
    out = _json(capsys, ["fk", "--profile", "rx200", "--joints-deg", "0", "0", "0", "0", "0",
                         "--json"])
    assert out["position_mm"] == pytest.approx([408.575, 0.0, 304.57], abs=1e-6)
    assert np.array(out["rotation"]).shape == (3, 3)
    assert len(out["frames"]) == 6 and out["frames"][-1]["position_mm"] == out["position_mm"]
    assert out["joints_deg"] == [0.0] * 5 and out["servo_deg"] == [0.0] * 5


def test_fk_servo_input(capsys) -> None:
    out = _json(capsys, ["fk", "--profile", "braccio", "--servo", "--joints-deg",
                         "90", "90", "90", "90", "90", "--json"])
    assert out["position_mm"] == pytest.approx([0, 0, 516])
    assert out["joints_deg"] == [0.0] * 5


def test_ik_json_round_trips_through_fk(capsys) -> None:
    out = _json(capsys, ["ik", "--profile", "braccio", "--xyz-mm", "200", "50", "40",
                         "--roll-deg", "10", "--json"])
    assert set(out) >= {"joints_deg", "servo_deg", "method", "position_error_mm"}
    assert out["method"] == "3" and out["position_error_mm"] < 0.01
    p = load_robot_profile("braccio")
    tip = fk(DHChain.from_profile(p), servo_deg_to_joints(p, out["servo_deg"]))[:3, 3]
    assert tip * 1000 == pytest.approx([200, 50, 40], abs=1e-3)  # 4-decimal servo degrees


@pytest.mark.parametrize("method", ["1", "2", "visarm", "armlab", "numeric"])
def test_ik_methods_via_cli(capsys, method: str) -> None:
    out = _json(capsys, ["ik", "--profile", "rx200", "--xyz-mm", "250", "-40", "60",
                         "--pitch-deg", "-90", "--roll-deg", "0", "--method", method, "--json"])
    assert out["method"] == method and out["position_error_mm"] < 0.01


def test_plan_json(capsys) -> None:
    out = _json(capsys, ["plan", "--profile", "braccio", "--pick", "200", "50", "40",
                         "--place", "50", "-220", "40", "--object", "aruco-cube-40",
                         "--yaw-deg", "30", "--json"])
    assert [k["label"] for k in out["keypoints"]][:2] == ["current", "above object"]
    assert out["safety"]["ok"] is True
    path = np.array(out["path"]["servo_deg"])
    assert path.shape == (out["path"]["steps"] + 1, 6)
    assert np.abs(np.diff(path, axis=0)).max() <= 1
    assert out["delta_t_ms"] == 30


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["ik", "--profile", "braccio", "--xyz-mm", "900", "0", "50"], "out of reach"),
        (["ik", "--profile", "braccio", "--xyz-mm", "200", "0", "-50"], "below z min"),
        (["ik", "--profile", "nope", "--xyz-mm", "1", "2", "3"], "robot profile 'nope'"),
        (["fk", "--profile", "braccio", "--joints-deg", "1", "2"], "expected 5 values"),
        (["fk", "--profile", "braccio", "--joints-deg", "0", "100", "0", "0", "0"],
         "joint 2 (shoulder)"),
        (["fk", "--profile", "braccio", "--joints-deg", "0", "nan", "0", "0", "0"],
         "expected a finite number"),
        (["plan", "--profile", "braccio", "--pick", "200", "0", "40", "--object", "teapot"],
         "no such object"),
        (["plan", "--profile", "braccio", "--pick", "900", "0", "40"], "keypoint 'above object'"),
        (["ik", "--profile", "braccio", "--xyz-mm", "200", "0", "40", "--method", "9"],
         "invalid choice"),
    ],
)
def test_bad_input_one_line_exit_2(capsys, argv: list[str], message: str) -> None:
    with pytest.raises(SystemExit) as exit_info:
        raise SystemExit(main(argv))
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_demo_prints_a_safe_braccio_plan(capsys) -> None:
    assert main(["demo", "--plan-only"]) == 0
    out = capsys.readouterr().out
    assert "braccio: pick-and-place of aruco-cube-40" in out
    assert "safety: ok" in out and "target (open)" in out


def test_console_script_subprocess() -> None:
    run = subprocess.run([sys.executable, "-m", "roboeye.cli", "ik", "--profile", "visarm",
                          "--xyz-mm", "150", "0", "60", "--json"],
                         capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout.strip().splitlines()[-1])
    assert out["position_error_mm"] < 0.01
    assert math.isfinite(out["joints_deg"][0])
