"""The systemd unit, its udev rule and its sysusers file, checked by systemd's own tools.

`systemd-analyze verify` exits 0 on unknown keys and typos (it only prints them), so any
output fails; ExecStart must name an existing binary, so a temporary copy points it at this
virtualenv's `roboeye`."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

SYSTEMD_DIR = Path(__file__).parents[2] / "systemd"
UNIT = SYSTEMD_DIR / "roboeye.service"
INSTALLED_EXEC = "/opt/roboeye/venv/bin/roboeye"
#: The issue's bound on `systemd-analyze security`'s exposure level (0 best, 10 worst).
MAX_EXPOSURE = 2.5

pytestmark = pytest.mark.skipif(
    shutil.which("systemd-analyze") is None,
    reason="systemd-analyze not installed (Debian package systemd)",
)


def _unit_copy(tmp_path: Path, text: str | None = None) -> Path:
    """The unit with ExecStart on this virtualenv's roboeye (the installed path does not
    exist here)."""
    roboeye = Path(sys.executable).parent / "roboeye"
    assert roboeye.exists(), f"{roboeye}: the test virtualenv has no roboeye script"
    body = UNIT.read_text() if text is None else text
    assert INSTALLED_EXEC in body
    copy = tmp_path / "roboeye.service"
    copy.write_text(body.replace(INSTALLED_EXEC, str(roboeye)))
    return copy


def _verify(unit: Path) -> tuple[int, str]:
    run = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True,
                         text=True, cwd=unit.parent, timeout=60)
    return run.returncode, (run.stdout + run.stderr).strip()


def _directives(text: str) -> dict[str, list[str]]:
    values: dict[str, list[str]] = {}
    for line in text.splitlines():
        if "=" in line and not line.lstrip().startswith(("#", "[")):
            key, _, value = line.partition("=")
            values.setdefault(key.strip(), []).append(value.strip())
    return values


def test_verify_prints_nothing(tmp_path: Path) -> None:
    rc, output = _verify(_unit_copy(tmp_path))
    assert (rc, output) == (0, "")


def test_verify_output_catches_a_typo_that_exits_zero(tmp_path: Path) -> None:
    """The reason the check reads the output: a misspelt key still exits 0."""
    typo = UNIT.read_text().replace("NoNewPrivileges=yes", "NoNewPrivilege=yes")
    rc, output = _verify(_unit_copy(tmp_path, typo))
    assert rc == 0
    assert "Unknown key 'NoNewPrivilege'" in output


def test_verify_rejects_the_missing_installed_binary(tmp_path: Path) -> None:
    copy = tmp_path / "roboeye.service"
    copy.write_text(UNIT.read_text().replace(INSTALLED_EXEC, str(tmp_path / "no-roboeye")))
    rc, output = _verify(copy)
    assert rc != 0 and "no-roboeye" in output


def test_security_exposure_is_at_most_2_5(tmp_path: Path) -> None:
    unit = _unit_copy(tmp_path)
    run = subprocess.run(["systemd-analyze", "security", "--offline=yes", str(unit)],
                         capture_output=True, text=True, cwd=tmp_path, timeout=60)
    match = re.search(r"Overall exposure level for \S+: (\d+\.\d)", run.stdout)
    assert match, run.stdout + run.stderr
    exposure = float(match.group(1))
    print(f"systemd-analyze security --offline=yes: {exposure}")
    assert exposure <= MAX_EXPOSURE
    # The recorded score is the one measured.
    assert f"**{exposure} " in (SYSTEMD_DIR / "README.md").read_text()
    # --threshold (x10) agrees: passing at the bound, failing just under the score.
    threshold = ["systemd-analyze", "security", "--offline=yes", str(unit)]
    assert subprocess.run([*threshold, f"--threshold={round(MAX_EXPOSURE * 10)}"],
                          capture_output=True, cwd=tmp_path, timeout=60).returncode == 0
    if exposure > 0:
        assert subprocess.run([*threshold, f"--threshold={round(exposure * 10) - 1}"],
                              capture_output=True, cwd=tmp_path, timeout=60).returncode != 0


def test_unit_has_what_the_daemon_needs() -> None:
    d = _directives(UNIT.read_text())
    assert d["Type"] == ["notify"] and d["Restart"] == ["on-failure"]
    assert d["ExecStart"] == [f"{INSTALLED_EXEC} run --config /etc/roboeye/config.toml"]
    assert float(d["WatchdogSec"][0].rstrip("s")) > 0
    for key in ("StateDirectory", "RuntimeDirectory", "ConfigurationDirectory"):
        assert d[key] == ["roboeye"]
    assert d["DevicePolicy"] == ["closed"]
    assert set(d["SupplementaryGroups"][0].split()) == {"dialout", "video"}
    allowed = {v.split()[0] for v in d["DeviceAllow"]}
    assert {"char-ttyACM", "char-video4linux"} <= allowed
    assert d["RestrictAddressFamilies"] == ["AF_UNIX"] and d["PrivateNetwork"] == ["yes"]
    assert d["ProtectSystem"] == ["strict"] and d["NoNewPrivileges"] == ["yes"]


@pytest.mark.skipif(shutil.which("systemd-sysusers") is None,
                    reason="systemd-sysusers not installed")
def test_sysusers_creates_the_units_user(tmp_path: Path) -> None:
    (tmp_path / "etc").mkdir()
    for name in ("passwd", "group", "shadow", "gshadow"):
        (tmp_path / "etc" / name).touch()
    run = subprocess.run(["systemd-sysusers", f"--root={tmp_path}",
                          str(SYSTEMD_DIR / "roboeye.sysusers")],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    user = _directives(UNIT.read_text())["User"][0]
    passwd = dict(line.split(":", 1) for line in (tmp_path / "etc/passwd").read_text().splitlines())
    assert user in passwd and passwd[user].endswith(":/var/lib/roboeye:/usr/sbin/nologin")
    assert f"{user}:" in (tmp_path / "etc/group").read_text()


#: udev rule grammar (udev(7)): KEY or KEY{attr}, an operator, a double-quoted value.
_UDEV_PAIR = re.compile(r'\s*([A-Z_]+)(\{[^}]+\})?\s*(==|!=|\+=|-=|:=|=)\s*"([^"]*)"\s*(,|$)')
_MATCH_KEYS = {"SUBSYSTEM", "KERNEL", "ATTR", "ATTRS", "ENV", "ACTION", "SUBSYSTEMS"}
_ASSIGN_KEYS = {"SYMLINK", "GROUP", "MODE", "TAG", "RUN", "ENV", "OWNER"}


def _udev_rules(text: str) -> list[list[tuple[str, str | None, str, str]]]:
    rules = []
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        pairs, pos = [], 0
        while pos < len(line):
            match = _UDEV_PAIR.match(line, pos)
            assert match, f"99-roboeye.rules:{number}: cannot parse at {line[pos:]!r}"
            key, attr, op, value, _ = match.groups()
            is_match = op in ("==", "!=")
            assert key in (_MATCH_KEYS if is_match else _ASSIGN_KEYS), (
                f"99-roboeye.rules:{number}: {key}{op} is not a udev key for that operator")
            pairs.append((key, attr, op, value))
            pos = match.end()
        rules.append(pairs)
    return rules


def test_udev_rule_names_the_arm_and_the_camera_for_the_units_groups() -> None:
    rules = _udev_rules((SYSTEMD_DIR / "99-roboeye.rules").read_text())
    groups = set(_directives(UNIT.read_text())["SupplementaryGroups"][0].split())
    names = {}
    for pairs in rules:
        fields = {(k, op): v for k, _, op, v in pairs}
        names.setdefault(fields[("SYMLINK", "+=")], set()).add(fields[("SUBSYSTEM", "==")])
        assert fields[("GROUP", "=")] in groups
        assert fields[("TAG", "+=")] == "systemd"  # the unit's After= needs device units
    assert names == {"roboeye-arm": {"tty"}, "roboeye-camera": {"video4linux"}}
    unit = UNIT.read_text()
    assert r"dev-roboeye\x2darm.device" in unit and r"dev-roboeye\x2dcamera.device" in unit
