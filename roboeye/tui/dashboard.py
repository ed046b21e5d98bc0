"""Dashboard: FSM state and its recent transitions, link and camera health, the current task,
and the daemon's own tasks (rate, latency, errors, restarts)."""

from __future__ import annotations

from rich.table import Table
from rich.text import Text
from textual.app import ComposeResult
from textual.containers import Horizontal, VerticalScroll
from textual.widgets import ProgressBar, Static

from roboeye.tui.snapshot import DaemonSnapshot, number, shown

#: How many FSM transitions the dashboard lists, newest first.
TRANSITIONS_SHOWN = 4


def short_state(name: object) -> str:
    """KEYPOINTS_TRAJECTORY -> KEYPOINTS: a transition fits one line at 80 columns."""
    return str(name or "?").removesuffix("_TRAJECTORY")


def stale_line(snapshot: DaemonSnapshot) -> Text:
    """The first line of a card while the daemon is down: what follows is the last known."""
    note = snapshot.stale_note()
    return Text(note + "\n", style="bold yellow") if note else Text()


def fsm_text(snapshot: DaemonSnapshot) -> Text:
    fsm = snapshot.section("fsm")
    text = stale_line(snapshot)
    text.append_text(Text.assemble(("FSM  ", "bold"),
                                   (str(fsm.get("state", "?")), "bold reverse"), "\n"))
    transitions = fsm.get("transitions") or []
    if not transitions:
        text.append("no transitions yet\n", style="dim")
    for item in list(reversed(transitions))[:TRANSITIONS_SHOWN]:
        acked = item.get("acked")
        mark = ("ack", "green") if acked else ("evt", "yellow") if acked is None else ("NAK", "red")
        text.append(f"{number(item.get('t_s'), 1):>7}s {short_state(item.get('from'))}>"
                    f"{short_state(item.get('to'))} ")
        text.append(*mark)
        text.append("\n")
    return text


def link_camera_text(snapshot: DaemonSnapshot) -> Text:
    link, camera = snapshot.section("link"), snapshot.section("camera")
    arm = snapshot.section("arm")
    up = link.get("connected")
    text = stale_line(snapshot)
    text.append_text(Text.assemble(
        ("Link  ", "bold"), (f"{shown(link.get('port'))}  ", ""),
        ("connected" if up else "DOWN", "green" if up else "bold red"), "\n"))
    text.append(f"rtt {number(link.get('rtt_ms'), 1, ' ms')}  "
                f"retx {shown(link.get('retransmissions'))}  resets {shown(link.get('resets'))}"
                f"  reconnects {shown(link.get('reconnects'))}\n")
    text.append("Camera  ", style="bold")
    text.append(f"{shown(camera.get('source'))}  {number(camera.get('fps'), 1, ' fps')}  dropped "
                f"{shown(camera.get('dropped'))}  frame->track p95 "
                f"{number(camera.get('frame_to_track_ms_p95'), 0, ' ms')}\n")
    text.append("Arm  ", style="bold")
    moving = "moving" if arm.get("moving") else "still"
    text.append(f"{moving}  tip {' '.join(number(v, 0) for v in arm.get('ee_xyz_mm') or [])} mm\n")
    return text


def task_text(snapshot: DaemonSnapshot) -> tuple[Text, float | None]:
    task = snapshot.status.get("task")
    if not isinstance(task, dict):
        return Text("Task  idle", style="dim"), None
    text = Text.assemble(("Task  ", "bold"), f"#{shown(task.get('id'))} {shown(task.get('kind'))} "
                         f"{task.get('state') or ''}  {task.get('step') or ''}")
    progress = task.get("progress")
    return text, float(progress) if isinstance(progress, int | float) else None


def health_table(snapshot: DaemonSnapshot) -> Table:
    table = Table("daemon task", "rate", "latency", "errors", "restarts", box=None, expand=True,
                  header_style="bold")
    for name, item in sorted(snapshot.section("health").items()):
        item = item if isinstance(item, dict) else {}
        errors = item.get("errors", 0) or 0
        table.add_row(name, number(item.get("rate_hz"), 1, " Hz"),
                      number(item.get("latency_ms"), 1, " ms"),
                      Text(str(errors), style="red" if errors else ""),
                      shown(item.get("restarts")))
    return table


class Dashboard(VerticalScroll):
    """Scrolls when the terminal is too short for every card (80x24 with a task running)."""

    def compose(self) -> ComposeResult:
        with Horizontal(id="dash-top"):
            yield Static(id="dash-fsm", classes="card")
            yield Static(id="dash-link", classes="card")
        with Horizontal(id="dash-task-row"):
            yield Static(id="dash-task")
            yield ProgressBar(total=1.0, show_eta=False, id="dash-progress")
        yield Static(id="dash-health", classes="card")

    def show(self, snapshot: DaemonSnapshot) -> None:
        self.query_one("#dash-fsm", Static).update(fsm_text(snapshot))
        self.query_one("#dash-link", Static).update(link_camera_text(snapshot))
        text, progress = task_text(snapshot)
        self.query_one("#dash-task", Static).update(text)
        bar = self.query_one("#dash-progress", ProgressBar)
        bar.display = progress is not None
        if progress is not None:
            bar.update(progress=min(max(progress, 0.0), 1.0))
        self.query_one("#dash-health", Static).update(health_table(snapshot))
