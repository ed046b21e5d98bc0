"""Cells: every cell seen over Zenoh, one row each as `roboeye fleet status` prints them (up,
robot, FSM state, current task, health, last seen); Enter opens the highlighted cell's panes.
The cursor stays on the operator's row across refills (rows only ever get added)."""

from __future__ import annotations

from typing import Any

from rich.text import Text
from textual.app import ComposeResult
from textual.containers import Vertical
from textual.message import Message
from textual.widgets import DataTable, Static

from roboeye.daemon.fleet import row_fields
from roboeye.tui.tables import cursor_key

COLUMNS = ("cell", "", "robot", "FSM", "task", "health", "last seen")


class CellChosen(Message):
    """The operator chose a cell (Enter on its row): its panes open."""

    def __init__(self, cell: str) -> None:
        super().__init__()
        self.cell = cell


class CellsPane(Vertical):
    def __init__(self, where: str, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.where = where
        self._shown: tuple[list[dict[str, Any]], str | None, str | None] | None = None

    def compose(self) -> ComposeResult:
        yield Static(id="cells-caption")
        table: DataTable = DataTable(id="cells-table", cursor_type="row", zebra_stripes=True)
        table.add_columns(*COLUMNS)
        yield table

    def show(self, rows: list[dict[str, Any]], open_cell: str | None,
             error: str | None = None) -> None:
        """The rows, the open cell marked; `error`: why the fleet is not reachable now. Rows
        that come before the pane is composed are shown once it is (on_mount)."""
        self._shown = (rows, open_cell, error)
        if not self.is_mounted or not self.query("#cells-table"):
            return
        table = self.query_one("#cells-table", DataTable)
        keep = cursor_key(table)
        table.clear()
        for row in rows:
            cell, up, *rest = row_fields(row)
            table.add_row(Text(cell, style="bold reverse" if cell == open_cell else "bold"),
                          Text(up, style="green" if row["up"] else "bold red"), *rest,
                          key=cell)
        if keep is not None and keep in {r["cell"] for r in rows}:
            table.move_cursor(row=table.get_row_index(keep), animate=False)
        caption = Text.assemble(
            (f"{len(rows)} cell{'s' if len(rows) != 1 else ''} seen at {self.where}", "bold"),
            "   Enter opens a cell's panes (F1-F6), F7 comes back here; ctrl+e stops the open "
            "cell (none open: the highlighted one)")
        if error:
            caption.append(f"\n{error}; retrying", style="bold red")
        elif not rows:
            caption.append("\nno cell seen yet (a cell is seen once its liveliness token "
                           "reaches this endpoint)", style="dim")
        self.query_one("#cells-caption", Static).update(caption)

    def on_mount(self) -> None:
        if self._shown is not None:
            self.show(*self._shown)

    def highlighted(self) -> str | None:
        return cursor_key(self.query_one("#cells-table", DataTable))

    def on_data_table_row_selected(self, event: DataTable.RowSelected) -> None:
        event.stop()
        if event.row_key.value is not None:
            self.post_message(CellChosen(event.row_key.value))
