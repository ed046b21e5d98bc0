"""The Zenoh door's parts that need no network: the [zenoh] table (every refusal one line
naming its key), the session settings and access-control rules it stands for, the op a
queryable's key expression names, the lease bookkeeping, and the one-line refusal of
`--zenoh` without the extra installed."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from roboeye.daemon.api_requests import ApiError, parse_request
from roboeye.daemon.config import ConfigError
from roboeye.daemon.zenoh_config import (
    INSTALL_HINT,
    READ_OPS,
    load_zenoh_file,
    session_settings,
)
from roboeye.daemon.zenoh_lease import LeaseHold, Leases

from ..daemon.conftest import PROJECT_DIR, daemon_env


def _table(tmp_path: Path, body: str) -> Path:
    (tmp_path / "users.txt").write_text("ro:r1\nop:o1\nrelay:x\n")
    (tmp_path / "me.pw").write_text("secret\n")
    file = tmp_path / "zenoh.toml"
    file.write_text("[zenoh]\n" + body)
    return file


CELL = 'enabled = true\ncell = "lab-3"\nlisten = ["tcp/127.0.0.1:7447"]\n'


def test_a_cell_listens_and_connects_only_where_told_with_scouting_off(tmp_path) -> None:
    zc = load_zenoh_file(_table(tmp_path, CELL + 'connect = ["tcp/10.0.0.2:7447"]\n'))
    settings = session_settings(zc)
    assert settings["listen/endpoints"] == ["tcp/127.0.0.1:7447"]
    assert settings["connect/endpoints"] == ["tcp/10.0.0.2:7447"]
    assert settings["scouting/multicast/enabled"] is False
    assert settings["scouting/gossip/enabled"] is False
    assert "access_control" not in settings and not any("auth" in k for k in settings)


def test_readers_and_commanders_become_default_deny_acl_rules_of_this_cell(tmp_path) -> None:
    zc = load_zenoh_file(_table(tmp_path, CELL + 'user = "lab-3"\npassword_file = "me.pw"\n'
                                'users_file = "users.txt"\nreaders = ["ro"]\n'
                                'commanders = ["op"]\n'))
    settings = session_settings(zc)
    assert settings["transport/auth/usrpwd/password"] == "secret"
    assert settings["transport/auth/usrpwd/dictionary_file"] == str(tmp_path / "users.txt")
    acl = settings["access_control"]
    assert acl["enabled"] and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    policies = {p["subjects"][0]: set(p["rules"]) for p in acl["policies"]}
    subjects = {s["id"]: set(s.get("usernames") or s["cert_common_names"])
                for s in acl["subjects"]}
    assert all(p["subjects"] == [p["subjects"][0], p["subjects"][0] + "-tls"]
               for p in acl["policies"])  # a user name, or a TLS certificate's name
    # Every user of the users file may e-stop; only commanders reach the other requests.
    assert subjects["operators"] == {"ro", "op", "relay"}
    assert policies["operators"] == {"declare", "estop"}
    assert policies["readers"] == {"read", "fleet"} and subjects["readers"] == {"ro"}
    assert policies["commanders"] == {"read", "fleet", "command"}
    assert subjects["commanders"] == {"op"}
    assert rules["estop"]["key_exprs"] == ["roboeye/lab-3/api/estop"]
    assert {f"roboeye/lab-3/api/{op}" for op in READ_OPS} <= set(rules["read"]["key_exprs"])
    assert not any(k.startswith("roboeye/lab-3/api/") and k.rsplit("/", 1)[1] not in READ_OPS
                   for k in rules["read"]["key_exprs"])
    # Only the fleet view's questions name every cell; no request that commands does.
    assert all(k.startswith("roboeye/lab-3/") for r in rules.values() if r["id"] != "fleet"
               for k in r["key_exprs"])
    assert {k.rsplit("/", 1)[1] for k in rules["fleet"]["key_exprs"] if "/api/" in k} == \
        {"status"}


@pytest.mark.parametrize(("body", "key", "why"), [
    ("enabled = true\n", "zenoh.cell", "is missing"),
    (CELL.replace("lab-3", "lab/3"), "zenoh.cell", "'lab/3'"),
    (CELL.replace("lab-3", "camera"), "zenoh.cell", "remote cameras"),
    (CELL.replace("tcp/127.0.0.1:7447", "http://x"), "zenoh.listen", "endpoints"),
    (CELL + 'connect = "tcp/1.2.3.4:7447"\n', "zenoh.connect", "a list of"),
    (CELL + 'readers = ["ro"]\n', "zenoh.users_file", "is missing"),
    (CELL + 'tls_cert = "me.pw"\n', "zenoh.tls_root_ca", "is missing"),
    (CELL + 'user = "me"\n', "zenoh.password_file", "is missing"),
    (CELL + "lease_s = 2\n", "zenoh.lease_s", "0.05..0.5"),
    (CELL + "scouting = 1\n", "zenoh.scouting", "true or false"),
    (CELL + "multicast = true\n", "zenoh.multicast", "unknown"),
])
def test_a_bad_zenoh_key_is_refused_in_one_line_naming_it(tmp_path, body, key, why) -> None:
    with pytest.raises(ConfigError) as error:
        load_zenoh_file(_table(tmp_path, body))
    message = str(error.value)
    assert f"key '{key}'" in message and why in message and "\n" not in message, message


def test_the_queryables_op_is_the_request_op() -> None:
    assert parse_request(b"", "status") == {"op": "status"}
    assert parse_request(b'{"id": 7}', "tasks_list") == {"id": 7, "op": "tasks_list"}
    with pytest.raises(ApiError) as error:
        parse_request(b'{"id": 7, "op": "jog"}', "status")
    assert error.value.rid == 7 and "not the op of the key expression" in str(error.value)
    with pytest.raises(ApiError, match="nested deeper"):  # the socket's own checks
        parse_request(b"[" * 40 + b"]" * 40, "status")


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@given(st.lists(st.floats(0, 1.0), min_size=1, max_size=20), st.floats(0, 1.0))
def test_a_lease_is_live_exactly_within_lease_s_of_its_last_heartbeat(gaps, wait) -> None:
    assume(abs(wait - 0.3) > 1e-9)  # the sum's rounding decides at the boundary itself
    clock = Clock()
    leases = Leases(0.3, clock)
    for gap in gaps:
        clock.t += gap
        leases.beat("laptop-1")
    clock.t += wait
    assert leases.live("laptop-1") == (wait <= 0.3)
    assert not leases.live("someone-else")


def test_a_motion_holds_its_lease_and_lapses_once_when_it_goes_silent() -> None:
    clock = Clock()
    leases = Leases(0.3, clock)
    hold = LeaseHold(leases)
    with pytest.raises(ApiError) as error:
        hold.check("jog", {"joint": 0, "step_deg": 5})
    assert error.value.code == "lease_required"
    with pytest.raises(ApiError, match="no heartbeat"):
        hold.check("jog", {"lease": "laptop-1"})
    hold.check("status", {})  # reading needs no lease
    leases.beat("laptop-1")
    hold.check("jog", {"lease": "laptop-1"})
    clock.t += 0.25
    assert leases.lapsed() == []
    clock.t += 0.1
    assert leases.lapsed() == [hold]
    assert leases.lapsed() == []  # stopped once
    other = LeaseHold(leases)
    leases.beat("laptop-1")
    other.check("home", {"lease": "laptop-1"})
    other.release()  # answered: its lease may go silent now
    clock.t += 1.0
    assert leases.lapsed() == []


@pytest.mark.parametrize("argv", [["status", "--cell", "a"], ["tui"]],
                         ids=" ".join)
def test_zenoh_without_the_extra_is_one_line_and_exit_2(argv: list[str]) -> None:
    argv = [argv[0], "--zenoh", "tcp/127.0.0.1:7447", *argv[1:]]
    code = ("import sys; sys.modules['zenoh'] = None; from roboeye.cli import main; "
            f"sys.exit(main({argv!r}))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=PROJECT_DIR, env=daemon_env(), timeout=60)
    assert done.returncode == 2, done
    assert done.stderr.strip().splitlines() == [f"roboeye {argv[0]}: --zenoh {INSTALL_HINT}"]
