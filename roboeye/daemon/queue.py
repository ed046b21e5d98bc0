"""The persistent task queue: SQLite in WAL mode, one row per task with its state history.

Every change is committed before the daemon acts on it, so a kill -9 loses nothing: at the
next start `recover()` marks the task that was running as interrupted (it is re-planned from
a fresh look, never resumed blindly) and the queue carries on in order.

Every call is a coroutine whose database work runs on the store's own thread: the event loop
(and with it the e-stop, the API and the pipeline) never waits on the disk or a lock.
"""

from __future__ import annotations

import asyncio
import json
import sqlite3
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

R = TypeVar("R")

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


@dataclass
class TaskRecord:
    id: int
    kind: str
    params: dict[str, Any]
    state: str
    attempts: int
    result: dict[str, Any] | None
    history: list[dict[str, Any]]

    def to_json(self) -> dict[str, Any]:
        return {"id": self.id, "kind": self.kind, "state": self.state,
                "attempts": self.attempts, "result": self.result, "params": self.params,
                "history": self.history}


class TaskStore:
    """The queue; open it with `await TaskStore.open(path)`."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="task-store")
        self._db: sqlite3.Connection = None  # type: ignore[assignment]  # set by _open

    @classmethod
    async def open(cls, path: Path) -> TaskStore:
        store = cls(path)
        await store._call(store._open)
        return store

    def _open(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.executescript(_SCHEMA)

    async def _call(self, work: Callable[..., R], *args: Any) -> R:
        """`work(*args)` on the store's thread (one at a time, in call order)."""
        return await asyncio.get_running_loop().run_in_executor(self._executor, work, *args)

    async def close(self) -> None:
        if self._db is not None:
            await self._call(self._db.close)
        self._executor.shutdown(wait=True)

    @staticmethod
    def _record(row: tuple) -> TaskRecord:
        id_, kind, params, state, attempts, result, history = row
        return TaskRecord(id_, kind, json.loads(params), state, attempts,
                          None if result is None else json.loads(result), json.loads(history))

    def _add(self, tasks: list[tuple[str, dict[str, Any]]], t_s: float) -> list[int]:
        """(kind, params) pairs, queued in one transaction: all or none."""
        history = json.dumps([{"t_s": round(t_s, 3), "state": "queued"}])
        ids = []
        with self._db:  # a transaction, rolled back on any error
            self._db.execute("BEGIN IMMEDIATE")
            for kind, params in tasks:
                cursor = self._db.execute(
                    "INSERT INTO tasks (kind, params, state, history) VALUES (?, ?, 'queued', ?)",
                    (kind, json.dumps(params), history))
                ids.append(int(cursor.lastrowid))  # type: ignore[arg-type]
        return ids

    def _get(self, task_id: int) -> TaskRecord | None:
        row = self._db.execute("SELECT id, kind, params, state, attempts, result, history "
                               "FROM tasks WHERE id = ?", (task_id,)).fetchone()
        return None if row is None else self._record(row)

    def _list(self) -> list[TaskRecord]:
        rows = self._db.execute("SELECT id, kind, params, state, attempts, result, history "
                                "FROM tasks ORDER BY id").fetchall()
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
            (state, json.dumps(history), int(attempt),
             None if result is None else json.dumps(result), task_id))
        updated = self._get(task_id)
        assert updated is not None
        return updated

    def _save_result(self, task_id: int, result: dict[str, Any]) -> None:
        self._db.execute("UPDATE tasks SET result = ? WHERE id = ?", (json.dumps(result), task_id))

    def _next_runnable(self) -> TaskRecord | None:
        """The interrupted task first (it was running when the daemon stopped), then the
        oldest queued one."""
        row = self._db.execute(
            "SELECT id, kind, params, state, attempts, result, history FROM tasks "
            "WHERE state IN ('interrupted', 'queued') "
            "ORDER BY state = 'queued', id LIMIT 1").fetchone()
        return None if row is None else self._record(row)

    def _recover(self, t_s: float) -> list[int]:
        """After a crash: every task still marked running becomes interrupted."""
        ids = [r[0] for r in self._db.execute("SELECT id FROM tasks WHERE state = 'running'")]
        for task_id in ids:
            self._set_state(task_id, "interrupted", t_s, "the daemon stopped while it ran")
        return ids

    # ------------------------------------------------------------------ the loop's side
    async def add(self, tasks: list[tuple[str, dict[str, Any]]], t_s: float) -> list[int]:
        """Queue (kind, params) pairs, all or none; their ids."""
        return await self._call(self._add, tasks, t_s)

    async def get(self, task_id: int) -> TaskRecord | None:
        return await self._call(self._get, task_id)

    async def list(self) -> list[TaskRecord]:
        return await self._call(self._list)

    async def set_state(self, task_id: int, state: str, t_s: float, note: str | None = None,
                        result: dict[str, Any] | None = None,
                        attempt: bool = False) -> TaskRecord:
        return await self._call(self._set_state, task_id, state, t_s, note, result, attempt)

    async def save_result(self, task_id: int, result: dict[str, Any]) -> None:
        await self._call(self._save_result, task_id, result)

    async def next_runnable(self) -> TaskRecord | None:
        return await self._call(self._next_runnable)

    async def recover(self, t_s: float) -> list[int]:
        return await self._call(self._recover, t_s)
