"""Profiles: each object's grasp offsets and marker length, editable; a save goes through the
daemon (which validates it again and writes the profile atomically) and the next plan uses it."""

from __future__ import annotations

import math
from typing import Any, ClassVar

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.message import Message
from textual.widgets import Button, DataTable, Input, Label, Static

from roboeye.tui.snapshot import DaemonSnapshot, number, shown

#: The editable fields, their labels, and whether the value must be positive.
FIELDS = (("offset_r_mm", "offset r (mm, radial)", False),
          ("offset_z_mm", "offset z (mm, vertical)", False),
          ("offset_ef_mm", "offset ef (mm, behind)", False),
          ("marker_length_mm", "marker length (mm)", True))
#: The table's headers of FIELDS: short, so the table fits beside the form at 80 columns.
COLUMNS = ("r mm", "z mm", "ef mm", "len mm")


class ProfileSave(Message):
    """The operator saved an object's fields (already checked to be finite numbers)."""

    def __init__(self, name: str, fields: dict[str, float]) -> None:
        super().__init__()
        self.name = name
        self.fields = fields


def parse_fields(raw: dict[str, str]) -> dict[str, float]:
    """The numbers typed in, or ValueError naming the first field that is not one."""
    fields: dict[str, float] = {}
    for key, label, positive in FIELDS:
        try:
            value = float(raw[key])
        except ValueError:
            raise ValueError(f"{label}: {raw[key]!r} is not a number") from None
        if not math.isfinite(value) or (positive and value <= 0):
            raise ValueError(f"{label}: {raw[key]!r} must be a finite"
                             f"{' positive' if positive else ''} number")
        fields[key] = value
    return fields


class ProfilesPane(Horizontal):
    BINDINGS: ClassVar[list[BindingType]] = [Binding("ctrl+s", "save", "save profile")]

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._profiles: dict[str, dict[str, Any]] = {}
        self._editing: str | None = None

    def compose(self) -> ComposeResult:
        table: DataTable = DataTable(id="profiles-table", cursor_type="row")
        table.add_columns("object", "marker", *COLUMNS)
        yield table
        with Vertical(id="profiles-form", classes="card"):
            yield Static("select an object", id="profiles-name")
            for key, label, _ in FIELDS:
                yield Label(label)
                yield Input(id=f"field-{key}", type="text", compact=True)
            yield Button("Save (ctrl+s)", id="profiles-save", variant="primary", compact=True)
            yield Static(id="profiles-message")
            yield Static(id="profiles-file")

    def show(self, snapshot: DaemonSnapshot) -> None:
        if snapshot.profiles == self._profiles:
            return
        self._profiles = dict(snapshot.profiles)
        table = self.query_one("#profiles-table", DataTable)
        table.clear()
        for name, profile in sorted(self._profiles.items()):
            table.add_row(name, shown(profile.get("marker_id")),
                          *(number(profile.get(key), 1) for key, _, _ in FIELDS), key=name)
        if self._editing is None and self._profiles:
            self._edit(sorted(self._profiles)[0])

    def _edit(self, name: str) -> None:
        self._editing = name
        profile = self._profiles.get(name, {})
        self.query_one("#profiles-name", Static).update(Text(name, style="bold"))
        self.query_one("#profiles-file", Static).update(Text(
            f"saved to {profile['file']}" if profile.get("file") else "", style="dim"))
        for key, _, _ in FIELDS:
            value = profile.get(key)
            self.query_one(f"#field-{key}", Input).value = "" if value is None else f"{value:g}"

    def on_data_table_row_highlighted(self, event: DataTable.RowHighlighted) -> None:
        if event.row_key is not None and event.row_key.value != self._editing:
            self._edit(str(event.row_key.value))

    def on_button_pressed(self, event: Button.Pressed) -> None:
        if event.button.id == "profiles-save":
            event.stop()
            self.save()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        self.save()

    def action_save(self) -> None:
        self.save()

    def save(self) -> None:
        if self._editing is None:
            return
        raw = {key: self.query_one(f"#field-{key}", Input).value for key, _, _ in FIELDS}
        try:
            fields = parse_fields(raw)
        except ValueError as error:
            self.report(str(error), ok=False)
            return
        saved = self._profiles.get(self._editing, {})
        changed = {key: value for key, value in fields.items() if saved.get(key) != value}
        if not changed:
            self.report("nothing changed", ok=True)
            return
        self.post_message(ProfileSave(self._editing, changed))

    def report(self, message: str, ok: bool) -> None:
        style = "green" if ok else "bold red"
        self.query_one("#profiles-message", Static).update(Text(message, style=style))
