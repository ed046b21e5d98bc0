"""The API socket against greedy or odd clients, and the socket path (docs/API.md "Limits").

Most tests drive the real connection layer (`ApiServer` on a socket in the test's directory)
with requests of their own instead of a daemon: fast, and exact about what the layer does.
The rest run against a real daemon process: a greedy client's memory and latency, a
half-closed `home`, a connection storm while `estop` still gets through, and the CLI's one-line
errors (`roboeye tasks add` of an oversized file, `roboeye run` at a path it must not take).
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import resource
import select
import socket as pysocket
import subprocess
import sys
import threading
import time
from collections.abc import AsyncIterator, Callable, Iterator
from contextlib import ExitStack, contextmanager, suppress
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
import structlog
from hypothesis import given
from hypothesis import strategies as st

from roboeye.daemon.api_requests import MAX_LINE_BYTES, ApiError, parse_request
from roboeye.daemon.events import EventBus
from roboeye.daemon.queue import TaskStore
from roboeye.daemon.server import ApiServer, ConnectionLimits
from roboeye.daemon.socket_path import raise_fd_limit
from roboeye.errors import UserError

from .conftest import PROJECT_DIR, SMALL, DaemonProcess, daemon_env, start_daemon, wait_until

INT64_MAX = (1 << 63) - 1
#: Small limits so a test fills them with a few connections.
LIMITS = ConnectionLimits(in_flight=4, connections=3, estop_reserve=2, reserve_idle_s=0.5,
                          storm_quiet_s=0.3)


class _Server(ApiServer):
    """The real connection layer, with requests of the tests' own."""

    calls = 0

    async def op_estop(self, request: dict[str, Any]) -> dict[str, Any]:
        return {"state": "ESTOP"}

    async def op_wait(self, request: dict[str, Any]) -> dict[str, Any]:
        self.calls += 1
        await asyncio.sleep(request.get("s", 0.0))
        return {"waited": True}

    async def op_big(self, request: dict[str, Any]) -> dict[str, Any]:
        self.calls += 1
        return {"blob": "x" * 50_000}

    async def op_nan(self, request: dict[str, Any]) -> dict[str, Any]:
        return {"value": math.nan}


@pytest.fixture
async def server(tmp_path: Path) -> AsyncIterator[_Server]:
    store = await TaskStore.open(tmp_path / "tasks.sqlite")
    async def cancel(task_id: int) -> None:
        return None  # no such task

    srv = _Server(SimpleNamespace(bus=EventBus(), store=store,
                                  runner=SimpleNamespace(cancel=cancel)),
                  tmp_path / "api.sock", limits=LIMITS)
    await srv.start()
    yield srv
    await srv.close()
    await store.close()


async def _open(path: Path) -> tuple[asyncio.StreamReader, asyncio.StreamWriter]:
    return await asyncio.open_unix_connection(str(path), limit=16 << 20)


async def _ask(path: Path, lines: list[bytes], replies: int, half_close: bool = False,
               timeout_s: float = 10.0) -> list[dict]:
    """Send `lines` on one connection and read `replies` replies (with `half_close`: shut
    our writing side after sending, and read to the end)."""
    reader, writer = await _open(path)
    try:
        writer.write(b"".join(lines))
        await writer.drain()
        if half_close:
            writer.write_eof()
        out = []
        while len(out) < replies or half_close:
            line = await asyncio.wait_for(reader.readline(), timeout_s)
            if not line:
                break
            out.append(json.loads(line))
        return out
    finally:
        writer.close()


def _line(**request: Any) -> bytes:
    return (json.dumps(request) + "\n").encode()


# --------------------------------------------------------------------------- ids
VALID_IDS = ['"a"', '""', "7", "0", str(INT64_MAX), str(-(1 << 63)), "null"]
#: (literal, the id the reply echoes, a word of its message)
INVALID_IDS = [
    ("[1, 2]", [1, 2], "field 'id'"),
    ('{"a": 1}', {"a": 1}, "field 'id'"),
    ("[]", [], "field 'id'"),
    ("true", True, "field 'id'"),
    ("false", False, "field 'id'"),
    ("1.5", 1.5, "field 'id'"),
    (str(1 << 63), 1 << 63, "64-bit"),
    (str(-(1 << 63) - 1), -(1 << 63) - 1, "64-bit"),
    ("1" + "0" * 40, 10 ** 40, "64-bit"),
    ("1e400", None, "not a finite number"),
    ("-1e400", None, "not a finite number"),
    ("[1e400]", None, "not a finite number"),
]


@pytest.mark.parametrize("rid", VALID_IDS)
async def test_a_valid_id_is_echoed(server, rid: str) -> None:
    [reply] = await _ask(server.path, [f'{{"id": {rid}, "op": "estop"}}\n'.encode()], 1)
    assert reply == {"id": json.loads(rid), "ok": True, "result": {"state": "ESTOP"}}


@pytest.mark.parametrize(("rid", "echo", "word"), INVALID_IDS)
async def test_an_invalid_id_is_refused_and_echoed(server, rid: str, echo: Any,
                                                   word: str) -> None:
    """The request is not run, and the reply carries the id as sent (so the client can match
    it), or null when JSON cannot carry it back (a number that is infinite in JSON)."""
    [reply] = await _ask(server.path, [f'{{"id": {rid}, "op": "wait"}}\n'.encode()], 1)
    assert reply["ok"] is False and reply["error"]["code"] == "bad_request", reply
    assert reply["id"] == echo and word in reply["error"]["message"], reply
    assert server.calls == 0


async def test_an_id_is_kept_when_the_rest_of_the_request_is_bad(server) -> None:
    replies = await _ask(server.path, [b'{"id": 4}\n', b'{"id": "x", "op": 3}\n',
                                       b'{"id": 6, "op": "wait", "s": 1e999}\n'], 3)
    assert sorted(json.dumps(r["id"]) for r in replies) == ['"x"', "4", "6"]
    assert all(r["error"]["code"] == "bad_request" for r in replies)


# --------------------------------------------------------------------------- numbers
_keys = st.text(st.characters(codec="ascii", categories=["L", "N"]), min_size=1, max_size=6)
_paths = st.lists(st.one_of(_keys, st.integers(0, 3)), min_size=1, max_size=8).filter(
    lambda p: isinstance(p[0], str) and p[0] not in ("id", "op"))
INFINITE, TOO_BIG = "not a finite number", "integer outside the 64-bit range (-2^63..2^63-1)"
BAD_NUMBERS = {"1e400": INFINITE, "-1e400": INFINITE, "1E999": INFINITE, "-2.5e308": INFINITE,
               str(1 << 63): TOO_BIG, str(-(1 << 63) - 1): TOO_BIG, "9" * 30: TOO_BIG}


def _at(path: list[str | int], literal: str) -> tuple[str, str]:
    """A request with `literal` at `path` (lists padded with zeros), and the path's name."""
    value: Any = "\0PLACE\0"
    for step in reversed(path):
        value = {step: value} if isinstance(step, str) else [0] * step + [value]
    request = {"id": 1, "op": "tasks_add", **value}
    name = "".join(f".{s}" if isinstance(s, str) else f"[{s}]" for s in path)[1:]
    return json.dumps(request).replace('"\\u0000PLACE\\u0000"', literal), name


@pytest.mark.parametrize("literal", sorted(BAD_NUMBERS))
@given(path=_paths)
def test_a_number_json_cannot_hold_is_refused_naming_its_field(literal: str,
                                                                path: list[str | int]) -> None:
    text, name = _at(path, literal)
    with pytest.raises(ApiError) as raised:
        parse_request(text.encode())
    assert raised.value.code == "bad_request"
    assert str(raised.value) == f"field '{name}' = {literal}: {BAD_NUMBERS[literal]}"
    assert raised.value.rid == 1


@given(path=_paths, value=st.one_of(st.integers(-(1 << 63), INT64_MAX),
                                    st.floats(allow_nan=False, allow_infinity=False)))
def test_numbers_json_can_hold_pass(path: list[str | int], value: float) -> None:
    text, _ = _at(path, json.dumps(value))
    assert parse_request(text.encode())["id"] == 1


@pytest.mark.parametrize(("task_id", "code"), [
    (0, "bad_request"), (-1, "bad_request"), (-(1 << 63), "bad_request"),
    (1 << 63, "bad_request"), (10 ** 30, "bad_request"), (True, "bad_request"),
    ("3", "bad_request"), (2.0, "bad_request"), (None, "bad_request"),
    (INT64_MAX, "not_found"), (1, "not_found")])
async def test_task_id_is_bounded(server, task_id: Any, code: str) -> None:
    """Through the real task store: 2^63 once reached SQLite and answered `internal`."""
    for op in ("task_result", "task_cancel"):
        [reply] = await _ask(server.path, [_line(id=1, op=op, task_id=task_id)], 1)
        assert reply["error"]["code"] == code, reply
        assert "task" in reply["error"]["message"]


async def test_a_reply_that_cannot_be_serialised_is_an_internal_error(server) -> None:
    replies = await _ask(server.path, [_line(id=1, op="nan"), _line(id=2, op="estop")], 2)
    by_id = {r["id"]: r for r in replies}
    assert by_id[1]["ok"] is False and by_id[1]["error"]["code"] == "internal", by_id
    assert by_id[2]["ok"] is True


# --------------------------------------------------------------------------- backpressure
async def test_pipelined_requests_without_reading_stay_bounded(server) -> None:
    """1000 requests for a 50 kB reply, sent without reading (a raw socket: nothing reads
    on the client's side): only a few are taken up (`in_flight`, and those whose replies the
    socket's buffers hold) until the client reads; then every one is answered."""
    count, loop = 1000, asyncio.get_running_loop()
    with pysocket.socket(pysocket.AF_UNIX, pysocket.SOCK_STREAM) as sock:
        sock.setblocking(False)
        await loop.sock_connect(sock, str(server.path))
        sender = asyncio.create_task(loop.sock_sendall(sock, b"".join(
            _line(id=i, op="big") for i in range(count))))
        await asyncio.sleep(1.0)
        taken = server.calls
        other = await asyncio.wait_for(_ask(server.path, [_line(id="x", op="estop")], 1), 2)
        assert other[0]["ok"]
        chunks: list[bytes] = []
        lines = 0
        while lines < count:
            chunks.append(await asyncio.wait_for(loop.sock_recv(sock, 1 << 20), 10))
            lines += chunks[-1].count(b"\n")
        await sender
    data = b"".join(chunks)
    assert taken <= LIMITS.in_flight + 8, f"{taken} requests taken up without a reader"
    assert {json.loads(x)["id"] for x in data.splitlines()} == set(range(count))


async def test_half_close_gets_the_replies_of_what_was_sent(server) -> None:
    """As `nc -N` or socat: the requests, then shutdown(SHUT_WR); every reply comes back,
    and a subscription ends with the connection instead of holding it."""
    replies = await _ask(server.path, [_line(id=1, op="wait", s=0.3), _line(id=2, op="estop"),
                                       _line(id=3, op="subscribe")], 0, half_close=True)
    assert sorted(r["id"] for r in replies) == [1, 2, 3]
    assert all(r["ok"] for r in replies)
    assert server.calls == 1


# --------------------------------------------------------------------------- connection cap
async def test_connections_past_the_cap_get_estop_only_then_are_closed(server) -> None:
    path = server.path
    with structlog.testing.capture_logs() as logs:
        normal = [await _open(path) for _ in range(LIMITS.connections)]
        for i, (reader, writer) in enumerate(normal):
            writer.write(_line(id=i, op="wait"))
            assert json.loads(await reader.readline())["ok"]
        reserve = [await _open(path) for _ in range(LIMITS.estop_reserve)]
        reader, writer = reserve[0]
        writer.write(_line(id=1, op="wait") + _line(id=2, op="estop"))
        first = json.loads(await reader.readline())
        second = json.loads(await reader.readline())
        assert first["error"]["code"] == "busy" and "only estop" in first["error"]["message"]
        assert second == {"id": 2, "ok": True, "result": {"state": "ESTOP"}}
        for _ in range(20):  # past cap and reserve: one error line, then closed
            reader, writer = await _open(path)
            lines = await asyncio.wait_for(reader.read(), 2)
            [refusal] = [json.loads(x) for x in lines.splitlines()]
            assert refusal["id"] is None and refusal["error"]["code"] == "busy"
            assert "too many connections" in refusal["error"]["message"]
            writer.close()
        # A reserve connection is closed reserve_idle_s after its last estop, whatever else
        # it sends: nobody can hold the reserve.
        assert await _closed_while_asking(*reserve[1], LIMITS.reserve_idle_s + 1)
        for reader, _ in [reserve[0], *reserve[2:]]:  # the one estop kept, and idle ones
            assert await asyncio.wait_for(reader.read(), LIMITS.reserve_idle_s + 2) == b""
        assert (await _ask(path, [_line(id=9, op="estop")], 1))[0]["ok"]
        for _, writer in normal:
            writer.close()
        await asyncio.sleep(0.1)
        assert (await _ask(path, [_line(id=10, op="wait")], 1))[0]["ok"]
        await asyncio.sleep(LIMITS.storm_quiet_s + 0.5)
    about = [e for e in logs if "connection" in e["event"]]
    assert 1 <= len(about) <= 2, about
    assert about[-1].get("refused") == 20, about
    assert not any(e.get("exc_info") or e["log_level"] == "error" for e in logs), logs


async def _closed_while_asking(reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                               within_s: float) -> bool:
    """Whether the daemon closes this connection within `within_s` while it keeps asking
    for something else than estop (each answered `busy`)."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + within_s
    while loop.time() < deadline:
        with suppress(ConnectionError):
            writer.write(_line(id=3, op="wait"))
        try:
            line = await asyncio.wait_for(reader.readline(), 0.1)
        except TimeoutError:
            continue
        except ConnectionError:  # our write found it closed
            return True
        if not line:
            return True
        assert json.loads(line)["error"]["code"] == "busy"
    return False


def test_the_descriptor_limit_is_raised_to_the_hard_limit() -> None:
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    lower = min(soft, hard, 256)
    resource.setrlimit(resource.RLIMIT_NOFILE, (lower, hard))
    try:
        raise_fd_limit()
        assert resource.getrlimit(resource.RLIMIT_NOFILE)[0] == (
            hard if hard != resource.RLIM_INFINITY else max(lower, 1 << 16))
    finally:
        resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))


# --------------------------------------------------------------------------- the socket path
@contextmanager
def _listener(path: Path) -> Iterator[pysocket.socket]:
    sock = pysocket.socket(pysocket.AF_UNIX, pysocket.SOCK_STREAM)
    sock.bind(str(path))
    sock.listen(4)
    try:
        yield sock
    finally:
        sock.close()


def _still_listening(path: Path) -> bool:
    with pysocket.socket(pysocket.AF_UNIX, pysocket.SOCK_STREAM) as probe:
        return probe.connect_ex(str(path)) == 0


def _occupy(kind: str, path: Path, stack: ExitStack) -> Callable[[], bool]:
    """Put a `kind` of thing at `path`; returns a check that it is still intact."""
    target = path.with_name("target")
    if kind == "live socket":
        stack.enter_context(_listener(path))
        return lambda: _still_listening(path)
    if kind == "file":
        path.write_text("precious")
        return lambda: path.read_text() == "precious"
    if kind == "directory":
        path.mkdir()
        return path.is_dir
    if kind == "fifo":
        os.mkfifo(path)
        return path.is_fifo
    path.symlink_to(target)
    if kind == "symlink to a file":
        target.write_text("precious")
        return lambda: path.is_symlink() and target.read_text() == "precious"
    if kind == "symlink to a live socket":
        stack.enter_context(_listener(target))
        return lambda: path.is_symlink() and _still_listening(target)
    if kind == "symlink to a stale socket":
        with _listener(target):
            pass
        return lambda: path.is_symlink() and target.is_socket()
    assert kind == "dangling symlink"
    return lambda: path.is_symlink() and not target.exists()


PATH_CASES = {"live socket": "another daemon is listening at",
              "file": "exists and is not a socket", "directory": "exists and is not a socket",
              "fifo": "exists and is not a socket", "symlink to a file": "symbolic link",
              "symlink to a live socket": "symbolic link",
              "symlink to a stale socket": "symbolic link", "dangling symlink": "symbolic link"}


@pytest.mark.parametrize("kind", sorted(PATH_CASES))
async def test_a_socket_path_that_is_not_ours_to_take_is_refused(tmp_path, kind: str) -> None:
    path = tmp_path / "api.sock"
    with ExitStack() as stack:
        intact = _occupy(kind, path, stack)
        server = _Server(SimpleNamespace(), path)
        with pytest.raises(UserError) as raised:
            await server.start()
        await server.close()  # as the daemon does on the way out: it must not remove it
        assert PATH_CASES[kind] in str(raised.value) and str(path) in str(raised.value)
        assert intact(), kind


async def test_a_stale_socket_is_replaced(tmp_path) -> None:
    path = tmp_path / "api.sock"
    with _listener(path):
        pass  # closed: the file stays, nobody listens
    server = _Server(SimpleNamespace(), path)
    await server.start()
    try:
        assert (await _ask(path, [_line(id=1, op="estop")], 1))[0]["ok"]
    finally:
        await server.close()
    assert not path.exists()


# --------------------------------------------------------------------------- the client
def roboeye(*args: str, timeout_s: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "roboeye.cli", *args], capture_output=True,
                          text=True, env=daemon_env(), cwd=PROJECT_DIR, timeout=timeout_s)


#: What a fake daemon answers, and what the client's one line then says.
FAKE_DAEMONS = {
    "closes": (b"", "closed the connection"),
    "answers garbage": (b"<html>not json</html>\n", "not a roboeye daemon's reply"),
    "errs with id null": (b'{"id": null, "ok": false, "error": {"code": "bad_request", '
                          b'"message": "line longer than 1048576 bytes"}}\n',
                          "bad_request: line longer than"),
    "answers another id, then closes": (b'{"id": 999, "ok": true, "result": {}}\n',
                                        "closed the connection"),
}


@contextmanager
def _fake_daemon(path: Path, answer: bytes) -> Iterator[None]:
    """A socket that reads one request line, writes `answer` and closes."""
    listener = pysocket.socket(pysocket.AF_UNIX, pysocket.SOCK_STREAM)
    listener.bind(str(path))
    listener.listen(1)

    def serve() -> None:
        conn, _ = listener.accept()
        with conn:
            conn.settimeout(10)
            data = b""
            while b"\n" not in data:
                chunk = conn.recv(65536)
                if not chunk:
                    break
                data += chunk
            conn.sendall(answer)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield
    finally:
        thread.join(10)
        listener.close()


@pytest.mark.parametrize("behaviour", sorted(FAKE_DAEMONS))
def test_the_client_fails_in_one_line_when_it_gets_no_answer_of_its_own(tmp_path,
                                                                        behaviour: str) -> None:
    path = tmp_path / "fake.sock"
    answer, says = FAKE_DAEMONS[behaviour]
    with _fake_daemon(path, answer):
        proc = roboeye("status", "--socket", str(path), timeout_s=30)
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    [line] = proc.stderr.splitlines()
    assert line.startswith("roboeye status: ") and says in line, line


# --------------------------------------------------------------------------- a real daemon
@pytest.fixture(scope="module")
def daemon(tmp_path_factory) -> Iterator[DaemonProcess]:
    process = start_daemon(tmp_path_factory.mktemp("limits"), *SMALL)
    yield process
    if process.proc.poll() is None:
        process.proc.kill()
        process.proc.wait()


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError("no VmRSS")


def _greedy(path: Path, payload: bytes, seconds: float) -> pysocket.socket:
    """Send what the daemon takes of `payload` in `seconds`, reading nothing; the socket is
    returned open (closing it would let the daemon drop the work)."""
    sock = pysocket.socket(pysocket.AF_UNIX, pysocket.SOCK_STREAM)
    sock.connect(str(path))
    sock.setblocking(False)
    view, deadline = memoryview(payload), time.monotonic() + seconds
    while view and time.monotonic() < deadline:
        select.select([], [sock], [], 0.1)
        with suppress(BlockingIOError):
            view = view[sock.send(view[:65536]):]
    return sock


def test_a_greedy_client_slows_only_itself(daemon) -> None:
    """2000 `frame` and 30000 `status` pipelined without reading (issue 19: +1.2 GB, and 21 s
    for everyone else): the daemon's memory stays within a bound and another client's
    `status` is answered at once."""
    wait_until(lambda: daemon.request("frame")["ok"], 60, "the first camera frame")
    before = _rss_mb(daemon.proc.pid)
    payload = b"".join(_line(id=i, op="frame", max_width=1280) for i in range(2000)) + \
        b"".join(_line(id=i, op="status") for i in range(30000))
    latencies: list[float] = []
    result: dict[str, pysocket.socket] = {}
    greedy = threading.Thread(target=lambda: result.update(
        sock=_greedy(daemon.socket, payload, 8)))
    greedy.start()
    try:
        while greedy.is_alive():
            start = time.monotonic()
            assert daemon.request("status", timeout_s=30)["ok"]
            latencies.append(time.monotonic() - start)
            time.sleep(0.2)
        grown = _rss_mb(daemon.proc.pid) - before
    finally:
        greedy.join()
        result["sock"].close()
    assert max(latencies) < 3.0, latencies  # 12 s before, 14 ms after on the idle machine
    assert grown < 150, f"the daemon grew {grown:.0f} MB"
    assert daemon.request("status")["ok"]


def test_a_half_closed_home_is_done_and_answered(daemon) -> None:
    with pysocket.socket(pysocket.AF_UNIX, pysocket.SOCK_STREAM) as sock:
        sock.connect(str(daemon.socket))
        sock.sendall(_line(id=1, op="status") + _line(id=2, op="home"))
        sock.shutdown(pysocket.SHUT_WR)
        sock.settimeout(120)
        data = b""
        while chunk := sock.recv(1 << 20):
            data += chunk
    replies = {r["id"]: r for r in map(json.loads, data.splitlines())}
    assert sorted(replies) == [1, 2], replies
    assert replies[1]["ok"] and replies[2]["ok"], replies
    assert replies[2]["result"]["state"] == "READY"


@pytest.mark.parametrize("size", [MAX_LINE_BYTES + 10, 3 * MAX_LINE_BYTES])
def test_a_task_file_over_the_line_limit_fails_in_one_line(daemon, tmp_path, size: int) -> None:
    """Just over the limit (a whole line in the daemon's buffer) and far over (skipped up
    to its newline): one error, which answers the client's request (it hung, waiting for its
    own id)."""
    big = tmp_path / "big.toml"  # valid tasks (each checked before sending), many of them
    count = size // len('{"kind": "home"}, ') + 1
    big.write_text("tasks = [" + ", ".join(['{kind = "home"}'] * count) + "]\n")
    proc = roboeye("tasks", "add", "--socket", str(daemon.socket), str(big), timeout_s=60)
    assert proc.returncode == 2, proc.stderr[-500:]
    [line] = proc.stderr.splitlines()
    assert line.startswith("roboeye tasks add: ") and "longer than" in line, line
    assert daemon.request("tasks_list")["result"]["tasks"] == []


@pytest.mark.parametrize("kind", ["live socket", "file"])
def test_run_refuses_a_socket_path_in_one_line(tmp_path, kind: str) -> None:
    path = tmp_path / "api.sock"
    with ExitStack() as stack:
        intact = _occupy(kind, path, stack)
        proc = roboeye("run", "--sim", *SMALL, "--socket", str(path), "--state-dir",
                       str(tmp_path / "state"), timeout_s=180)
        assert intact()
    assert proc.returncode == 2, proc.stderr[-1000:]
    last = proc.stderr.splitlines()[-1]
    assert last.startswith("roboeye run: ") and PATH_CASES[kind] in last, proc.stderr[-1000:]
    assert "Traceback" not in proc.stderr


def _hold(path: Path, count: int, timeout_s: float = 30) -> list[pysocket.socket]:
    """`count` connections, each waiting its turn while the listen backlog is full."""
    held, deadline = [], time.monotonic() + timeout_s
    while len(held) < count:
        sock = pysocket.socket(pysocket.AF_UNIX, pysocket.SOCK_STREAM)
        sock.settimeout(10)
        try:
            sock.connect(str(path))
        except BlockingIOError:  # the backlog is full
            sock.close()
            assert time.monotonic() < deadline, f"{len(held)} of {count} connected"
            time.sleep(0.01)
            continue
        held.append(sock)
    return held


def test_a_connection_storm_leaves_estop_served(small_daemon) -> None:
    """Far more connections than the daemon has descriptors for (its limit lowered to 512):
    those past the cap are closed at once, `estop` still gets through, and the log says so
    in a few lines, without a traceback."""
    d = small_daemon
    resource.prlimit(d.proc.pid, resource.RLIMIT_NOFILE, (512, 512))
    limits = ConnectionLimits()
    held = _hold(d.socket, limits.connections + limits.estop_reserve)
    try:
        flood = _hold(d.socket, 600)
        refused = 0
        for sock in flood:
            data = b""
            while chunk := sock.recv(4096):
                data += chunk
            refused += b"too many connections" in data
            sock.close()
        assert refused == len(flood)
        # The held reserve connections are idle: closed after reserve_idle_s, and
        # `roboeye estop` tries again until it gets one of them.
        estop = roboeye("estop", "--socket", str(d.socket), timeout_s=60)
        assert estop.returncode == 0, estop.stderr
        assert "state" in json.loads(estop.stdout)
    finally:
        for sock in held:
            sock.close()
    assert d.request("status")["ok"]
    wait_until(lambda: any("refused" in e for e in d.log_lines()), 30, "the storm's summary")
    text = d.log.read_text()
    assert "Traceback" not in text
    about = [e for e in d.log_lines() if "connection" in e.get("event", "")]
    assert 1 <= len(about) <= 3, about
