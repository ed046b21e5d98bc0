"""Task tables (from a TOML task file or the API's tasks_add), checked before they are queued.

A task is a table with `kind` and its fields (docs/API.md "Task kinds"); a bad one raises a
`TaskError` naming the file, the task's index, the field and what was expected.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from roboeye.calibration.robot_camera import MIN_POSES
from roboeye.errors import UserError

KINDS = ("home", "move_to", "pick_and_place", "sort", "stack", "teach", "replay", "calibrate")
#: A calibrate task's poses: enough for the hand-eye solve, few enough to finish in minutes.
CALIBRATE_POSES = (MIN_POSES, 60)
#: Its marker's edge (mm): a print that fits a gripper.
CALIBRATE_MARKER_MM = (5.0, 200.0)
_FIELDS: dict[str, set[str]] = {
    "home": set(),
    "move_to": {"marker_id", "place", "xyz_mm"},
    "pick_and_place": {"marker_id", "block_class", "colour", "place", "to_marker_id", "xyz_mm"},
    "sort": {"by"},
    "stack": {"place", "colours"},
    "teach": {"name"},
    "replay": {"name"},
    "calibrate": {"poses", "marker_id", "marker_length_mm"},
}


class TaskError(UserError):
    """A task file or a task table is malformed."""


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _check_xyz(where: str, value: Any) -> None:
    if (not isinstance(value, list) or len(value) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise TaskError(f"{where}: field 'xyz_mm' = {value!r}: expected [x, y, z] in mm")


def _one_of(where: str, task: dict[str, Any], names: tuple[str, ...]) -> str:
    present = [n for n in names if n in task]
    if len(present) != 1:
        raise TaskError(f"{where}: expected exactly one of {', '.join(names)}, got "
                        f"{', '.join(present) or 'none'}")
    return present[0]


def check_task(task: Any, where: str, places: dict[str, Any] | None = None) -> dict[str, Any]:
    """The task table, validated (a copy); `places` are the configured named places."""
    if not isinstance(task, dict):
        raise TaskError(f"{where}: expected a table with 'kind', got {type(task).__name__}")
    kind = task.get("kind")
    if kind not in KINDS:
        raise TaskError(f"{where}: field 'kind' = {kind!r}: expected one of {', '.join(KINDS)}")
    extra = sorted(set(task) - _FIELDS[kind] - {"kind"})
    if extra:
        raise TaskError(f"{where}: field '{extra[0]}': not a field of kind {kind} (expected "
                        f"{', '.join(sorted(_FIELDS[kind])) or 'no fields'})")
    for key in ("marker_id", "to_marker_id"):
        if key in task and (not _is_int(task[key]) or task[key] < 0):
            raise TaskError(f"{where}: field '{key}' = {task[key]!r}: expected an integer >= 0")
    for key in ("block_class", "colour", "name", "place"):
        if key in task and (not isinstance(task[key], str) or not task[key]):
            raise TaskError(f"{where}: field '{key}' = {task[key]!r}: expected a non-empty string")
    if "xyz_mm" in task:
        _check_xyz(where, task["xyz_mm"])
    if "place" in task and places is not None and task["place"] not in places:
        raise TaskError(f"{where}: field 'place' = {task['place']!r}: expected one of the "
                        f"configured places ({', '.join(sorted(places)) or 'none'})")
    if kind == "move_to":
        _one_of(where, task, ("marker_id", "place", "xyz_mm"))
    elif kind == "pick_and_place":
        _one_of(where, task, ("marker_id", "block_class", "colour"))
        _one_of(where, task, ("place", "to_marker_id", "xyz_mm"))
    elif kind == "sort":
        if task.get("by") not in ("marker", "colour"):
            raise TaskError(f"{where}: field 'by' = {task.get('by')!r}: expected \"marker\" or "
                            "\"colour\"")
    elif kind == "stack":
        if "place" not in task:
            raise TaskError(f"{where}: field 'place' is missing (where the stack goes)")
        colours = task.get("colours", [])
        if not isinstance(colours, list) or not all(isinstance(c, str) for c in colours):
            raise TaskError(f"{where}: field 'colours' = {colours!r}: expected a list of names")
    elif kind in ("teach", "replay") and "name" not in task:
            raise TaskError(f"{where}: field 'name' is missing (the taught sequence's name)")
    elif kind == "calibrate":
        _check_calibrate(where, task)
    return dict(task)


def _check_calibrate(where: str, task: dict[str, Any]) -> None:
    low, high = CALIBRATE_POSES
    poses = task.get("poses", low)
    if not _is_int(poses) or not low <= poses <= high:
        raise TaskError(f"{where}: field 'poses' = {poses!r}: expected an integer {low}..{high}")
    low_mm, high_mm = CALIBRATE_MARKER_MM
    length = task.get("marker_length_mm", low_mm)
    if (not isinstance(length, (int, float)) or isinstance(length, bool)
            or not low_mm <= length <= high_mm):
        raise TaskError(f"{where}: field 'marker_length_mm' = {length!r}: expected a number "
                        f"{low_mm:g}..{high_mm:g} (the marker's black edge in mm)")


def check_tasks(tasks: Any, where: str, places: dict[str, Any] | None = None) -> list[dict]:
    if not isinstance(tasks, list) or not tasks:
        raise TaskError(f"{where}: expected a non-empty list of [[tasks]] tables")
    return [check_task(t, f"{where}: tasks[{i}]", places) for i, t in enumerate(tasks)]


def load_task_file(path: str | Path, places: dict[str, Any] | None = None) -> list[dict]:
    from roboeye.daemon.config import read_toml

    file = Path(path)
    doc = read_toml(file, TaskError, "task file")
    extra = sorted(set(doc) - {"tasks"})
    if extra:
        raise TaskError(f"{file}: key '{extra[0]}': unknown (expected [[tasks]] tables)")
    return check_tasks(doc.get("tasks"), str(file), places)
