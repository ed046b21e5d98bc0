"""The persistent task queue: SQLite in WAL mode, one row per task with its state history.

Every change is committed before the daemon acts on it, so a kill -9 loses nothing: at the
next start `recover()` marks the task that was running as interrupted (it is re-planned from
a fresh look, never resumed blindly) and the queue carries on in order.

Every call is a coroutine whose database work runs on the store's own threads: the event loop
(and with it the e-stop, the API and the pipeline) never waits on the disk or a lock. Reads
(`get`, `list`) have a thread and a connection of their own: WAL readers are not held up by
a writer, so the API lists the queue while a write waits for another process's lock.

The database is not trusted: a lock held by another process is waited for LOCK_TIMEOUT_S at
most and a full disk or a damaged file raises a `QueueError` saying so (never a raw sqlite
error); a file that is not a queue we wrote (empty, truncated, garbage, another schema) is
refused at open, left where it is. A row is read without trusting it either: invalid JSON,
NaN or infinity, an unknown state or kind, params that fail `check_task` make it a record
with a `problem`; the queue fails such a task with that reason instead of running it, and
serves the rest.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import sqlite3
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from roboeye.daemon.tasks import check_task
from roboeye.errors import UserError

R = TypeVar("R")
#: How long a statement waits for another process's lock before the caller is told.
LOCK_TIMEOUT_S = 2.0
_COLUMNS = ("id", "kind", "params", "state", "attempts", "result", "history")
_SELECT = f"SELECT {', '.join(_COLUMNS)} FROM tasks"
_HEADER = b"SQLite format 3\x00"

STATES = ("queued", "running", "done", "failed", "cancelled", "interrupted")
FINAL = ("done", "failed", "cancelled")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS tasks (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    kind TEXT NOT NULL,
    params TEXT NOT NULL,
    state TEXT NOT NULL,
    attempts INTEGER NOT NULL DEFAULT 0,
    result TEXT,
    history TEXT NOT NULL
);
"""


class QueueError(UserError):
    """The queue's database cannot be used now: locked, full or damaged (the message says
    which, and what to do). The API answers it with `code`."""

    code = "queue_unavailable"


class QueueDamaged(QueueError):
    """At open: the file is not a task queue the daemon wrote; it is left untouched."""


@dataclass
class TaskRecord:
    id: int
    kind: str
    params: dict[str, Any]
    state: str
    attempts: int
    result: dict[str, Any] | None
    history: list[dict[str, Any]]
    #: Why the row cannot be run as it is (bad JSON, an unknown state or kind, bad params).
    problem: str | None = None

    def to_json(self) -> dict[str, Any]:
        reply = {"id": self.id, "kind": self.kind, "state": self.state,
                 "attempts": self.attempts, "result": self.result, "params": self.params,
                 "history": self.history}
        return reply if self.problem is None else {**reply, "error": self.problem}


class TaskStore:
    """The queue; open it with `await TaskStore.open(path)`."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="task-store")
        self._reader = ThreadPoolExecutor(max_workers=1, thread_name_prefix="task-store-read")
        self._db: sqlite3.Connection = None  # type: ignore[assignment]  # set by _open
        self._rdb: sqlite3.Connection = None  # type: ignore[assignment]  # set by _open

    @classmethod
    async def open(cls, path: Path) -> TaskStore:
        """The queue at `path` (a new one if there is no file); QueueDamaged if the file is
        not a queue we wrote, QueueError if another process holds it locked."""
        store = cls(path)
        try:
            await store._call(store._open)
        except BaseException:
            store._executor.shutdown(wait=False)
            store._reader.shutdown(wait=False)
            raise
        return store

    def _open(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if not self.path.exists():
            self._create()
        self._check_file()
        self._db = self._connect()
        try:
            self._check_database()
        except Exception:
            self._db.close()
            raise
        self._rdb = self._connect()

    def _connect(self) -> sqlite3.Connection:
        return sqlite3.connect(self.path.resolve().as_uri() + "?mode=rw", uri=True,
                               timeout=LOCK_TIMEOUT_S, isolation_level=None,
                               check_same_thread=False)

    def _create(self) -> None:
        """A new, empty queue, made under another name and renamed into place: a file at
        `path` is always one we completed, so an empty or short one there is damage."""
        new = self.path.with_name(f"{self.path.name}.new-{os.getpid()}")
        new.unlink(missing_ok=True)
        db = sqlite3.connect(new, isolation_level=None)
        try:
            db.executescript(_SCHEMA)
            db.execute("PRAGMA journal_mode=WAL")
        finally:
            db.close()
        with open(new, "rb") as file:
            os.fsync(file.fileno())
        os.replace(new, self.path)
        directory = os.open(self.path.parent, os.O_RDONLY)
        try:
            os.fsync(directory)
        finally:
            os.close(directory)

    def _check_file(self) -> None:
        """The file's size against its SQLite header (sqlite itself reads a truncated last
        page as zeros and calls the file fine)."""
        size = self.path.stat().st_size
        with open(self.path, "rb") as file:
            header = file.read(100)
        if size == 0:
            raise self._damaged("an empty file (0 bytes), not a queue the daemon wrote")
        if len(header) < 100 or not header.startswith(_HEADER):
            raise self._damaged("not an SQLite database")
        page_size = int.from_bytes(header[16:18], "big")
        page_size = 65536 if page_size == 1 else page_size
        pages = int.from_bytes(header[28:32], "big")
        wal = self.path.with_name(self.path.name + "-wal")
        settled = not wal.exists() or wal.stat().st_size == 0  # else the WAL completes it
        if page_size < 512 or size % page_size or (settled and size < pages * page_size):
            raise self._damaged(f"truncated: {size} bytes, its header says {pages} pages of "
                                f"{page_size} bytes")

    def _check_database(self) -> None:
        try:
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")
            verdict = self._db.execute("PRAGMA quick_check").fetchall()
            columns = tuple(r[1] for r in self._db.execute("PRAGMA table_info(tasks)"))
        except sqlite3.DatabaseError as error:
            if _locked(error):
                raise
            raise self._damaged(f"{_errorname(error)}: {error}") from None
        if verdict != [("ok",)]:
            raise self._damaged("integrity check: " + "; ".join(r[0] for r in verdict[:3]))
        if columns != _COLUMNS:
            raise self._damaged(f"no 'tasks' table with the columns {', '.join(_COLUMNS)}")

    def _damaged(self, why: str) -> QueueDamaged:
        return QueueDamaged(
            f"the task queue {self.path} is damaged ({why}); the daemon does not start on it "
            f"and leaves it as it is: move it aside (mv {self.path} {self.path}.damaged) to "
            "start with an empty queue, or put back a good copy")

    async def _call(self, work: Callable[..., R], *args: Any,
                    executor: ThreadPoolExecutor | None = None) -> R:
        """`work(*args)` on the store's writing thread, or `executor` (one at a time, in call
        order); a database error becomes a QueueError that says what is wrong."""
        try:
            return await asyncio.get_running_loop().run_in_executor(
                executor or self._executor, work, *args)
        except sqlite3.Error as error:
            raise self._unavailable(error) from None

    def _unavailable(self, error: sqlite3.Error) -> QueueError:
        if _locked(error):
            return QueueError(f"the task queue {self.path} is locked by another process "
                              f"(waited {LOCK_TIMEOUT_S:g} s); nothing was changed; try again")
        if _errorname(error) == "SQLITE_FULL":
            return QueueError(f"the task queue {self.path}: the disk is full; nothing was "
                              "changed; free some space and try again")
        return QueueError(f"the task queue {self.path} failed ({_errorname(error)}: {error}); "
                          "nothing was changed")

    async def close(self) -> None:
        if self._rdb is not None:
            await self._call(self._rdb.close, executor=self._reader)
        if self._db is not None:
            await self._call(self._db.close)
        self._executor.shutdown(wait=True)
        self._reader.shutdown(wait=True)

    @staticmethod
    def _record(row: tuple) -> TaskRecord:
        """The row as a record, whatever is in it: what is wrong goes to `problem`."""
        id_, kind, params, state, attempts, result, history = row
        problems: list[str] = []
        params = _column(params, "params", dict, {}, problems)
        result = None if result is None else _column(result, "result", dict, None, problems)
        history = _column(history, "history", list, [], problems)
        if state not in STATES:
            problems.append(f"state {_short(state)} is not one of {', '.join(STATES)}")
        if not isinstance(attempts, int):
            problems.append(f"attempts {_short(attempts)} is not an integer")
            attempts = 0
        if not problems:
            try:
                check_task({**params, "kind": kind}, f"task {id_}")
            except UserError as error:
                problems.append(str(error))
        return TaskRecord(id_, str(kind), params, str(state), attempts, result, history,
                          "; ".join(problems) or None)

    def _add(self, tasks: list[tuple[str, dict[str, Any]]], t_s: float) -> list[int]:
        """(kind, params) pairs, queued in one transaction: all or none."""
        history = _dumps([{"t_s": round(t_s, 3), "state": "queued"}])
        ids = []
        with self._db:  # a transaction, rolled back on any error
            self._db.execute("BEGIN IMMEDIATE")
            for kind, params in tasks:
                cursor = self._db.execute(
                    "INSERT INTO tasks (kind, params, state, history) VALUES (?, ?, 'queued', ?)",
                    (kind, _dumps(params), history))
                ids.append(int(cursor.lastrowid))  # type: ignore[arg-type]
        return ids

    def _get(self, task_id: int, db: sqlite3.Connection | None = None) -> TaskRecord | None:
        row = (db or self._db).execute(f"{_SELECT} WHERE id = ?", (task_id,)).fetchone()
        return None if row is None else self._record(row)

    def _list(self) -> list[TaskRecord]:
        rows = self._rdb.execute(f"{_SELECT} ORDER BY id").fetchall()
        return [self._record(r) for r in rows]

    def _set_state(self, task_id: int, state: str, t_s: float, note: str | None = None,
                   result: dict[str, Any] | None = None, attempt: bool = False) -> TaskRecord:
        assert state in STATES
        record = self._get(task_id)
        assert record is not None
        entry: dict[str, Any] = {"t_s": round(t_s, 3), "state": state}
        if note:
            entry["note"] = note
        history = [*record.history, entry]
        self._db.execute(
            "UPDATE tasks SET state = ?, history = ?, attempts = attempts + ?, "
            "result = COALESCE(?, result) WHERE id = ?",
            (state, _dumps(history), int(attempt),
             None if result is None else _dumps(result), task_id))
        updated = self._get(task_id)
        assert updated is not None
        return updated

    def _save_result(self, task_id: int, result: dict[str, Any]) -> None:
        self._db.execute("UPDATE tasks SET result = ? WHERE id = ?", (_dumps(result), task_id))

    def _next_runnable(self, t_s: float) -> TaskRecord | None:
        """The interrupted task first (it was running when the daemon stopped), then the
        oldest queued one; one whose row is unusable is failed with the reason on the way."""
        while True:
            row = self._db.execute(
                f"{_SELECT} WHERE state IN ('interrupted', 'queued') "
                "ORDER BY state = 'queued', id LIMIT 1").fetchone()
            record = None if row is None else self._record(row)
            if record is None or record.problem is None:
                return record
            self._fail_unusable(record, t_s)

    def _fail_unusable(self, record: TaskRecord, t_s: float) -> None:
        reason = f"not run: its row in the queue is unusable: {record.problem}"
        self._set_state(record.id, "failed", t_s, reason, result={"reason": reason,
                                                                   "objects": []})

    def _recover(self, t_s: float) -> list[int]:
        """After a crash: every task still marked running becomes interrupted; a row in a
        state the queue does not know is failed."""
        ids = [r[0] for r in self._db.execute("SELECT id FROM tasks WHERE state = 'running'")]
        for task_id in ids:
            self._set_state(task_id, "interrupted", t_s, "the daemon stopped while it ran")
        placeholders = ", ".join("?" * len(STATES))
        rows = self._db.execute(f"{_SELECT} WHERE state NOT IN ({placeholders})",
                                STATES).fetchall()
        for row in rows:
            self._fail_unusable(self._record(row), t_s)
        return ids

    def _check_usable(self) -> None:
        """Take the write lock and read what the runner reads, then let go: raises while
        another process holds the lock (or the disk or the file fails)."""
        self._db.execute("BEGIN IMMEDIATE")
        try:
            self._db.execute(f"{_SELECT} WHERE state IN ('interrupted', 'queued')").fetchall()
        finally:
            self._db.execute("ROLLBACK")

    # ------------------------------------------------------------------ the loop's side
    async def add(self, tasks: list[tuple[str, dict[str, Any]]], t_s: float) -> list[int]:
        """Queue (kind, params) pairs, all or none; their ids."""
        return await self._call(self._add, tasks, t_s)

    async def get(self, task_id: int) -> TaskRecord | None:
        """The task, or None (also for an id beyond SQLite's 64-bit integers: no such task)."""
        if not -(2**63) <= task_id < 2**63:
            return None
        return await self._call(self._get, task_id, self._rdb, executor=self._reader)

    async def list(self) -> list[TaskRecord]:
        return await self._call(self._list, executor=self._reader)

    async def set_state(self, task_id: int, state: str, t_s: float, note: str | None = None,
                        result: dict[str, Any] | None = None,
                        attempt: bool = False) -> TaskRecord:
        return await self._call(self._set_state, task_id, state, t_s, note, result, attempt)

    async def save_result(self, task_id: int, result: dict[str, Any]) -> None:
        await self._call(self._save_result, task_id, result)

    async def next_runnable(self, t_s: float) -> TaskRecord | None:
        """The next task to run (`t_s` stamps the failure of unusable rows passed over)."""
        return await self._call(self._next_runnable, t_s)

    async def recover(self, t_s: float) -> list[int]:
        return await self._call(self._recover, t_s)

    async def check_usable(self) -> None:
        await self._call(self._check_usable)


def _errorname(error: sqlite3.Error) -> str:
    return getattr(error, "sqlite_errorname", type(error).__name__)


def _locked(error: sqlite3.Error) -> bool:
    return _errorname(error).startswith(("SQLITE_BUSY", "SQLITE_LOCKED"))


def _refuse_constant(name: str) -> None:
    raise ValueError(f"{name} is not a finite number")


def _finite_float(text: str) -> float:
    value = float(text)
    if value in (float("inf"), float("-inf")):
        raise ValueError(f"{text} is not a finite number")
    return value


def _column(text: Any, name: str, kind: type, default: Any, problems: list[str]) -> Any:
    """A JSON column, strictly (no NaN or infinity); `default` and a problem if it is not."""
    try:
        value = json.loads(text, parse_constant=_refuse_constant, parse_float=_finite_float)
    except (TypeError, ValueError, RecursionError) as error:
        problems.append(f"{name} is not valid JSON ({str(error)[:80]})")
        return default
    if not isinstance(value, kind):
        problems.append(f"{name} is a {type(value).__name__}, not a {kind.__name__}")
        return default
    return value


def _finite(value: Any) -> Any:
    """`value` with every NaN or infinity replaced by None: what the queue stores is JSON."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def _dumps(value: Any) -> str:
    return json.dumps(_finite(value), allow_nan=False)


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
