"""`task_cancel` names what happened: a queued or interrupted task is cancelled at once, a
running one is marked to stop after its current motion, and one that has already ended is
refused (it used to be answered ok, as if cancelled)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest

from roboeye.daemon.queue import FINAL, TaskStore
from roboeye.daemon.runner import NotCancellable, TaskRunner


class _Bus:
    def __init__(self) -> None:
        self.events: list[tuple[str, dict]] = []

    def publish(self, kind: str, data: dict) -> None:
        self.events.append((kind, data))


async def _runner_with_task(tmp_path: Path, state: str) -> tuple[TaskRunner, int]:
    store = await TaskStore.open(tmp_path / "queue.db")
    (task_id,) = await store.add([("home", {})], 1.0)
    if state != "queued":
        await store.set_state(task_id, state, 2.0)
    daemon = SimpleNamespace(store=store, bus=_Bus(), now=lambda: 3.0)
    return TaskRunner(daemon), task_id  # type: ignore[arg-type]


@pytest.mark.parametrize("state", FINAL)
async def test_an_ended_task_is_refused_and_left_as_it_was(tmp_path: Path, state: str) -> None:
    runner, task_id = await _runner_with_task(tmp_path, state)
    with pytest.raises(NotCancellable, match=f"task {task_id} \\(home\\) is already {state}"):
        await runner.cancel(task_id)
    record = await runner.d.store.get(task_id)
    assert record.state == state and [h["state"] for h in record.history][-1] == state
    assert runner.d.bus.events == [] and task_id not in runner._cancel
    await runner.d.store.close()


@pytest.mark.parametrize(("state", "after", "marked"), [
    ("queued", "cancelled", False), ("interrupted", "cancelled", False),
    ("running", "running", True)])
async def test_a_live_task_is_cancelled_now_or_after_its_motion(
        tmp_path: Path, state: str, after: str, marked: bool) -> None:
    runner, task_id = await _runner_with_task(tmp_path, state)
    record = await runner.cancel(task_id)
    assert record is not None and record.state == after
    assert (task_id in runner._cancel) == marked
    assert await runner.cancel(task_id + 1) is None
    await runner.d.store.close()
