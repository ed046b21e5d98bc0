"""Camera: the latest annotated frame (the daemon draws the marker and block outlines) over
the whole pane, at the pane's resolution in half blocks (two pixel rows per cell), beside the
plan view (the planned tip path from above) when the terminal is wide enough for both."""

from __future__ import annotations

from typing import Any

from rich.text import Text
from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.widgets import Static

from roboeye.tui.plan_view import plan_text
from roboeye.tui.preview import decode_jpeg_b64, half_block_text
from roboeye.tui.snapshot import DaemonSnapshot, number

#: The widest frame the console asks for: beyond it a terminal has no more cells to show.
MAX_FRAME_WIDTH = 960
#: The plan view joins the frame at this many columns of terminal and more.
PLAN_BESIDE_COLS = 120


class CameraPane(Vertical):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._snapshot = DaemonSnapshot()
        self.chosen: str | None = None

    def compose(self) -> ComposeResult:
        yield Static("waiting for a camera frame", id="camera-caption")
        with Horizontal(id="camera-row"):
            yield Static(id="camera-image")
            yield Static(id="camera-plan")

    @property
    def wanted_width_px(self) -> int:
        """Two pixel columns per cell of the image: the console's downscale to one (a cell
        is one pixel wide, two high) averages them, for a sharper picture than the daemon's
        frame at exactly the cells' width."""
        return max(16, min(MAX_FRAME_WIDTH, 2 * self.query_one("#camera-image").size.width))

    def show(self, snapshot: DaemonSnapshot) -> None:
        self._snapshot = snapshot
        plan = self.query_one("#camera-plan", Static)
        plan.display = self.app.size.width >= PLAN_BESIDE_COLS
        if plan.display and plan.size.width:
            plan.update(plan_text(snapshot, self.chosen, plan.size.width, plan.size.height))

    def show_frame(self, reply: dict[str, Any]) -> None:
        image_widget = self.query_one("#camera-image", Static)
        caption = self.query_one("#camera-caption", Static)
        image = decode_jpeg_b64(str(reply.get("jpeg_b64", "")))
        if image is None:
            image_widget.update(Text("no camera frame", style="dim"))
            return
        cols, rows = max(image_widget.size.width, 8), max(image_widget.size.height, 4)
        text = half_block_text(image, cols, rows)
        shown_rows = len(text.plain.splitlines())
        caption.update(Text.assemble(
            ("Camera ", "bold"), f"frame at t={number(reply.get('t_s'), 1)} s, "
            f"{reply.get('width')}x{reply.get('height')} px shown in "
            f"{len(text.plain.splitlines()[0]) if shown_rows else 0}x{shown_rows} cells "
            "(half blocks); outlines: markers (ids) and blocks (colours)"))
        image_widget.update(text)
