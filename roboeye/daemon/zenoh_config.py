"""The `[zenoh]` table of the daemon's config (docs/CONFIG.md, docs/ZENOH.md), and the Zenoh
session configuration it stands for.

Off by default. When on, the session listens and connects only on the endpoints listed,
with Zenoh's multicast and gossip scouting off unless `scouting = true`; user/password
(`users_file`, Zenoh's usrpwd dictionary) and TLS with client certificates (`tls_*`) are
Zenoh's own authentication, and `readers` / `commanders` become Zenoh access-control rules
for this cell's key expressions: default deny, readers may read, commanders may read and
command, and every authenticated user may e-stop.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from roboeye.errors import UserError

if TYPE_CHECKING:
    from roboeye.daemon.config import _Section

MODES = ("peer", "router", "client")
#: A cell's name: one chunk of a key expression (no /, *, $, ?, #).
CELL_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")
#: A Zenoh endpoint: protocol/address (tcp/127.0.0.1:7447, tls/pi.local:7447, ...).
ENDPOINT = re.compile(r"(tcp|tls|udp|quic|ws|unixsock-stream)/[^\s#]{1,200}")
#: Requests that only read: every other request of docs/API.md commands the cell.
READ_OPS = ("status", "objects", "frame", "profiles", "tasks_list", "task_result", "sim_truth")
#: Requests that move the arm at once: over Zenoh they hold a lease (zenoh_lease.py).
MOTION_OPS = ("home", "release", "jog")
#: What a fleet view (roboeye.daemon.fleet) asks of every cell at once.
FLEET_KEYS = ["roboeye/*/alive", "roboeye/*/status", "roboeye/*/events/*",
              "roboeye/*/api/status"]
INSTALL_HINT = "needs the Zenoh extra: pip install 'roboeye[zenoh]' (PyPI eclipse-zenoh)"
KEYS = {"enabled", "cell", "mode", "listen", "connect", "scouting", "user", "password_file",
        "users_file", "tls_root_ca", "tls_cert", "tls_key", "readers", "commanders",
        "status_period_s", "lease_s", "liveliness_timeout_s"}


def cell_key(cell: str, *chunks: str) -> str:
    """A key expression of the cell: roboeye/<cell>/<chunks...>."""
    return "/".join(("roboeye", cell, *chunks))


@dataclass(frozen=True)
class ZenohConfig:
    enabled: bool = False
    cell: str | None = None  # required when enabled
    mode: str = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    scouting: bool = False  # multicast and gossip scouting
    user: str | None = None  # this session's own user name (usrpwd)
    password_file: Path | None = None  # its password, the file's first line
    users_file: Path | None = None  # the user:password lines this cell accepts
    tls_root_ca: Path | None = None
    tls_cert: Path | None = None
    tls_key: Path | None = None
    readers: tuple[str, ...] = ()  # user names that may read this cell
    commanders: tuple[str, ...] = ()  # user names that may command it (and read)
    status_period_s: float = 1.0
    lease_s: float = 0.25  # a motion's controlling client silent this long: the arm stops
    liveliness_timeout_s: float = 10.0  # Zenoh's transport lease: a silent peer is gone


def parse_zenoh(section: _Section) -> ZenohConfig:
    """The [zenoh] table, each key checked (its error names `zenoh.key` and the value)."""
    from roboeye.daemon.config import ConfigError

    section.unknown(KEYS)
    enabled = section.get("enabled", bool, "true or false", False)
    cell = section.text("cell", "a cell name: 1-64 letters, digits, _ or -", None,
                        pattern=CELL_NAME)
    if enabled and cell is None:
        raise ConfigError(f"{section.where('cell')} is missing (a cell name, needed when "
                          "zenoh.enabled = true)")
    if cell == "camera":
        raise section.fail("cell", "another name (roboeye/camera/ holds the remote cameras: "
                                   "docs/ZENOH.md)")
    tls = tuple(section.path(k, None) for k in ("tls_root_ca", "tls_cert", "tls_key"))
    if any(tls) and not all(tls):
        missing = next(k for k, v in zip(("tls_root_ca", "tls_cert", "tls_key"), tls,
                                         strict=True) if v is None)
        raise ConfigError(f"{section.where(missing)} is missing (TLS needs tls_root_ca, "
                          "tls_cert and tls_key)")
    config = ZenohConfig(
        enabled=enabled, cell=cell, mode=section.choice("mode", MODES, "peer"),
        listen=_list(section, "listen", ENDPOINT, "Zenoh endpoints such as "
                     "\"tcp/127.0.0.1:7447\""),
        connect=_list(section, "connect", ENDPOINT, "Zenoh endpoints such as "
                      "\"tcp/192.168.1.20:7447\""),
        scouting=section.get("scouting", bool, "true or false", False),
        user=section.text("user", "a user name", None, pattern=CELL_NAME),
        password_file=section.path("password_file", None),
        users_file=section.path("users_file", None),
        tls_root_ca=tls[0], tls_cert=tls[1], tls_key=tls[2],
        readers=_list(section, "readers", CELL_NAME, "user names"),
        commanders=_list(section, "commanders", CELL_NAME, "user names"),
        status_period_s=section.number("status_period_s", 1.0),
        lease_s=section.number("lease_s", 0.25),
        liveliness_timeout_s=section.number("liveliness_timeout_s", 10.0),
    )
    if (config.user is None) != (config.password_file is None):
        key = "password_file" if config.password_file is None else "user"
        raise ConfigError(f"{section.where(key)} is missing (user and password_file go "
                          "together)")
    if (config.readers or config.commanders) and config.users_file is None and \
            config.tls_root_ca is None:
        raise ConfigError(f"{section.where('users_file')} is missing (readers and commanders "
                          "are user names, or TLS certificate names with tls_*: the cell "
                          "needs to know who connects)")
    return config


def _list(section: _Section, key: str, pattern: re.Pattern[str], what: str) -> tuple[str, ...]:
    value = section.data.get(key, [])
    if (not isinstance(value, list) or len(value) > 64
            or not all(isinstance(v, str) and pattern.fullmatch(v) for v in value)):
        raise section.fail(key, f"a list of {what}")
    return tuple(value)


def import_zenoh() -> Any:
    """The zenoh module, or a one-line UserError (exit 2) saying how to install it."""
    try:
        import zenoh
    except ImportError:
        raise UserError(f"--zenoh {INSTALL_HINT}") from None
    return zenoh


def _password(file: Path) -> str:
    try:
        return file.read_text(encoding="utf-8").splitlines()[0].strip()
    except (OSError, IndexError, UnicodeDecodeError) as error:
        raise UserError(f"{file}: cannot read a password from its first line ({error})"
                        ) from None


def _users(file: Path) -> list[str]:
    """The user names of a usrpwd dictionary (user:password lines)."""
    try:
        lines = file.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as error:
        raise UserError(f"{file}: cannot read the users file ({error})") from None
    return [line.split(":", 1)[0] for line in lines if ":" in line]


def session_settings(zc: ZenohConfig, *, mode: str | None = None,
                     listen: tuple[str, ...] | None = None,
                     connect: tuple[str, ...] | None = None) -> dict[str, Any]:
    """The Zenoh configuration keys (path -> value) of `zc`; a client overrides mode and
    endpoints. Kept a plain dict: tests and docs read it without zenoh installed."""
    settings: dict[str, Any] = {
        "mode": mode or zc.mode,
        "listen/endpoints": list(zc.listen if listen is None else listen),
        "connect/endpoints": list(zc.connect if connect is None else connect),
        "scouting/multicast/enabled": zc.scouting,
        "scouting/gossip/enabled": zc.scouting,
        "transport/link/tx/lease": int(1000 * zc.liveliness_timeout_s),
    }
    if zc.user is not None and zc.password_file is not None:
        settings["transport/auth/usrpwd/user"] = zc.user
        settings["transport/auth/usrpwd/password"] = _password(zc.password_file)
    if zc.users_file is not None:
        settings["transport/auth/usrpwd/dictionary_file"] = str(zc.users_file)
    if zc.tls_root_ca is not None:
        tls = {"root_ca_certificate": str(zc.tls_root_ca), "enable_mtls": True,
               "listen_certificate": str(zc.tls_cert), "listen_private_key": str(zc.tls_key),
               "connect_certificate": str(zc.tls_cert), "connect_private_key": str(zc.tls_key)}
        settings.update({f"transport/link/tls/{k}": v for k, v in tls.items()})
    if zc.readers or zc.commanders:
        assert zc.cell is not None
        settings["access_control"] = access_control(
            zc.cell, zc.readers, zc.commanders,
            _users(zc.users_file) if zc.users_file is not None else [])
    return settings


def access_control(cell: str, readers: tuple[str, ...], commanders: tuple[str, ...],
                   operators: list[str]) -> dict[str, Any]:
    """Zenoh ACL rules of one cell: default deny; declarations of this cell's keys for every
    authenticated user (`operators`: the users file's names, the readers and commanders;
    each name a user name or a TLS certificate's common name), e-stop too; reading (and the
    fleet view's questions to every cell) for readers and commanders; every request and the
    lease heartbeat for commanders. Zenoh matches a message whose key expression is
    included in a rule's."""
    root = f"roboeye/{cell}"
    both = ["ingress", "egress"]
    declare = ["declare_subscriber", "declare_queryable", "liveliness_token",
               "declare_liveliness_subscriber", "liveliness_query"]
    read_keys = [f"{root}/{k}" for k in ("status", "events/**", "objects", "joints",
                                         "camera/**", "alive")]
    rules = [
        {"id": "declare", "permission": "allow", "flows": both, "messages": declare,
         "key_exprs": [f"{root}/**"]},
        {"id": "estop", "permission": "allow", "flows": both, "messages": ["query", "reply"],
         "key_exprs": [f"{root}/api/estop"]},
        {"id": "read", "permission": "allow", "flows": both,
         "messages": ["put", "query", "reply", "liveliness_token", "liveliness_query"],
         "key_exprs": read_keys + [f"{root}/api/{op}" for op in READ_OPS]},
        # A fleet view asks every cell at once (roboeye/*/...): what it asks for is allowed
        # here, and this cell answers only for itself. Commands name the cell, always.
        {"id": "fleet", "permission": "allow", "flows": both,
         "messages": ["query", "reply", "declare_subscriber", "declare_liveliness_subscriber",
                      "liveliness_query"], "key_exprs": FLEET_KEYS},
        {"id": "command", "permission": "allow", "flows": both,
         "messages": ["put", "query", "reply"],
         "key_exprs": [f"{root}/api/**", f"{root}/lease/**"]},
    ]
    groups = {"operators": (sorted(set(operators) | set(readers) | set(commanders)),
                            ["declare", "estop"]),
              "readers": (list(readers), ["read", "fleet"]),
              "commanders": (list(commanders), ["read", "fleet", "command"])}
    subjects, policies = [], []
    for group, (names, allowed) in groups.items():
        if not names:
            continue
        # A name is a user (usrpwd) or a TLS client certificate's common name.
        subjects += [{"id": group, "usernames": names},
                     {"id": f"{group}-tls", "cert_common_names": names}]
        policies.append({"rules": allowed, "subjects": [group, f"{group}-tls"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def open_session(settings: dict[str, Any]) -> Any:
    """A Zenoh session of `settings`; a refusal (bad endpoint, wrong password) is one line."""
    zenoh = import_zenoh()
    config = zenoh.Config()
    try:
        for key, value in settings.items():
            config.insert_json5(key, json.dumps(value))
        return zenoh.open(config)
    except zenoh.ZError as error:
        where = ", ".join(settings["connect/endpoints"] + settings["listen/endpoints"])
        raise UserError(f"zenoh ({where or 'no endpoint'}): {str(error).split(' at ')[0]}"
                        ) from None


def load_zenoh_file(file: Path) -> ZenohConfig:
    """The [zenoh] table of a TOML file of its own (`roboeye run --sim --zenoh-config FILE`,
    a client's `--zenoh-auth FILE`), checked as in a daemon config; paths relative to it."""
    from roboeye.daemon.config import ConfigError, _Section, read_toml

    doc = read_toml(file, ConfigError, "Zenoh settings")
    extra = sorted(set(doc) - {"zenoh"})
    if "zenoh" not in doc or extra:
        raise ConfigError(f"{file}: expected one table, [zenoh] (docs/ZENOH.md)"
                          + (f", not [{extra[0]}]" if extra else ""))
    return parse_zenoh(_Section(doc["zenoh"], file.absolute(), "zenoh"))
