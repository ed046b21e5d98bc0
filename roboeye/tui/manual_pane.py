"""Manual mode (Armlab's): jog one joint or the gripper by a small step within its limits, watch
the tip's position, record poses as teach waypoints and replay a recorded sequence."""

from __future__ import annotations

from typing import Any, ClassVar

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.message import Message
from textual.widgets import DataTable, Static

from roboeye.tui.confirm import TwoPress
from roboeye.tui.snapshot import DaemonSnapshot, number, vector

#: Jog step sizes in degrees, cycled with [ and ].
STEPS_DEG = (1.0, 2.0, 5.0, 10.0)


class JogRequest(Message):
    def __init__(self, joint: int | str, step_deg: float) -> None:
        super().__init__()
        self.joint = joint
        self.step_deg = step_deg


class TeachRequest(Message):
    """Record the arm's pose as the next waypoint of a taught sequence (a `teach` task), or
    run the sequence (`replay`)."""

    def __init__(self, kind: str, name: str) -> None:
        super().__init__()
        self.kind = kind
        self.name = name


def taught_waypoints(tasks: list[dict[str, Any]], name: str) -> int:
    """How many waypoints the daemon holds under `name`: the newest finished teach's count."""
    counts = [t["result"].get("waypoints", 0) for t in tasks
              if t.get("kind") == "teach" and t.get("state") == "done"
              and isinstance(t.get("result"), dict) and t["result"].get("name") == name]
    return int(counts[-1]) if counts else 0


class ManualPane(Horizontal):
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("plus,equals_sign,right", "jog(1)", "jog +"),
        Binding("minus,left", "jog(-1)", "jog -"),
        Binding("left_square_bracket", "step(-1)", "step -", show=False),
        Binding("right_square_bracket", "step(1)", "step +", show=False),
        Binding("r", "record", "record waypoint"),
        Binding("p", "replay", "replay"),
    ]

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.step_index = 0
        self.sequence_name = "teach-1"
        self.waypoints = 0
        self._joint_names: list[str] = []
        self._tasks: list[dict[str, Any]] = []
        self._replay = TwoPress()

    def compose(self) -> ComposeResult:
        table: DataTable = DataTable(id="manual-joints", cursor_type="row")
        table.add_columns("joint", "servo deg", "min", "max")
        yield table
        with Vertical(id="manual-side", classes="card"):
            yield Static(id="manual-pose")
            yield Static(id="manual-teach")

    @property
    def step_deg(self) -> float:
        return STEPS_DEG[self.step_index]

    def show(self, snapshot: DaemonSnapshot) -> None:
        arm, robot = snapshot.section("arm"), snapshot.section("robot")
        joints = [j for j in robot.get("joints") or [] if isinstance(j, dict)]
        servo = [float(v) for v in arm.get("servo_deg") or [] if isinstance(v, int | float)]
        table = self.query_one("#manual-joints", DataTable)
        names = [str(j.get("name", f"joint {i}")) for i, j in enumerate(joints)]
        if names != self._joint_names:
            self._joint_names = names
            table.clear()
            for i, joint in enumerate(joints):
                table.add_row(names[i], "-", number(joint.get("min_deg"), 0),
                              number(joint.get("max_deg"), 0), key=str(i))
        self._tasks = snapshot.tasks
        self.waypoints = taught_waypoints(snapshot.tasks, self.sequence_name)
        for i in range(min(len(servo), table.row_count)):
            table.update_cell(str(i), table.ordered_columns[1].key, number(servo[i], 1))
        self.query_one("#manual-pose", Static).update(Text.assemble(
            (snapshot.stale_note() + "\n" if snapshot.stale_note() else "", "bold yellow"),
            ("Tip ", "bold"), f"{vector(arm.get('ee_xyz_mm'))} mm (robot frame)\n",
            ("Servos ", "bold"), f"{vector(servo, 0)}\n",
            ("Step ", "bold"), f"{self.step_deg:g} deg  ([ ] change, +/- or arrows jog)"))
        self._show_teach()

    def _show_teach(self) -> None:
        self.query_one("#manual-teach", Static).update(Text.assemble(
            ("Teach ", "bold"), f"{self.sequence_name}: {self.waypoints} waypoints\n",
            "r records the pose (queue idle), p twice replays"))

    def _selected_joint(self) -> int | None:
        table = self.query_one("#manual-joints", DataTable)
        return table.cursor_row if table.row_count else None

    def action_jog(self, direction: int) -> None:
        joint = self._selected_joint()
        if joint is None:
            return
        name = self._joint_names[joint] if joint < len(self._joint_names) else ""
        target: int | str = "gripper" if name == "gripper" else joint
        self.post_message(JogRequest(target, direction * self.step_deg))

    def action_step(self, direction: int) -> None:
        self.step_index = min(max(self.step_index + direction, 0), len(STEPS_DEG) - 1)
        self.refresh_bindings()

    def action_record(self) -> None:
        """Only with the queue idle: a teach queued behind a task would record the pose that
        task leaves, not the one on screen."""
        busy = [t for t in self._tasks if t.get("state") in ("running", "queued", "interrupted")]
        if busy:
            task = busy[0]
            self.notify(f"not recorded: task {task.get('id')} ({task.get('kind')}) is "
                        f"{task.get('state')}, the pose would be the one after it; wait for "
                        "the queue to empty (or cancel it in Tasks)", severity="warning")
            return
        self.post_message(TeachRequest("teach", self.sequence_name))

    def action_replay(self) -> None:
        if not self._replay.confirmed():
            self.notify(f"press p again to replay {self.sequence_name} ({self.waypoints} "
                        "waypoints): the arm moves", severity="warning")
            return
        self.post_message(TeachRequest("replay", self.sequence_name))
