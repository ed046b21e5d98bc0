"""The CLI fuzz harness: materialise generated bad files, run a command, judge the outcome.

A case is an argv whose items may be `In` (an input file of some kind: a valid seed file,
or a broken one) or `Out` (an output path: fresh, existing, a directory, a FIFO, a socket,
under a file). `run_case` builds them in a fresh directory, runs `roboeye.cli.main`
in-process (stdin empty, stdout and stderr captured, SIGALRM as the time bound) and checks
the rule: exit 0 or 2, every stderr line a `roboeye ...` message (no traceback, no warning),
no file changed outside the outputs, and after a failure no output (nor a staged temp file)
left behind. `STATS` counts the outcomes for docs/ROBUSTNESS.md.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import shutil
import signal
import socket
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from roboeye.calibration.camera_file import camera_opencv_bytes, load_camera

PROJECT_DIR = Path(__file__).resolve().parent.parent.parent
DATA_DIR = PROJECT_DIR / "tests" / "data"
#: Wall-clock bound of one in-process command (the slowest valid case renders one scene).
TIME_LIMIT_S = float(os.environ.get("ROBOEYE_FUZZ_TIME_LIMIT_S", "60"))

STATS: Counter[str] = Counter()


class Hang(BaseException):
    """Raised by SIGALRM when a command runs past TIME_LIMIT_S."""


@dataclass(frozen=True)
class In:
    """An input file: `seed` names a valid file (SEEDS), `kind` how it is broken."""

    seed: str
    kind: str = "valid"
    detail: str = ""  # the token a "number" mutation puts in, the index it replaces

    @property
    def is_bad(self) -> bool:
        return self.kind in BAD_KINDS or self.kind == "implausible"


@dataclass(frozen=True)
class Out:
    """An output path; `kind` is what is already there, `name` its file name."""

    name: str
    kind: str = "fresh"
    dir_ok: bool = False  # the command takes a folder here (markers print)

    @property
    def is_bad(self) -> bool:
        return self.kind in ("fifo", "socket", "under-file") or (
            self.kind == "dir" and not self.dir_ok)


@dataclass(frozen=True)
class CalibrationDir:
    """A calibration directory holding camera.yaml and extrinsics.yaml, each an `In`."""

    camera: In
    extrinsics: In


@dataclass
class Case:
    argv: list[object]
    bad: bool  # some argument is surely invalid: the command must exit 2
    stdin: bytes = b""


@dataclass
class Outcome:
    status: int | None
    out: str
    err: str
    seconds: float
    problems: list[str] = field(default_factory=list)


# ------------------------------------------------------------------------------ seeds
def _camera_text() -> bytes:
    return (DATA_DIR / "rendered-sample" / "camera.yaml").read_bytes()


def _small_camera_yaml() -> bytes:
    return b"""image_width: 160
image_height: 120
camera_name: small
camera_matrix: {rows: 3, cols: 3, data: [150.0, 0.0, 80.0, 0.0, 150.0, 60.0, 0.0, 0.0, 1.0]}
distortion_model: plumb_bob
distortion_coefficients: {rows: 1, cols: 5, data: [0.01, -0.02, 0.0, 0.0, 0.0]}
"""


def _extrinsics_yaml() -> bytes:
    from roboeye.calibration.calibration_dir import extrinsics_to_dict
    from roboeye.calibration.extrinsics import Extrinsics

    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[2, 3] = 0.8
    import yaml

    doc = extrinsics_to_dict(Extrinsics(T, 0.3, 40, 1920, 1080, "fuzz seed"))
    return yaml.safe_dump(doc, sort_keys=False).encode()


def _observations_json() -> bytes:
    poses = [
        {"servo_deg": [90 + i, 80, 100, 90, 90],
         "corners_px": [[800 + i, 400], [840 + i, 400], [840 + i, 440], [800 + i, 440]]}
        for i in range(6)
    ]
    doc = {"mount": "fixed", "marker": {"dictionary": "DICT_4X4_50", "id": 7, "length_mm": 40},
           "poses": poses}
    return json.dumps(doc).encode()


def _detection_lines() -> bytes:
    lines = []
    for i in range(4):
        marker = {"id": 3, "corners": [[100, 100], [140, 100], [140, 140], [100, 140]],
                  "rvec": [0.1, 0.2 + i * 0.01, 0.0], "tvec": [0.01, 0.02, 0.5 + i * 0.001],
                  "reprojection_error_px": 0.2}
        lines.append(json.dumps({"t": i / 30, "image": f"f{i}.png", "markers": [marker]}))
    return ("\n".join(lines) + "\n").encode()


def _layout_toml() -> bytes:
    from ..calibration.test_extrinsics import LAYOUT

    return LAYOUT.encode()


def _dictionary_json() -> bytes:
    rows = [["0110", "1001", "1011", "0010"], ["1100", "0011", "0101", "1110"]]
    return json.dumps({"name": "fuzz", "marker_size": 4, "markers": rows}).encode()


def _png(width: int, height: int) -> bytes:
    import cv2

    rng = np.random.default_rng(width * 7 + height)
    ok, data = cv2.imencode(".png", rng.integers(0, 255, (height, width, 3), dtype=np.uint8))
    assert ok
    return data.tobytes()


def _downscaled_scene(factor: int) -> bytes:
    import cv2

    image = cv2.imread(str(DATA_DIR / "rendered-sample/rendered-sample_00.jpg"))
    small = cv2.resize(image, (image.shape[1] // factor, image.shape[0] // factor),
                       interpolation=cv2.INTER_AREA)
    ok, data = cv2.imencode(".png", small)
    assert ok
    return data.tobytes()


def _depth_png() -> bytes:
    import cv2

    ok, data = cv2.imencode(".png", np.full((48, 64), 800, dtype=np.uint16))
    assert ok
    return data.tobytes()


def _depth_npy() -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, np.full((1080, 1920), 0.8))
    return buffer.getvalue()


def _opencv_camera() -> bytes:
    return camera_opencv_bytes(load_camera(DATA_DIR / "rendered-sample" / "camera.yaml"))


def _daemon_config() -> bytes:
    """The example of docs/CONFIG.md (its calibration folder does not exist here)."""
    text = (PROJECT_DIR / "docs/CONFIG.md").read_text()
    return text.split("```toml\n", 1)[1].split("```", 1)[0].encode()


#: name -> (file name, bytes) of each valid seed file.
SEEDS = {
    "daemon-config": ("roboeye.toml", _daemon_config),
    "tasks": ("tasks.toml", lambda: b'[[tasks]]\nkind = "sort"\nby = "marker"\n'
                                    b'[[tasks]]\nkind = "home"\n'),
    "camera": ("camera.yaml", _camera_text),
    "camera-opencv": ("camera_cv.yaml", _opencv_camera),
    "camera-small": ("tiny.yaml", _small_camera_yaml),
    "extrinsics": ("extrinsics.yaml", _extrinsics_yaml),
    "observations": ("observations.json", _observations_json),
    "lines": ("detections.jsonl", _detection_lines),
    "layout": ("layout.toml", _layout_toml),
    "dictionary": ("dictionary.json", _dictionary_json),
    "colours": ("colours.toml", lambda: (PROJECT_DIR / "profiles/colours/default.toml")
                .read_bytes()),
    "robot": ("robot.toml", lambda: (PROJECT_DIR / "profiles/robots/braccio.toml").read_bytes()),
    "objects": ("objects.toml", lambda: (PROJECT_DIR / "profiles/objects/blocks.toml")
                .read_bytes()),
    "scene": ("scene.jpg", lambda: (DATA_DIR / "rendered-sample/rendered-sample_00.jpg")
              .read_bytes()),
    "scene-small": ("scene_small.png", lambda: _downscaled_scene(4)),
    "png-small": ("small.png", lambda: _png(64, 48)),
    "png-1x1": ("one.png", lambda: _png(1, 1)),
    "depth-png": ("depth.png", _depth_png),
    "depth-npy": ("depth.npy", _depth_npy),
}
_SEED_CACHE: dict[str, bytes] = {}
IMAGE_SEEDS = ("scene", "scene-small", "png-small", "png-1x1", "depth-png")

def _replaced(seed: str, old: str, new: str) -> bytes:
    data = seed_bytes(seed)
    assert old.encode() in data, (seed, old)
    return data.replace(old.encode(), new.encode(), 1)


def _camera_with(seed: str, row: int, column: int, value: float) -> bytes:
    from roboeye.calibration.camera_file import camera_ros_bytes
    from roboeye.camera_model import CameraModel

    path = Path(tempfile.mkdtemp()) / SEEDS[seed][0]
    path.write_bytes(seed_bytes(seed))
    camera = load_camera(path)
    shutil.rmtree(path.parent)
    K = camera.K.copy()
    K[row, column] = value
    model = CameraModel(camera.width, camera.height, K, camera.dist, camera.distortion_model)
    return (camera_opencv_bytes if seed == "camera-opencv" else camera_ros_bytes)(model)


def _extrinsics_with(row: int, value: float) -> bytes:
    import yaml

    doc = yaml.safe_load(seed_bytes("extrinsics"))
    doc["T_cam_world"][row][3] = value
    return yaml.safe_dump(doc, sort_keys=False).encode()


def _depth_with(value: float) -> bytes:
    depth = np.full((1080, 1920), 0.8)
    depth[500:600, 900:1000] = value
    buffer = io.BytesIO()
    np.save(buffer, depth)
    return buffer.getvalue()


_EXTRA_MARKER = "\n[[markers]]\nid = 9\nlength_mm = 60\nposition_mm = [{}]\n"
#: Seed -> files whose values no real device has (issue 20): each must give exit 2.
IMPLAUSIBLE = {
    "robot": [lambda: _replaced("robot", "a_mm = 125", "a_mm = 1e6"),  # a link of a km
              lambda: _replaced("robot", "limits_deg = [-75, 75]", "limits_deg = [10, 10]"),
              lambda: _replaced("robot", "max_keypoints = 170", "max_keypoints = 5000000"),
              lambda: _replaced("robot", "servo_step_deg = 1 ", "servo_step_deg = 2e6 "),
              lambda: _replaced("robot", "alpha_deg = 90", "alpha_deg = 1e7")],
    "objects": [lambda: _replaced("objects", "grasp_width_mm = 38", "grasp_width_mm = 4e6")],
    **{seed: [lambda seed=seed: _camera_with(seed, 0, 0, 1.0),  # a focal length of a pixel
              lambda seed=seed: _camera_with(seed, 1, 1, 1e7),  # 10^7 px: > 100 x any side
              lambda seed=seed: _camera_with(seed, 0, 1, 1e4)]
       for seed in ("camera", "camera-opencv", "camera-small")},
    "layout": [lambda: seed_bytes("layout") + _EXTRA_MARKER.format("0, 0, 0").encode(),
               lambda: seed_bytes("layout") + _EXTRA_MARKER.format("1e300, 0, 0").encode(),
               lambda: _replaced("layout", "id = 3", "id = 50"),
               lambda: _replaced("layout", "rpy_deg = [0, 0, 90]", "rpy_deg = [0, 0, 4e6]")],
    "extrinsics": [lambda: _extrinsics_with(2, -0.8),  # the table behind the camera
                   lambda: _extrinsics_with(0, 1e300)],
    "lines": [lambda: _replaced("lines", '"t": 0.0', '"t": -5.0'),
              lambda: _replaced("lines", '"id": 3', '"id": 99999'),
              lambda: _replaced("lines", "0.5]", "-0.5]"),
              lambda: _replaced("lines", "[100, 100], [140, 100]", "[100, 100], [1e300, 100]")],
    "depth-npy": [lambda: _depth_with(float("nan")), lambda: _depth_with(-0.5),
                  lambda: _depth_with(float("inf"))],
}

#: Broken kinds of an input (each must give exit 2), and the others.
BAD_KINDS = ("missing", "empty", "truncated", "dir", "fifo", "socket", "not-utf8",
             "huge-line", "deep", "huge-int", "mislabelled", "under-file")
OTHER_KINDS = ("valid", "number", "symlink")
#: Tokens a "number" mutation puts in place of one number of a text file.
NUMBER_TOKENS = ("nan", ".nan", "NaN", "inf", ".inf", "-Infinity", "1e308", "1.0e+400", "-1",
                 "0", "1e-300", "99999999999999999999999", "9" * 5000, '"x"', "[]", "{}",
                 "null", "true")
_NUMBER = re.compile(rb"(?<![\w.])-?\d+(\.\d+)?([eE][-+]?\d+)?(?![\w.])")


def seed_bytes(seed: str) -> bytes:
    if seed not in _SEED_CACHE:
        _SEED_CACHE[seed] = SEEDS[seed][1]()
    return _SEED_CACHE[seed]


def _mutate_number(data: bytes, detail: str) -> bytes:
    token, _, index = detail.partition("@")
    numbers = list(_NUMBER.finditer(data))
    if not numbers:
        return data + token.encode()
    match = numbers[int(index or 0) % len(numbers)]
    return data[: match.start()] + token.encode() + data[match.end():]


def make_input(base: Path, spec: In, serial: int) -> Path:
    name, _ = SEEDS[spec.seed]
    folder = base / "in" / str(serial)
    folder.mkdir(parents=True)
    path = folder / name
    data = seed_bytes(spec.seed)
    kind = spec.kind
    if kind == "missing":
        return path
    if kind == "dir":
        path.mkdir()
    elif kind == "fifo":
        os.mkfifo(path)
    elif kind == "socket":
        _bind_socket(path)
    elif kind == "under-file":
        path.write_bytes(data)
        return path / name
    elif kind == "symlink":
        target = folder / f"target-{name}"
        target.write_bytes(data)
        path.symlink_to(target)
    else:
        path.write_bytes(_content(kind, data, spec.detail, spec.seed))
    return path


def _content(kind: str, data: bytes, detail: str, seed: str) -> bytes:
    if kind == "empty":
        return b""
    if kind == "truncated":
        return data[: max(1, len(data) // 2)]
    if kind == "not-utf8":
        return b"\xff\xfe\x00" + data[:50] + b"\x80\x81"
    if kind == "huge-line":
        return b"a" * (3 * 1024 * 1024)
    if kind == "deep":
        opener, closer = (b"[", b"]") if seed in ("observations", "lines", "dictionary") else (
            (b"x = [", b"]") if seed.endswith(("colours", "robot", "objects", "layout"))
            else (b"a: [", b"]"))
        return opener + b"[" * 100_000 + b"]" * 100_000 + closer
    if kind == "huge-int":
        return _mutate_number(data, "9" * 5000)
    if kind == "mislabelled":
        other = "png-small" if seed not in IMAGE_SEEDS else "camera"
        return seed_bytes(other)
    if kind == "number":
        return _mutate_number(data, detail)
    if kind == "implausible":
        choices = IMPLAUSIBLE[seed]
        return choices[int(detail or 0) % len(choices)]()
    return data


_SOCKETS: list[socket.socket] = []


def _bind_socket(path: Path) -> None:
    server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    server.bind(str(path))
    _SOCKETS.append(server)


def make_output(base: Path, spec: Out, serial: int) -> Path:
    folder = base / "out" / str(serial)
    folder.mkdir(parents=True)
    path = folder / spec.name
    if spec.kind == "existing":
        path.write_bytes(b"old contents\n")
        path.chmod(0o640)
    elif spec.kind == "dir":
        path.mkdir()
    elif spec.kind == "fifo":
        os.mkfifo(path)
    elif spec.kind == "socket":
        _bind_socket(path)
    elif spec.kind == "under-file":
        path.write_bytes(b"a file, not a folder\n")
        return path / "inner" / spec.name
    return path


# ------------------------------------------------------------------------------ running
def snapshot(root: Path) -> dict[str, tuple[int, int, int]]:
    """(mode, size, mtime_ns) of everything under root, symlinks not followed."""
    found = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            path = os.path.join(dirpath, name)
            info = os.lstat(path)
            found[path] = (info.st_mode, info.st_size, info.st_mtime_ns)
    return found


def _on_alarm(_signum: int, _frame: object) -> None:
    raise Hang


@contextlib.contextmanager
def _time_limit(seconds: float):
    previous = signal.signal(signal.SIGALRM, _on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def _stdin(data: bytes) -> io.TextIOWrapper:
    return io.TextIOWrapper(io.BytesIO(data), encoding="utf-8")


@contextlib.contextmanager
def fuzz_workspace():
    """A fresh directory with its own copy of profiles/ (ROBOEYE_PROFILES_DIR), so a
    command that writes a profile never touches the repository's."""
    with tempfile.TemporaryDirectory(prefix="roboeye-fuzz-") as tmp:
        base = Path(tmp)
        profiles = base / "profiles"
        shutil.copytree(PROJECT_DIR / "profiles", profiles)
        old = os.environ.get("ROBOEYE_PROFILES_DIR")
        os.environ["ROBOEYE_PROFILES_DIR"] = str(profiles)
        try:
            yield base
        finally:
            if old is None:
                del os.environ["ROBOEYE_PROFILES_DIR"]
            else:
                os.environ["ROBOEYE_PROFILES_DIR"] = old
            for server in _SOCKETS:
                server.close()
            _SOCKETS.clear()


def materialise(base: Path, case: Case) -> tuple[list[str], list[Path]]:
    argv: list[str] = []
    outputs: list[Path] = []
    for serial, item in enumerate(case.argv):
        if isinstance(item, In):
            argv.append(str(make_input(base, item, serial)))
        elif isinstance(item, CalibrationDir):
            folder = base / "in" / f"{serial}-calibration"
            folder.mkdir(parents=True)
            for offset, part in enumerate((item.camera, item.extrinsics)):
                (folder / SEEDS[part.seed][0]).symlink_to(
                    make_input(base, part, serial * 100 + offset + 1000))
            argv.append(str(folder))
        elif isinstance(item, Out):
            path = make_output(base, item, serial)
            outputs.append(path)
            argv.append(str(path))
        else:
            argv.append(str(item))
    return argv, outputs


def run_in_process(argv: list[str], stdin: bytes = b"") -> tuple[int | None, str, str, float]:
    from roboeye.cli import main

    out, err = io.StringIO(), io.StringIO()
    start = time.monotonic()
    status: int | None
    old_stdin = sys.stdin
    sys.stdin = _stdin(stdin)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
                _time_limit(TIME_LIMIT_S):
            status = main(argv)
    except Hang:
        status = None
        err.write("HANG\n")
    except SystemExit as stop:
        status = stop.code if isinstance(stop.code, int) else -1
    except BaseException as error:
        import traceback

        status = -1
        err.write("".join(traceback.format_exception(error)))
    finally:
        sys.stdin = old_stdin
    return status, out.getvalue(), err.getvalue(), time.monotonic() - start


def judge(case: Case, status: int | None, err: str, before: dict, after: dict,
          outputs: list[Path], outputs_before: dict) -> list[str]:
    """The rule's violations (an empty list when the command behaved)."""
    problems = []
    if status is None:
        problems.append("hang")
    elif status not in (0, 2):
        problems.append(f"exit status {status}")
    if "Traceback" in err:
        problems.append("traceback")
    stray = [line for line in err.splitlines() if line and not line.startswith("roboeye")]
    if stray and "Traceback" not in err:
        problems.append(f"stderr line not a roboeye message: {stray[0][:120]!r}")
    if case.bad and status == 0:
        problems.append("invalid input accepted with exit 0")
    output_roots = [str(p) for p in outputs] + [str(p.parent) for p in outputs]
    changed = [
        path for path in set(before) | set(after)
        if before.get(path) != after.get(path)
        and not any(path == root or path.startswith(root + os.sep) for root in output_roots)
    ]
    if changed:
        problems.append(f"written outside the outputs: {sorted(changed)[:3]}")
    if status != 0:
        for path in outputs:
            for name, state in _tree(path.parent).items():
                if outputs_before.get(name) != state:
                    problems.append(f"partial output after a failure: {name}")
                    break
    return problems


def _tree(folder: Path) -> dict[str, tuple[int, int, int]]:
    return snapshot(folder) if folder.is_dir() else {}


def run_case(case: Case) -> Outcome:
    """Run one generated case in a fresh workspace and judge it."""
    with fuzz_workspace() as base:
        argv, outputs = materialise(base, case)
        outputs_before = {}
        for path in outputs:
            outputs_before.update(_tree(path.parent))
        before = snapshot(base)
        status, out, err, seconds = run_in_process(argv, case.stdin)
        after = snapshot(base)
        problems = judge(case, status, err, before, after, outputs, outputs_before)
    count(status, err, problems)
    return Outcome(status, out, err, seconds, problems)


def count(status: int | None, err: str, problems: list[str]) -> None:
    STATS["inputs tried"] += 1
    if status == 2 and not problems:
        STATS["clear errors (exit 2)"] += 1
    if status == 0 and not problems:
        STATS["accepted (exit 0)"] += 1
    if status in (130, 143) and not problems:
        STATS["interrupted (130/143)"] += 1
    if "Traceback" in err:
        STATS["tracebacks"] += 1
    if status is None:
        STATS["hangs"] += 1
    if any(p.startswith("partial output") for p in problems):
        STATS["partial outputs"] += 1
    if any(p.startswith("written outside") for p in problems):
        STATS["written outside the outputs"] += 1
    if any(p.startswith("invalid input accepted") for p in problems):
        STATS["invalid accepted"] += 1
