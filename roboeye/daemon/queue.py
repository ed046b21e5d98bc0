"""The persistent task queue: SQLite in WAL mode, one row per task with its state history.

Every change is committed before the daemon acts on it, so a kill -9 loses nothing: at the
next start `recover()` marks the task that was running as interrupted (it is re-planned from
a fresh look, never resumed blindly) and the queue carries on in order.
"""

from __future__ import annotations

import json
import sqlite3
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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
    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._db = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.executescript(_SCHEMA)

    def close(self) -> None:
        self._db.close()

    @staticmethod
    def _record(row: tuple) -> TaskRecord:
        id_, kind, params, state, attempts, result, history = row
        return TaskRecord(id_, kind, json.loads(params), state, attempts,
                          None if result is None else json.loads(result), json.loads(history))

    def add(self, kind: str, params: dict[str, Any], t_s: float) -> int:
        history = json.dumps([{"t_s": round(t_s, 3), "state": "queued"}])
        cursor = self._db.execute(
            "INSERT INTO tasks (kind, params, state, history) VALUES (?, ?, 'queued', ?)",
            (kind, json.dumps(params), history))
        return int(cursor.lastrowid)  # type: ignore[arg-type]

    def get(self, task_id: int) -> TaskRecord | None:
        row = self._db.execute("SELECT id, kind, params, state, attempts, result, history "
                               "FROM tasks WHERE id = ?", (task_id,)).fetchone()
        return None if row is None else self._record(row)

    def list(self) -> list[TaskRecord]:
        rows = self._db.execute("SELECT id, kind, params, state, attempts, result, history "
                                "FROM tasks ORDER BY id").fetchall()
        return [self._record(r) for r in rows]

    def set_state(self, task_id: int, state: str, t_s: float, note: str | None = None,
                  result: dict[str, Any] | None = None, attempt: bool = False) -> TaskRecord:
        assert state in STATES
        record = self.get(task_id)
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
        updated = self.get(task_id)
        assert updated is not None
        return updated

    def save_result(self, task_id: int, result: dict[str, Any]) -> None:
        self._db.execute("UPDATE tasks SET result = ? WHERE id = ?", (json.dumps(result), task_id))

    def next_runnable(self) -> TaskRecord | None:
        """The interrupted task first (it was running when the daemon stopped), then the
        oldest queued one."""
        row = self._db.execute(
            "SELECT id, kind, params, state, attempts, result, history FROM tasks "
            "WHERE state IN ('interrupted', 'queued') "
            "ORDER BY state = 'queued', id LIMIT 1").fetchone()
        return None if row is None else self._record(row)

    def recover(self, t_s: float) -> list[int]:
        """After a crash: every task still marked running becomes interrupted."""
        ids = [r[0] for r in self._db.execute("SELECT id FROM tasks WHERE state = 'running'")]
        for task_id in ids:
            self.set_state(task_id, "interrupted", t_s, "the daemon stopped while it ran")
        return ids
