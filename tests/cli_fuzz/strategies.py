"""Hypothesis strategies of bad (and some good) command lines, one per subcommand.

Each strategy draws a `Case`: argv items are strings, `In` files or `Out` paths. An argument
drawn from its bad set marks the case `bad` (the command must then exit 2); valid values are
kept small, so a case that is accepted does little work (a time bound is a test, not a
benchmark).
"""

from __future__ import annotations

from hypothesis import strategies as st

from .harness import BAD_KINDS, IMPLAUSIBLE, NUMBER_TOKENS, CalibrationDir, Case, In, Out

#: Numbers no numeric option takes.
NEVER_NUMBERS = ("nan", "NaN", "inf", "-inf", "Infinity", "1e999", "9" * 5000, "abc", "",
                 "0x10", "1,5", "--", " ")
HUGE_NUMBERS = ("1e308", "-1e308", "99999999999999999999999", "1e30")


class Draw:
    """Collects one case: each helper appends argv items and notes whether it drew a bad
    value."""

    def __init__(self, draw: st.DrawFn) -> None:
        self.draw = draw
        self.argv: list[object] = []
        self.bad = False
        self.stdin = b""

    def add(self, *items: object) -> None:
        self.argv += items

    def maybe(self, probability: float = 0.5) -> bool:
        return self.draw(st.floats(0, 1)) < probability

    def number(self, valid: st.SearchStrategy[str], bad: tuple[str, ...] = ()) -> str:
        """A valid value, or one of `bad` + NEVER_NUMBERS (then the case is bad)."""
        if self.maybe(0.6):
            return self.draw(valid)
        self.bad = True
        return self.draw(st.sampled_from(NEVER_NUMBERS + bad))

    def option(self, flag: str, valid: st.SearchStrategy[str], bad: tuple[str, ...] = (),
               probability: float = 0.5) -> None:
        if self.maybe(probability):
            self.add(flag, self.number(valid, bad))

    def input(self, seed: str, *, valid_weight: float = 0.35,
              fine: tuple[str, ...] = ()) -> In:
        """A seed file, valid or broken; `fine` lists broken kinds the command accepts."""
        if self.maybe(valid_weight):
            return In(seed)
        implausible = ("implausible",) * 3 if seed in IMPLAUSIBLE else ()
        kind = self.draw(st.sampled_from((*BAD_KINDS, *implausible, "number", "number",
                                          "symlink")))
        if (kind in BAD_KINDS or kind == "implausible") and kind not in fine:
            self.bad = True
        detail = ""
        if kind == "implausible":
            detail = str(self.draw(st.integers(0, 9)))
        if kind == "number":
            token = self.draw(st.sampled_from(NUMBER_TOKENS))
            detail = f"{token}@{self.draw(st.integers(0, 40))}"
        return In(seed, kind, detail)

    def output(self, name: str, dir_ok: bool = False) -> Out:
        kind = self.draw(st.sampled_from(("fresh", "fresh", "existing", "dir", "fifo",
                                          "socket", "under-file")))
        out = Out(name, kind, dir_ok)
        if out.is_bad:
            self.bad = True
        return out

    def case(self) -> Case:
        return Case(self.argv, self.bad, self.stdin)


def ints(lo: int, hi: int) -> st.SearchStrategy[str]:
    return st.integers(lo, hi).map(str)


def floats(lo: float, hi: float) -> st.SearchStrategy[str]:
    return st.floats(lo, hi, allow_nan=False).map(lambda v: f"{v:.6g}")


def triple(lo: float, hi: float) -> st.SearchStrategy[str]:
    return st.tuples(*(st.floats(lo, hi, allow_nan=False),) * 3).map(
        lambda v: ",".join(f"{x:.4g}" for x in v))


PROFILES = st.sampled_from(("braccio", "visarm", "rx200"))


def _robot(d: Draw) -> object:
    if d.maybe(0.6):
        return d.draw(PROFILES)
    if d.maybe(0.2):
        d.bad = True
        return d.draw(st.sampled_from(("nosuchrobot", "../etc/passwd", "x" * 300)))
    return d.input("robot")


def _pattern(d: Draw, required: bool) -> None:
    if not required and not d.maybe(0.5):
        return
    pattern = d.draw(st.sampled_from(("checkerboard", "charuco")))
    d.add("--pattern", pattern)
    if d.maybe(0.8):
        if d.maybe(0.7):
            d.add("--inner-corners", d.draw(st.sampled_from(("9x6", "5x4", "3x3"))))
        else:
            d.bad = True
            d.add("--inner-corners", d.draw(st.sampled_from(
                ("1x1", "0x0", "-3x4", "9x", "x", "999999x3", "9" * 5000 + "x2", "nanxnan"))))
    d.option("--square-mm", floats(5, 50), ("0", "-1", "1e-300", *HUGE_NUMBERS), 0.8)
    if pattern == "charuco":
        d.option("--marker-mm", floats(2, 4), ("0", "-3", "1e-300", *HUGE_NUMBERS), 0.8)


@st.composite
def calibrate_intrinsics(draw: st.DrawFn) -> Case:
    d = Draw(draw)
    d.add("calibrate", "intrinsics")
    _pattern(d, required=True)
    d.add("-o", d.output(d.draw(st.sampled_from(("camera.yaml", "cam")))))
    if d.maybe(0.4):
        d.add("--report", d.output("report.png"))
    d.option("--min-views", ints(1, 5), ("0", "-1", "1e3"))
    d.option("--format", st.sampled_from(("ros", "opencv")), ("yaml",), 0.3)
    d.option("--model", st.sampled_from(("plumb_bob", "rational_polynomial")), ("fisheye",),
             0.2)
    if d.maybe(0.1):
        d.bad = True
        d.add("--camera", d.draw(st.sampled_from(("/nonexistent/video9", "99"))))
    else:
        n = d.draw(st.integers(1, 3))
        images = [d.input(d.draw(st.sampled_from(("png-small", "png-1x1", "scene"))))
                  for _ in range(n)]
        if d.maybe(0.2):
            images.append(images[0])  # the same view twice
        d.add(*images)
    return d.case()


@st.composite
def calibrate_extrinsics(draw: st.DrawFn) -> Case:
    d = Draw(draw)
    d.add("calibrate", "extrinsics", "--camera", d.input("camera"))
    if d.maybe(0.5):
        d.add("--markers", d.input("layout"))
        if d.maybe(0.2):
            d.bad = True
            _pattern(d, required=True)
    else:
        _pattern(d, required=True)
    d.option("--detector", st.sampled_from(("opencv", "roboeye")), ("none",), 0.3)
    d.add("-o", d.output("extrinsics.yaml"), d.input(d.draw(st.sampled_from(
        ("scene", "png-small", "png-1x1")))))
    return d.case()


def _robot_calibration(d: Draw, command: str) -> None:
    d.add("calibrate", command, "--camera", d.input("camera"), "--robot", _robot(d))
    if d.maybe(0.7):
        d.add("--observations", d.input("observations"))
    if d.maybe(0.5):
        d.add("--extrinsics", d.input("extrinsics"))
    d.option("--manual-origin-mm", triple(-500, 500), ("1e308,0,0", "nan,0,0", "1,2", "a,b,c"),
             0.3)
    d.option("--manual-yaw-deg", floats(-180, 180), ("1e308", "-1e5"), 0.3)


@st.composite
def calibrate_robot(draw: st.DrawFn) -> Case:
    d = Draw(draw)
    _robot_calibration(d, "robot")
    d.add("-o", d.output("robot.yaml"))
    return d.case()


@st.composite
def calibrate_joint_offsets(draw: st.DrawFn) -> Case:
    d = Draw(draw)
    _robot_calibration(d, "joint-offsets")
    d.option("--marker-mount-mm", triple(-50, 50), ("1e308,0,0", "9999,0,0", "0,0", "x"), 0.4)
    d.option("--marker-mount-rpy-deg", triple(-90, 90), ("1e308,0,0", "nan,0,0"), 0.3)
    d.add("--dry-run")  # the profile it would write is an input of every other case
    return d.case()


def _joint_values(d: Draw, count: int) -> list[str]:
    return [d.number(floats(-30, 30), HUGE_NUMBERS) for _ in range(count)]


@st.composite
def fk(draw: st.DrawFn) -> Case:
    d = Draw(draw)
    d.add("fk", "--profile", _robot(d), "--joints-deg", *_joint_values(
        d, d.draw(st.integers(1, 7))))
    if d.maybe(0.3):
        d.add("--servo")
    if d.maybe(0.5):
        d.add("--json")
    return d.case()


@st.composite
def ik(draw: st.DrawFn) -> Case:
    d = Draw(draw)
    d.add("ik", "--profile", _robot(d), "--xyz-mm",
          *(d.number(floats(-300, 300), HUGE_NUMBERS) for _ in range(3)))
    d.option("--pitch-deg", floats(-90, 90), HUGE_NUMBERS)
    d.option("--roll-deg", floats(-90, 90), HUGE_NUMBERS)
    d.option("--method", st.sampled_from(("1", "2", "3", "auto", "numeric")), ("4", "x"), 0.4)
    if d.maybe(0.5):
        d.add("--json")
    return d.case()


@st.composite
def plan(draw: st.DrawFn) -> Case:
    d = Draw(draw)
    d.add("plan", "--profile", _robot(d), "--pick",
          *(d.number(floats(-250, 250), HUGE_NUMBERS) for _ in range(3)))
    if d.maybe(0.5):
        d.add("--place", *(d.number(floats(-250, 250), HUGE_NUMBERS) for _ in range(3)))
    d.option("--yaw-deg", floats(-180, 180), HUGE_NUMBERS, 0.3)
    d.option("--delta-t-ms", floats(10, 30), ("0", "-5", *HUGE_NUMBERS), 0.3)
    if d.maybe(0.3):
        d.add("--object", d.draw(st.sampled_from(("blocks", "7", "nosuch", "-1", "9" * 50))))
    if d.maybe(0.5):
        d.add("--json")
    return d.case()


@st.composite
def demo(draw: st.DrawFn) -> Case:
    d = Draw(draw)
    d.add("demo", "--plan-only")
    if d.maybe(0.7):
        d.add("--profile", _robot(d))
    d.option("--seed", ints(0, 5), ("-1", "x", *HUGE_NUMBERS))
    d.option("--objects", ints(1, 6), ("0", "-1", "7", *HUGE_NUMBERS))
    d.option("--blocks", ints(0, 4), ("-1", "5", *HUGE_NUMBERS))
    return d.case()


def _no_daemon(d: Draw) -> None:
    """--socket where no daemon listens (a file, a folder, a FIFO, nothing): one clear line."""
    d.add("--socket", d.input("tasks", valid_weight=0.3, fine=BAD_KINDS))
    d.bad = True


#: Zenoh endpoints that are not (an http URL, no address, a control character: no NUL, which
#: no argv can carry) and one where nobody listens.
BAD_ENDPOINTS = ("http://x", "", "tcp/", "tcp/127.0.0.1:9,", "tcp/a b:1", "tcp/\x01:1")
NOBODY_ENDPOINT = "tcp/127.0.0.1:9"


def _no_cell(d: Draw) -> None:
    """--zenoh where no cell listens, or a bad endpoint, cell name, timeout or credentials
    file: one clear line (exit 2 also without the zenoh extra installed)."""
    d.add("--zenoh", d.draw(st.sampled_from((NOBODY_ENDPOINT,) * 3 + BAD_ENDPOINTS)))
    if d.maybe(0.3):
        d.add("--zenoh-auth", d.input("tasks", valid_weight=0.0))
    d.option("--zenoh-timeout", st.sampled_from(("0.5", "1")), ("0", "-1", "1e9"), 0.3)
    d.bad = True


def _cell(d: Draw) -> None:
    if d.maybe(0.8):
        d.add("--cell", d.draw(st.sampled_from(("a", "arm-pi", "a/b", "*", "", "x" * 65))))


@st.composite
def daemon_client(draw: st.DrawFn, command: tuple[str, ...]) -> Case:
    d = Draw(draw)
    d.add(*command)
    if command == ("tasks", "add"):
        d.add(d.input("tasks"))
    if command == ("tasks", "cancel"):
        d.add(d.number(ints(1, 100), ("-1", "0x1", *HUGE_NUMBERS)))
    if command in (("status",), ("tasks", "list")) and d.maybe(0.5):
        d.add("--json")
    if d.maybe(0.3):
        _no_cell(d)
        _cell(d)
    else:
        _no_daemon(d)
    return d.case()


@st.composite
def fleet(draw: st.DrawFn, command: tuple[str, ...]) -> Case:
    d = Draw(draw)
    d.add(*command)
    if command == ("fleet", "status") and d.maybe(0.5):
        d.add("--json")
    _no_cell(d)
    return d.case()


@st.composite
def daemon_config(draw: st.DrawFn, command: tuple[str, ...]) -> Case:
    """`config check`, `run --config`, `tasks run --config` with configs that cannot start a
    daemon here (no calibration folder, or a broken file): each stops with one line."""
    d = Draw(draw)
    d.add(*command)
    if command == ("tasks", "run"):
        d.add(d.input("tasks"))
    d.add(*(() if command == ("config", "check") else ("--config",)))
    d.add(d.input("daemon-config", valid_weight=0.3))
    d.bad = True
    return d.case()


@st.composite
def tui(draw: st.DrawFn) -> Case:
    """Only argument errors: a console with good arguments needs a terminal."""
    d = Draw(draw)
    d.add("tui", *draw(st.sampled_from((("--socket",), ("--bogus",), ("extra",),
                                        ("--socket", "a", "--socket")))))
    d.bad = True
    return d.case()


@st.composite
def track(draw: st.DrawFn) -> Case:
    d = Draw(draw)
    d.add("track")
    if d.maybe(0.7):
        d.add(d.input("lines", fine=("empty",)))  # no lines: no tracks, not an error
    else:
        d.stdin = draw(st.sampled_from((
            b"", b"\n\n", b"{}\n", b"not json\n", b"[" * 10000 + b"\n",
            b'{"t": 0, "markers": [{"id": 1, "corners": [[0,0],[1,0],[1,1],[0,1]],'
            b' "rvec": [1e308, 0, 0], "tvec": [0, 0, 1]}]}\n',
            b'{"t": 1e400}\n', b'{"t": ' + b"9" * 5000 + b"}\n", b"\xff\xfe\n",
        )))
    if d.maybe(0.3):
        d.add("--camera", d.input("camera"))
    else:
        d.option("--focal-px", floats(100, 2000), ("0", "-1", *HUGE_NUMBERS), 0.3)
    d.option("--marker-length", floats(0.01, 0.1), ("0", "-1", "1e-300", *HUGE_NUMBERS), 0.3)
    return d.case()


@st.composite
def blocks_tune(draw: st.DrawFn) -> Case:
    d = Draw(draw)
    d.add("blocks", "tune", d.input(d.draw(st.sampled_from(("scene", "png-small", "png-1x1")))))
    d.add("--profile", d.input("colours") if d.maybe(0.6) else "default")
    d.add("--out", d.output("colours.toml"))
    if d.maybe(0.5):
        d.add("--roi", d.draw(st.sampled_from(
            ("10,10,20,20", "0,0,1,1", "-5,-5,10,10", "1e308,0,1,1", "0,0,0,0", "x",
             "99999999,9,9,9", "1,2,3"))), "--name", "red")
    else:
        d.option("--clusters", ints(1, 3), ("0", "-1", "99999"), 0.5)
    return d.case()


def _calibration_dir(d: Draw) -> object:
    """A calibration directory (camera.yaml, extrinsics.yaml), or a file where it should be."""
    if d.maybe(0.3):
        d.bad = True
        return d.input("camera")  # a file, or a broken one, where a folder is expected
    return CalibrationDir(d.input("camera"), d.input("extrinsics"))


@st.composite
def blocks_detect(draw: st.DrawFn) -> Case:
    d = Draw(draw)
    n = d.draw(st.integers(1, 2))
    images = [d.input(d.draw(st.sampled_from(("scene", "png-small")))) for _ in range(n)]
    d.add("blocks", "detect", *images, "--calibration", _calibration_dir(d))
    d.add("--profile", d.input("colours") if d.maybe(0.7) else "default")
    if d.maybe(0.3):
        d.add("--depth", *(d.input(d.draw(st.sampled_from(("depth-png", "depth-npy"))))
                           for _ in range(n)))
    if d.maybe(0.5):
        d.add("--json")
    return d.case()


@st.composite
def detect(draw: st.DrawFn) -> Case:
    d = Draw(draw)
    n = d.draw(st.integers(1, 2))
    d.add("detect", *(d.input(d.draw(st.sampled_from(
        ("scene-small", "scene-small", "scene", "png-small", "png-1x1")))) for _ in range(n)))
    if d.maybe(0.7):
        d.add("--dictionary", "DICT_4X4_50")
    elif d.maybe(0.5):
        d.add("--dictionary", d.input("dictionary"))
    else:
        d.bad = True
        d.add("--dictionary", d.draw(st.sampled_from(("DICT_9X9_7", "", "x" * 500))))
    if d.maybe(0.5):
        d.add("--camera", d.input("camera"))
    d.option("--marker-length", floats(0.01, 0.1), ("0", "-1", "1e-300", *HUGE_NUMBERS))
    if d.maybe(0.2):
        # Half of blocks.toml ends in "yaw_symmetry_deg = 9": a valid profile.
        d.add("--objects", d.input("objects", fine=("truncated",)))
    d.option("--method", st.sampled_from(("roboeye", "opencv")), ("x",), 0.3)
    if d.maybe(0.3):
        d.add("--draw", d.output("drawn", dir_ok=True))
    if d.maybe(0.5):
        d.add("--json")
    return d.case()


@st.composite
def markers_print(draw: st.DrawFn) -> Case:
    d = Draw(draw)
    d.add("markers", "print", "--dictionary", d.draw(st.sampled_from(
        ("DICT_4X4_50", "DICT_APRILTAG_36h11"))))
    if d.maybe(0.6):
        d.add("--ids", d.draw(st.sampled_from(("0", "1-2", "3,5"))))
    else:
        d.bad = True
        d.add("--ids", d.draw(st.sampled_from(
            ("0-100000000", "-1", "5-2", "", "x", "9" * 5000, "0-", ",", "50-587"))))
    d.add("--length-mm", d.number(floats(20, 60), ("0", "-1", "1e-300", *HUGE_NUMBERS)))
    d.option("--margin-mm", floats(0, 10), ("-1", *HUGE_NUMBERS), 0.3)
    d.option("--dpi", floats(30, 150), ("0", "-1", "1e5", *HUGE_NUMBERS), 0.5)
    name = d.draw(st.sampled_from(("m.pdf", "m.png", "markers")))
    d.add("--output", d.output(name, dir_ok=name == "markers"))
    return d.case()


@st.composite
def render_scenes(draw: st.DrawFn) -> Case:
    d = Draw(draw)
    d.add("render-scenes", d.output("scenes", dir_ok=True), "--count",
          d.number(ints(1, 1), ("0", "-1")))  # a folder: an existing one is fine
    # Valid runs use the 160x120 camera: fast, and the renderer is exercised all the same.
    d.add("--camera", d.input("camera-small", valid_weight=0.6))
    d.option("--seed", ints(0, 2**31), ("-1", "1.5", *HUGE_NUMBERS))
    d.option("--markers", ints(0, 3), ("-1", "1e3", "51"))
    d.option("--distractor-fraction", floats(0, 1), ("-0.1", "1.5", *HUGE_NUMBERS), 0.3)
    d.option("--max-tilt-deg", floats(0, 30), ("-1", "90", *HUGE_NUMBERS), 0.3)
    if d.maybe(0.2):
        d.bad = True
        d.add("--dictionary", d.draw(st.sampled_from(("DICT_9X9_7", "x"))))
    return d.case()


ARM_COMMANDS_OK = ("status", "initialize", "home", "release", "estop", "move:90,90,90,90,90,40",
                   "wait:0", "pointwise:90,90,90,90,90,40;91,90,90,90,90,40")
ARM_COMMANDS_BAD = ("jump", "move:", "move:1,2,3", "move:nan,0,0,0,0,0", "wait:inf",
                    "wait:nan", "wait:-1", "wait:1e308", "move:" + "9" * 5000 + ",0,0,0,0,0",
                    "pointwise:;", "status:1", "move:1e308,0,0,0,0,0", "")


@st.composite
def arm(draw: st.DrawFn) -> Case:
    d = Draw(draw)
    d.add("arm", "--port")
    if d.maybe(0.5):
        d.add(d.input("camera"))  # a regular file, a FIFO, a directory... not a serial port
    else:
        d.bad = True
        d.add(d.draw(st.sampled_from((
            "/nonexistent/tty", "socket://127.0.0.1:1", "socket://h:99999", "socket://",
            "loop://", "bogus://x", "", "rfc2217://:0"))))
    d.option("--driver", st.sampled_from(("roboeye", "visarm", "roboeye-legacy")), ("x",), 0.4)
    if d.maybe(0.3):
        d.add("--profile", _robot(d))
    d.option("--delta-t-ms", ints(10, 30), ("0", "-1", "1e3", "99999"), 0.3)
    d.option("--time-scale", floats(0.5, 2), ("0", "-1", *HUGE_NUMBERS), 0.3)
    d.add("--connect-timeout-s", d.number(floats(0, 0.2), ("-1", *HUGE_NUMBERS)))
    d.add("--reset-wait-s", d.number(floats(0, 0.1), ("-1", *HUGE_NUMBERS)))
    commands = d.draw(st.lists(st.sampled_from(ARM_COMMANDS_OK), min_size=1, max_size=3))
    if d.maybe(0.4):
        d.bad = True
        commands.append(d.draw(st.sampled_from(ARM_COMMANDS_BAD)))
    d.add(*commands)
    # Every port above is not an arm: even valid commands must fail (exit 2), never hang.
    d.bad = True
    return d.case()


@st.composite
def sim_firmware(draw: st.DrawFn) -> Case:
    """Bad options only (a valid sim-firmware serves until killed: see the subprocess test)."""
    d = Draw(draw)
    d.add("sim-firmware")
    choice = d.draw(st.integers(0, 5))
    d.bad = True
    if choice == 0:
        d.add("--faults", d.draw(st.sampled_from(
            ("seed=nan", "seed=-1", "seed=1.5", "drop=2", "corrupt=nan", "delay_s=1e308",
             "x=1", "drop", "seed=" + "9" * 5000))))
    elif choice == 1:
        d.add("--soft-start-s", d.draw(st.sampled_from((*NEVER_NUMBERS, "-1", "1e308"))))
    elif choice == 2:
        d.add("--boot-s", d.draw(st.sampled_from((*NEVER_NUMBERS, "-1", "1e308"))))
    elif choice == 3:
        d.add("--unplug-every-s", d.draw(st.sampled_from((*NEVER_NUMBERS, "0", "-1"))))
    elif choice == 4:
        d.add("--unplug-for-s", d.draw(st.sampled_from((*NEVER_NUMBERS, "-1", "1e308"))))
    else:
        d.add("--firmware", d.draw(st.sampled_from(("x", "", "ROBOEYE"))))
    return d.case()


@st.composite
def sim_bus(draw: st.DrawFn) -> Case:
    """Bad options only (a valid sim-bus serves until killed)."""
    d = Draw(draw)
    d.add("sim-bus")
    choice = d.draw(st.integers(0, 4))
    d.bad = True
    if choice == 0:
        d.add("--bus-faults", d.draw(st.sampled_from(
            ("seed=nan", "seed=-1", "lost=2", "reply_corrupt=nan", "x=1", "lost"))))
    elif choice == 1:
        d.add("--ids", d.draw(st.sampled_from(("", "1-3,2", "253", "a", "3-1", "0-40"))))
    elif choice == 2:
        d.add("--baud", d.draw(st.sampled_from((*NEVER_NUMBERS, "1000001", "1"))))
    elif choice == 3:
        d.add("--protocol", "feetech", "--model", "xl430-w250")
    else:
        d.add("--ids", "1-3", "--positions", d.draw(st.sampled_from(("1,2", "1,2,5000", "x"))))
    return d.case()


@st.composite
def realsense_intrinsics(draw: st.DrawFn) -> Case:
    """No RealSense here and no recording among the seeds: every case stops with one line
    (no device, a file that is not a recording, a bad option, a bad output)."""
    d = Draw(draw)
    d.add("realsense", "intrinsics")
    which = draw(st.sampled_from(("device", "serial", "recording")))
    if which == "serial":
        d.add("--serial", draw(st.sampled_from(("123622270998", "SIM-D435", "", "a b",
                                                "x" * 40, "\u00e9", "--"))))
    if which == "recording":
        d.add("--recording", d.input("tasks", fine=BAD_KINDS))
    d.option("--width", ints(16, 1920), ("0", "15", "7681", *HUGE_NUMBERS))
    d.option("--fps", floats(1, 60), ("0", "241", *HUGE_NUMBERS))
    d.option("--depth-height", ints(16, 800), ("801", *HUGE_NUMBERS))
    d.add("-o", d.output("camera.yaml"))
    d.bad = True
    return d.case()


@st.composite
def teleop(draw: st.DrawFn) -> Case:
    """No servo bus here: every case stops with one line (a port that is no bus, a bad
    option, a calibration file that is not one)."""
    d = Draw(draw)
    d.add("teleop", "--leader")
    if d.maybe(0.5):
        d.add(d.input("camera"))  # a regular file, a FIFO, a directory... not a serial port
    else:
        d.add(d.draw(st.sampled_from(("/nonexistent/tty", "", "/dev/null"))))
    d.add("--follower", d.draw(st.sampled_from(("/nonexistent/tty2", "/dev/null"))))
    d.option("--driver", st.sampled_from(("dynamixel", "feetech")), ("x", ""), 0.4)
    if d.maybe(0.3):
        d.add("--profile", _robot(d))
    d.option("--rate-hz", floats(50, 500), ("0", "49", *HUGE_NUMBERS), 0.4)
    d.option("--seconds", floats(0.1, 1), ("0", "-1", *HUGE_NUMBERS), 0.4)
    if d.maybe(0.3):
        d.add("--calibration", d.input("tasks", fine=BAD_KINDS))
    d.bad = True
    return d.case()


@st.composite
def camera_serve(draw: st.DrawFn) -> Case:
    """A server that never starts serving: a bad endpoint or option, or a device that is none
    (missing, a FIFO, a folder without images, a file that is no video, no V4L2 device
    there), which it must find before it listens; without the zenoh extra, one line too."""
    d = Draw(draw)
    d.add("camera", "serve")
    if d.maybe(0.3):
        d.add("--zenoh", d.draw(st.sampled_from(BAD_ENDPOINTS)))
    else:
        d.add("--zenoh", NOBODY_ENDPOINT)
    if d.maybe(0.5):
        d.add("--device", d.draw(st.sampled_from(("/nonexistent/video9", "99", "", "1234",
                                                  "/dev/null"))))
    else:
        kind = d.draw(st.sampled_from(("missing", "empty", "truncated", "dir", "fifo",
                                       "socket", "not-utf8", "under-file")))
        d.add("--device", In("tasks", kind))
    d.option("--name", st.sampled_from(("pi", "cam-1")), ("a/b", "*", "x" * 65), 0.3)
    d.option("--width", ints(16, 1920), ("0", "15", "7681", *HUGE_NUMBERS), 0.3)
    d.option("--fps", floats(1, 60), ("0", "241", *HUGE_NUMBERS), 0.3)
    d.option("--jpeg-quality", ints(1, 100), ("0", "101"), 0.3)
    d.option("--delay-ms", floats(0, 500), ("-1", "1e5", *HUGE_NUMBERS), 0.3)
    if d.maybe(0.2):
        d.add("--zenoh-auth", d.input("tasks", valid_weight=0.0))
    if d.maybe(0.3):
        d.add("--loop")
    d.bad = True
    return d.case()


#: Every subcommand (as `roboeye --help` lists them) and its strategy.
COMMANDS = {
    "calibrate intrinsics": calibrate_intrinsics(),
    "calibrate extrinsics": calibrate_extrinsics(),
    "calibrate robot": calibrate_robot(),
    "calibrate joint-offsets": calibrate_joint_offsets(),
    "fk": fk(),
    "ik": ik(),
    "plan": plan(),
    "demo": demo(),
    "track": track(),
    "blocks tune": blocks_tune(),
    "blocks detect": blocks_detect(),
    "detect": detect(),
    "markers print": markers_print(),
    "sim-firmware": sim_firmware(),
    "sim-bus": sim_bus(),
    "render-scenes": render_scenes(),
    "arm": arm(),
    "teleop": teleop(),
    "realsense intrinsics": realsense_intrinsics(),
    "camera serve": camera_serve(),
    "config check": daemon_config(("config", "check")),
    "run": daemon_config(("run",)),
    "tasks run": daemon_config(("tasks", "run")),
    "status": daemon_client(("status",)),
    "estop": daemon_client(("estop",)),
    "resume": daemon_client(("resume",)),
    "watch": daemon_client(("watch",)),
    "tasks add": daemon_client(("tasks", "add")),
    "tasks list": daemon_client(("tasks", "list")),
    "tasks cancel": daemon_client(("tasks", "cancel")),
    "fleet status": fleet(("fleet", "status")),
    "fleet watch": fleet(("fleet", "watch")),
    "tui": tui(),
}
