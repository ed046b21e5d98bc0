"""The plan the arm follows, seen from above before it moves: the planned tip path of the
running task (or of the last one that planned), its targets, the places and the objects, in
the world frame, drawn as terminal half blocks (roboeye.tui.preview)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from rich.text import Text

from roboeye.tui.preview import half_block_text
from roboeye.tui.snapshot import DaemonSnapshot, vector

#: BGR of the plan's parts.
PATH_BGR, TARGET_BGR, PLACE_BGR, OBJECT_BGR, CHOSEN_BGR = (
    (0, 220, 255), (255, 255, 0), (90, 90, 90), (230, 230, 230), (0, 0, 255))
LEGEND = "from above: yellow tip path, cyan + target, grey places, red the chosen object"
#: The legend shows in a view at least this tall.
LEGEND_ROWS = 12


@dataclass
class Plan:
    """The planned tip paths (world frame, mm) of one task, object by object."""

    task_id: Any
    kind: str
    state: str
    paths_mm: list[list[list[float]]] = field(default_factory=list)
    targets_mm: list[list[float]] = field(default_factory=list)
    grasps_mm: list[list[float]] = field(default_factory=list)  # robot frame

    def caption(self) -> str:
        when = "runs" if self.state == "running" else f"was {self.state}"
        grasp = f", grasp {vector(self.grasps_mm[-1], 0)} mm" if self.grasps_mm else ""
        return f"plan of task {self.task_id} ({self.kind}, {when}){grasp}"


def _points(value: Any) -> list[list[float]]:
    if not isinstance(value, list):
        return []
    return [[float(v) for v in p[:3]] for p in value
            if isinstance(p, list) and len(p) >= 2
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in p[:3])]


def task_plan(task: dict[str, Any]) -> Plan | None:
    """The plan a task's (partial or final) result carries, if any."""
    result = task.get("result")
    objects = result.get("objects") if isinstance(result, dict) else None
    plan = Plan(task.get("id"), str(task.get("kind")), str(task.get("state")))
    for item in objects if isinstance(objects, list) else []:
        if not isinstance(item, dict):
            continue
        path = _points(item.get("path_world_mm"))
        if path:
            plan.paths_mm.append(path)
        plan.targets_mm += _points([item.get("target_world_mm")])
        plan.grasps_mm += _points([item.get("planned_grasp_mm")])
    return plan if plan.paths_mm else None


def current_plan(snapshot: DaemonSnapshot) -> Plan | None:
    """The running task's plan (None until it has planned: an older plan is not its plan);
    while idle, the newest task's that planned."""
    running = snapshot.status.get("task")
    if isinstance(running, dict):
        task = next((t for t in snapshot.tasks if t.get("id") == running.get("id")), None)
        return None if task is None else task_plan(task)
    plans = (task_plan(t) for t in reversed(snapshot.tasks))
    return next((p for p in plans if p is not None), None)


def plan_image(snapshot: DaemonSnapshot, plan: Plan | None, chosen: str | None,
               width_px: int, height_px: int) -> np.ndarray:
    """A top view (world x to the right, y up) of the places, objects and plan."""
    places = [list(map(float, xyz[:2])) for xyz in (snapshot.status.get("places") or {}).values()
              if isinstance(xyz, list) and len(xyz) >= 2]
    objects = [(o.get("key"), o["world_xyz_mm"][:2]) for o in snapshot.objects
               if isinstance(o, dict) and len(_points([o.get("world_xyz_mm")])) == 1]
    paths = plan.paths_mm if plan else []
    targets = plan.targets_mm if plan else []
    everything = [*places, *(xy for _, xy in objects), *(p[:2] for path in paths for p in path),
                  *(t[:2] for t in targets)]
    image = np.zeros((height_px, width_px, 3), np.uint8)
    if not everything:
        return image
    xy = np.array(everything, float)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    span = max(float((hi - lo).max()), 1.0) * 1.15
    scale = min(width_px, height_px) / span
    centre = (lo + hi) / 2

    def px(p: list[float]) -> tuple[int, int]:
        return (round(width_px / 2 + (p[0] - centre[0]) * scale),
                round(height_px / 2 - (p[1] - centre[1]) * scale))

    r = max(1, min(width_px, height_px) // 40)
    for place in places:
        cv2.rectangle(image, np.subtract(px(place), r * 2), np.add(px(place), r * 2), PLACE_BGR)
    for key, point in objects:
        colour = CHOSEN_BGR if key == chosen else OBJECT_BGR
        cv2.circle(image, px(point), r + (1 if key == chosen else 0), colour, -1)
    for path in paths:
        cv2.polylines(image, [np.array([px(p) for p in path], np.int32)], False, PATH_BGR, 1)
    for target in targets:
        cv2.drawMarker(image, px(target), TARGET_BGR, cv2.MARKER_CROSS, 3 * r, 1)
    return image


def plan_text(snapshot: DaemonSnapshot, chosen: str | None, cols: int, rows: int) -> Text:
    """The top view in cols x rows cells, under a one-line caption."""
    plan = current_plan(snapshot)
    caption = Text(plan.caption() if plan else "no planned path yet: a task's plan shows "
                   "here before its first motion", style="bold" if plan else "dim")
    caption.append("\n")
    if rows >= LEGEND_ROWS:
        caption.append(LEGEND + "\n", style="dim")
    used = len(caption.plain.splitlines())
    if rows - used < 2 or cols < 8:
        return caption
    image = plan_image(snapshot, plan, chosen, cols, 2 * (rows - used))
    caption.append_text(half_block_text(image, cols, rows - used))
    return caption
