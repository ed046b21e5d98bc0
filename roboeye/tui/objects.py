"""Objects: the tracked markers and blocks in the robot frame, the selected one in detail, and
the plan view: the planned tip path from above, shown before the motion runs (the camera's
frame has its own pane, roboeye.tui.camera_pane)."""

from __future__ import annotations

from typing import Any

from rich.text import Text
from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.message import Message
from textual.widgets import DataTable, Static

from roboeye.tui.plan_view import plan_text
from roboeye.tui.snapshot import DaemonSnapshot, number, shown, vector
from roboeye.tui.tables import cursor_key

COLUMNS = ("object", "x mm", "y mm", "z mm", "yaw", "seen", "conf", "state")


def object_label(item: dict[str, Any]) -> str:
    if item.get("kind") == "marker":
        return f"marker {item.get('marker_id', '?')}"
    return str(item.get("class") or item.get("key", "?"))


def object_row(item: dict[str, Any], seen_ago_s: float | None) -> tuple[str, ...]:
    xyz = item.get("xyz_mm") or [None, None, None]
    rpy = item.get("rpy_deg") or [None, None, None]
    return (object_label(item), *(number(v, 0) for v in xyz[:3]), number(rpy[-1], 0),
            ago(seen_ago_s), number(item.get("confidence"), 2),
            SHORT_STATES.get(str(item.get("state")), shown(item.get("state"))))


#: The table's short names of track states (the detail names them in full).
SHORT_STATES = {"confirmed": "ok", "coasting": "coast"}


def ago(seconds: float | None) -> str:
    """'now' within a frame or two, else '3.2s', '12s', '4m'."""
    if seconds is None:
        return "-"
    if seconds < 0.5:
        return "now"
    if seconds < 10:
        return f"{seconds:.1f}s"
    return f"{seconds:.0f}s" if seconds < 120 else f"{seconds / 60:.0f}m"


def object_detail(item: dict[str, Any] | None, seen_ago_s: float | None) -> Text:
    if item is None:
        return Text("no object selected", style="dim")
    last = "last seen -" if seen_ago_s is None else f"last seen {number(seen_ago_s, 1)} s ago"
    return Text.assemble(
        (object_label(item), "bold"), f"  ({item.get('key', '?')})\n",
        f"position {vector(item.get('xyz_mm'))} mm (robot frame)\n",
        f"roll/pitch/yaw {vector(item.get('rpy_deg'), 0)} deg\n",
        f"{shown(item.get('state'))}, {last}, tracked for {number(item.get('age_s'), 0)} s, "
        f"confidence {number(item.get('confidence'), 2)}")


class ObjectSelected(Message):
    """The operator moved the cursor to an object (its API key); the task buttons act on it."""

    def __init__(self, key: str | None) -> None:
        super().__init__()
        self.key = key


class ObjectsPane(Horizontal):
    """The chosen object is the operator's: it changes only when they move the cursor, never
    because the daemon's list changed (rows reordered, the object out of view for a while);
    an object out of view stays chosen, shown as not seen now, without a cursor elsewhere."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._objects: dict[str, dict[str, Any]] = {}
        self._snapshot = DaemonSnapshot()
        self.chosen: str | None = None

    def compose(self) -> ComposeResult:
        table: DataTable = DataTable(id="objects-table", cursor_type="row", zebra_stripes=True)
        table.add_columns(*COLUMNS)
        yield table
        with Vertical(id="objects-side"):
            yield Static(id="objects-detail", classes="card")
            yield Static(id="objects-plan")

    def show(self, snapshot: DaemonSnapshot) -> None:
        table = self.query_one("#objects-table", DataTable)
        self._snapshot = snapshot
        self._objects = {str(o.get("key")): o for o in snapshot.objects if isinstance(o, dict)}
        with table.prevent(DataTable.RowHighlighted):  # a refill is not the operator's choice
            table.clear()
            for key, item in self._objects.items():
                table.add_row(*object_row(item, snapshot.seen_ago_s(item)), key=key)
            if self.chosen in self._objects:
                table.move_cursor(row=table.get_row_index(self.chosen), animate=False)
        if self.chosen is None and self._objects:  # the first list: its first row, as shown
            self._choose(cursor_key(table))
        table.show_cursor = self.chosen is None or self.chosen in self._objects
        self._show_detail()
        self._show_plan()

    def _choose(self, key: str | None) -> None:
        self.chosen = key
        self.post_message(ObjectSelected(key))

    def _show_detail(self) -> None:
        item = self._objects.get(self.chosen or "")
        detail = object_detail(item, None if item is None else self._snapshot.seen_ago_s(item))
        if self.chosen is not None and self.chosen not in self._objects:
            detail = Text.assemble((self.chosen, "bold"), " is not seen now: it stays chosen; "
                                   "move the cursor to choose another", style="yellow")
        if self._snapshot.stale_note():
            detail = Text.assemble((self._snapshot.stale_note() + "\n", "bold yellow"), detail)
        self.query_one("#objects-detail", Static).update(detail)

    def on_data_table_row_highlighted(self, event: DataTable.RowHighlighted) -> None:
        event.stop()
        self.query_one("#objects-table", DataTable).show_cursor = True
        self._choose(event.row_key.value if event.row_key else None)
        self._show_detail()
        self._show_plan()

    def _show_plan(self) -> None:
        view = self.query_one("#objects-plan", Static)
        view.update(plan_text(self._snapshot, self.chosen, max(view.size.width, 8),
                              max(view.size.height, 1)))
