"""Tasks: buttons that queue the daemon's task kinds (on the object selected in Objects), and the
queue with each task's state, attempts and result; cancel the running task (or, when none
runs, the highlighted queued one: the pane says which before `c` is pressed), or queue a
stopped (cancelled, e.g. by the e-stop) or failed one again."""

from __future__ import annotations

from typing import Any, ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.message import Message
from textual.widgets import Button, DataTable, Select, Static

from roboeye.tui.snapshot import DaemonSnapshot
from roboeye.tui.tables import cursor_key

#: Button id -> (label, whether it needs a selected object).
ACTIONS = {"task-home": ("Home", False), "task-move": ("Move to", True),
           "task-pick": ("Pick+place", True), "task-sort-marker": ("Sort markers", False),
           "task-sort-colour": ("Sort colours", False), "task-stack": ("Stack", False),
           "task-release": ("Release", False)}


#: Why Move to refuses a block: the daemon's move_to goes to a marker, a place or a point.
MOVE_TO_BLOCK = "Move to goes to a marker (choose one in Objects), not to a block"

#: Task states the operator may queue again (`q`): stopped by them or the e-stop, or failed.
REQUEUEABLE = ("cancelled", "failed")
#: Task states a cancel still acts on (docs/API.md `task_cancel`).
CANCELLABLE = ("queued", "interrupted", "running")


class TaskRequest(Message):
    """The operator asked for a task (`kind` and its fields as in docs/API.md) or a command."""

    def __init__(self, task: dict[str, Any]) -> None:
        super().__init__()
        self.task = task


class CancelRequest(Message):
    """Cancel this task (the one the pane showed as what `c` cancels)."""

    def __init__(self, task_id: int, kind: str) -> None:
        super().__init__()
        self.task_id = task_id
        self.kind = kind


def cancel_target(running: dict[str, Any] | None, highlighted: dict[str, Any] | None
                  ) -> tuple[dict[str, Any] | None, str]:
    """What `c` cancels, and what the pane says about it: the running task when one runs,
    else the highlighted task if it has not ended; else nothing, and why."""
    if running is not None:
        return running, f"c cancels the running task {task_name(running)}"
    if highlighted is None:
        return None, "nothing to cancel: no task runs"
    if highlighted.get("state") in CANCELLABLE:
        return highlighted, f"c cancels the highlighted task {task_name(highlighted)}"
    return None, (f"nothing to cancel: no task runs, and task {task_name(highlighted)} is "
                  f"already {highlighted.get('state')}")


def task_name(task: dict[str, Any]) -> str:
    return f"{task.get('id')} ({task.get('kind')})"


def object_target(key: str) -> dict[str, Any]:
    """The API's way to name an object from its key: `marker:3` or `block:<class>#n`."""
    kind, _, rest = key.partition(":")
    if kind == "marker" and rest.isdigit():
        return {"marker_id": int(rest)}
    return {"block_class": rest.split("#")[0]}


def task_for(action: str, object_key: str | None, place: str | None) -> dict[str, Any] | None:
    """The task an action button stands for, or None when it needs what is not chosen."""
    if ACTIONS[action][1] and object_key is None:
        return None
    match action:
        case "task-home":
            return {"kind": "home"}
        case "task-move":
            target = object_target(object_key or "")
            return {"kind": "move_to", **target} if "marker_id" in target else None
        case "task-pick":
            if place is None:
                return None
            return {"kind": "pick_and_place", **object_target(object_key or ""), "place": place}
        case "task-sort-marker":
            return {"kind": "sort", "by": "marker"}
        case "task-sort-colour":
            return {"kind": "sort", "by": "colour"}
        case "task-stack":
            return {"kind": "stack", "by": "size", **({"place": place} if place else {})}
        case _:
            return {"kind": "release"}


def result_summary(task: dict[str, Any]) -> str:
    """One short line: why a task failed, or what it achieved (objects placed, worst error)."""
    result = task.get("result")
    if not isinstance(result, dict):
        return ""
    if result.get("reason"):
        return str(result["reason"])
    objects = [o for o in result.get("objects") or [] if isinstance(o, dict)]
    if objects:
        placed = sum(bool(o.get("ok")) for o in objects)
        errors = [o["placement_error_mm"] for o in objects
                  if isinstance(o.get("placement_error_mm"), int | float)]
        worst = f", worst {max(errors):.1f} mm off" if errors else ""
        return f"{placed}/{len(objects)} placed{worst}"
    if "waypoints" in result:
        return f"{result.get('name', '')}: {result['waypoints']} waypoints"
    return f"arm {result['state']}" if result.get("state") else ""


class TasksPane(Vertical):
    BINDINGS: ClassVar[list[BindingType]] = [Binding("c", "cancel", "cancel task"),
                                               Binding("q", "requeue", "queue again")]

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.object_key: str | None = None
        self._places: tuple[str, ...] = ()
        self._tasks: dict[str, dict[str, Any]] = {}
        self._running: dict[str, Any] | None = None
        self._seen: set[str] = set()

    def compose(self) -> ComposeResult:
        with Horizontal(id="tasks-buttons"):
            for button_id, (label, _) in ACTIONS.items():
                yield Button(label, id=button_id, compact=True)
            yield Select[str]([], prompt="place", id="tasks-place", compact=True)
        yield Static("selected object: none (choose one in Objects)", id="tasks-selected")
        table: DataTable = DataTable(id="tasks-table", cursor_type="row", zebra_stripes=True)
        table.add_columns("id", "kind", "state", "attempts", "result")
        yield table
        with Horizontal(id="tasks-cancel-row"):
            yield Button("Cancel (c)", id="tasks-cancel", variant="warning", compact=True)
            yield Static(id="tasks-cancel-target")

    def select_object(self, key: str | None) -> None:
        self.object_key = key
        self._show_selected()

    def _show_selected(self) -> None:
        key = self.object_key
        away = key is not None and key not in self._seen
        self.query_one("#tasks-selected", Static).update(
            f"selected object: {key or 'none (choose one in Objects)'}"
            f"{' (not seen now)' if away else ''}")

    def show(self, snapshot: DaemonSnapshot) -> None:
        places = tuple(sorted((snapshot.status.get("places") or {}).keys()))
        if places != self._places:
            self._places = places
            self.query_one("#tasks-place", Select).set_options((p, p) for p in places)
        self._tasks = {str(t.get("id")): t for t in snapshot.tasks}
        self._seen = {str(o.get("key")) for o in snapshot.objects if isinstance(o, dict)}
        self._show_selected()
        table = self.query_one("#tasks-table", DataTable)
        keep = self.highlighted_task
        table.clear()
        for task in snapshot.tasks:
            table.add_row(str(task.get("id")), str(task.get("kind")), str(task.get("state")),
                          str(task.get("attempts", 0)), result_summary(task),
                          key=str(task.get("id")))
        if keep is not None and keep in {str(t.get("id")) for t in snapshot.tasks}:
            table.move_cursor(row=table.get_row_index(keep), animate=False)
        running = snapshot.status.get("task")
        self._running = running if isinstance(running, dict) else None
        self._show_cancel_target()

    def _show_cancel_target(self) -> None:
        _, what = cancel_target(self._running, self._tasks.get(self.highlighted_task or ""))
        self.query_one("#tasks-cancel-target", Static).update(what)

    def on_data_table_row_highlighted(self, event: DataTable.RowHighlighted) -> None:
        self._show_cancel_target()

    @property
    def highlighted_task(self) -> str | None:
        return cursor_key(self.query_one("#tasks-table", DataTable))

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        if event.button.id == "tasks-cancel":
            self.request_cancel()
            return
        place = self.query_one("#tasks-place", Select).value
        task = task_for(str(event.button.id), self.object_key,
                        place if isinstance(place, str) else None)
        if task is None:
            self.notify(MOVE_TO_BLOCK if event.button.id == "task-move" and self.object_key
                        else "choose an object in Objects (and a place) first",
                        severity="warning")
            return
        self.post_message(TaskRequest(task))

    def action_cancel(self) -> None:
        self.request_cancel()

    def action_requeue(self) -> None:
        """The highlighted task, stopped or failed, as a new task with the same fields."""
        task = self._tasks.get(self.highlighted_task or "")
        if task is None or task.get("state") not in REQUEUEABLE:
            self.notify("highlight a cancelled or failed task to queue it again",
                        severity="warning")
            return
        params = task.get("params") if isinstance(task.get("params"), dict) else {}
        self.post_message(TaskRequest({"kind": task.get("kind"), **params}))

    def request_cancel(self) -> None:
        task, what = cancel_target(self._running, self._tasks.get(self.highlighted_task or ""))
        if task is None:
            self.notify(what, severity="warning")
            return
        self.post_message(CancelRequest(int(task.get("id", 0)), str(task.get("kind"))))
