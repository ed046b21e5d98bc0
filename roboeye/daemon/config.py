"""The daemon's configuration file (TOML, format in docs/CONFIG.md), checked key by key.

Every error is a `ConfigError` whose one line names the file, the key (`camera.fps`) and what
was expected, so `roboeye config check FILE` and `roboeye run --config FILE` fail the same way.
Paths are relative to the file's directory. Units as everywhere at the edge: mm and degrees.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from roboeye.errors import UserError

DRIVERS = ("roboeye", "visarm", "roboeye-legacy")
SOURCES = ("v4l2", "replay", "sim")
DETECTORS = ("roboeye", "opencv")
MOUNTS = ("fixed", "wrist")


class ConfigError(UserError):
    """A daemon configuration file is missing, malformed or names a bad value."""


@dataclass(frozen=True)
class ArmConfig:
    port: str
    driver: str = "roboeye"
    step_delay_ms: int | None = None  # None: the robot profile's default
    time_scale: float = 1.0  # stretch the mirror's motion timeouts (simavr runs slow)
    connect_timeout_s: float = 10.0
    reply_timeout_s: float = 0.25  # our firmware: wait this long for a reply before resending
    reset_wait_s: float = 2.0


@dataclass(frozen=True)
class CameraConfig:
    source: str
    device: str = "/dev/video0"
    width: int = 1920
    height: int = 1080
    fps: float = 30.0
    fourcc: str = "MJPG"
    exposure: float | None = None  # V4L2 units (driver dependent); None: auto
    path: Path | None = None  # replay: a folder of images or a video file
    loop: bool = False  # replay: start again at the end instead of reporting the source lost


@dataclass(frozen=True)
class VisionConfig:
    dictionary: str = "DICT_4X4_50"
    detector: str = "roboeye"
    object_profiles: Path | None = None  # None: profiles/objects
    colour_profile: str | None = None  # None: no block detection
    board_layout: Path | None = None  # LAYOUT.toml of the fixed board markers
    mount: str = "fixed"
    #: A full-frame marker search every this many frames; in between, the markers of the
    #: frame before are found again where they were (1: every frame a full search).
    full_search_every: int = 10


@dataclass(frozen=True)
class RunnerConfig:
    grasp_retries: int = 2  # attempts after the first when the grasp check fails
    replan_retries: int = 3  # re-plans after a link fault or firmware reset mid-task
    moved_tolerance_mm: float = 8.0  # re-plan when the object moved more than this
    look_frames: int = 3  # fresh frames in one look at the scene
    look_timeout_s: float = 10.0
    #: Objects sent to one place go to slots this far apart: the Braccio's open jaws reach
    #: 45 mm out from the object's centre, so a neighbour's face must be farther than that.
    slot_spacing_mm: float = 70.0
    place_tolerance_mm: float = 10.0  # a placement seen farther off than this is done again


#: A place given as `[x, y, z]` alone is a square this wide (a bin that takes one object).
DEFAULT_PLACE_SIZE_MM = 50.0
#: No place is wider than this (mm): far beyond any arm's reach, a typo rather than a table.
MAX_PLACE_SIZE_MM = 2000.0


@dataclass(frozen=True)
class PlaceShape:
    """A place's footprint on the table: a square, `size_mm` a side, turned `yaw_deg` about
    the world z (objects count as placed only inside it; its slots fit inside it)."""

    size_mm: float = DEFAULT_PLACE_SIZE_MM
    yaw_deg: float = 0.0


@dataclass(frozen=True)
class DaemonConfig:
    path: Path | None
    robot_profile: str
    arm: ArmConfig
    camera: CameraConfig
    calibration_dir: Path
    vision: VisionConfig
    places_mm: dict[str, tuple[float, float, float]]
    bins_by_marker: dict[int, str]
    bins_by_colour: dict[str, str]
    state_dir: Path
    socket_path: Path
    runner: RunnerConfig = field(default_factory=RunnerConfig)
    place_shapes: dict[str, PlaceShape] = field(default_factory=dict)  # every place's
    sim: bool = False  # set by `roboeye run --sim`: enables the sim_truth request


class _Section:
    """One table of the file, with typed getters whose errors name `section.key`."""

    def __init__(self, data: Any, file: Path, name: str) -> None:
        if not isinstance(data, dict):
            raise ConfigError(f"{file}: [{name}]: expected a table")
        self.data, self.file, self.name = data, file, name

    def fail(self, key: str, expected: str) -> ConfigError:
        value = self.data.get(key)
        return ConfigError(
            f"{self.file}: key '{self.name}.{key}' = {value!r}: expected {expected}")

    def get(self, key: str, kind: type | tuple[type, ...], expected: str,
            default: Any = ...) -> Any:
        if key not in self.data:
            if default is ...:
                raise ConfigError(f"{self.file}: key '{self.name}.{key}' is missing ({expected})")
            return default
        value = self.data[key]
        if isinstance(value, bool) and bool not in (kind if isinstance(kind, tuple) else (kind,)):
            raise self.fail(key, expected)
        if not isinstance(value, kind):
            raise self.fail(key, expected)
        return value

    def number(self, key: str, default: Any = ..., *, minimum: float | None = None,
               above: float | None = None) -> Any:
        value = self.get(key, (int, float), "a number", default)
        if value is None or value is default:
            return value
        if (minimum is not None and value < minimum) or (above is not None and value <= above):
            bound = f">= {minimum}" if minimum is not None else f"> {above}"
            raise self.fail(key, f"a number {bound}")
        return float(value)

    def integer(self, key: str, default: Any = ..., *, minimum: int = 0) -> Any:
        value = self.get(key, int, f"an integer >= {minimum}", default)
        if value is not default and value < minimum:
            raise self.fail(key, f"an integer >= {minimum}")
        return value

    def choice(self, key: str, choices: tuple[str, ...], default: Any = ...) -> str:
        value = self.get(key, str, f"one of {', '.join(choices)}", default)
        if value not in choices:
            raise self.fail(key, f"one of {', '.join(choices)}")
        return value

    def path(self, key: str, default: Any = ..., *, must_exist: bool = True) -> Any:
        value = self.get(key, str, "a path (relative to the config file)", default)
        if value is default or value is None:
            return value
        resolved = (self.file.parent / os.path.expanduser(value)).resolve()
        if must_exist and not resolved.exists():
            raise self.fail(key, f"an existing path ({resolved} not found)")
        return resolved

    def unknown(self, known: set[str]) -> None:
        extra = sorted(set(self.data) - known)
        if extra:
            raise ConfigError(
                f"{self.file}: key '{self.name}.{extra[0]}': unknown (expected one of "
                f"{', '.join(sorted(known))})")


def _xyz(section: _Section, key: str) -> tuple[float, float, float]:
    value = section.data[key]
    if (not isinstance(value, list) or len(value) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise section.fail(key, "[x, y, z] in mm (world frame)")
    return (float(value[0]), float(value[1]), float(value[2]))


def _places(data: Any, file: Path
            ) -> tuple[dict[str, tuple[float, float, float]], dict[str, PlaceShape]]:
    """`name = [x, y, z]` (a DEFAULT_PLACE_SIZE_MM square), or
    `name = {xyz_mm = [x, y, z], size_mm = 220, yaw_deg = 15}`."""
    section = _Section(data, file, "places")
    centres, shapes = {}, {}
    for name, value in section.data.items():
        if not isinstance(value, dict):
            centres[name], shapes[name] = _xyz(section, name), PlaceShape()
            continue
        place = _Section(value, file, f"places.{name}")
        place.unknown({"xyz_mm", "size_mm", "yaw_deg"})
        if "xyz_mm" not in place.data:
            raise ConfigError(f"{file}: key 'places.{name}.xyz_mm' is missing "
                              "([x, y, z] in mm (world frame))")
        centres[name] = _xyz(place, "xyz_mm")
        size = place.number("size_mm", DEFAULT_PLACE_SIZE_MM, above=0.0)
        if not size <= MAX_PLACE_SIZE_MM:  # (NaN too)
            raise place.fail("size_mm", f"a number > 0 and <= {MAX_PLACE_SIZE_MM:g} (mm)")
        yaw = place.number("yaw_deg", 0.0)
        if not -360.0 <= yaw <= 360.0:
            raise place.fail("yaw_deg", "a number from -360 to 360 (degrees)")
        shapes[name] = PlaceShape(size, yaw)
    return centres, shapes


def _bins(data: Any, file: Path, places: dict[str, Any]) -> tuple[dict[int, str], dict[str, str]]:
    section = _Section(data, file, "bins")
    section.unknown({"by_marker", "by_colour"})
    by_marker: dict[int, str] = {}
    by_colour: dict[str, str] = {}
    for key in ("by_marker", "by_colour"):
        table = _Section(section.data.get(key, {}), file, f"bins.{key}")
        for name in table.data:
            place = table.get(name, str, "the name of a place in [places]")
            if place not in places:
                raise table.fail(name, f"a place in [places] ({', '.join(sorted(places))})")
            if key == "by_marker":
                if not name.isdigit():
                    raise ConfigError(f"{file}: key 'bins.by_marker.{name}': expected a marker id")
                by_marker[int(name)] = place
            else:
                by_colour[name] = place
    return by_marker, by_colour


def parse_config(doc: dict[str, Any], file: Path) -> DaemonConfig:
    top = _Section(doc, file, "")
    known = {"robot", "arm", "camera", "calibration", "vision", "places", "bins", "state",
             "api", "runner"}
    extra = sorted(set(doc) - known)
    if extra:
        raise ConfigError(f"{file}: table [{extra[0]}]: unknown (expected one of "
                          f"{', '.join(sorted(known))})")
    for name in ("robot", "arm", "camera", "calibration", "state", "api"):
        if name not in doc:
            raise ConfigError(f"{file}: table [{name}] is missing (docs/CONFIG.md)")
    del top

    robot = _Section(doc["robot"], file, "robot")
    robot.unknown({"profile"})
    profile = robot.get("profile", str, "a robot profile name or path")

    a = _Section(doc["arm"], file, "arm")
    a.unknown({"port", "driver", "step_delay_ms", "time_scale", "connect_timeout_s",
               "reply_timeout_s", "reset_wait_s"})
    arm = ArmConfig(
        port=a.get("port", str, "a serial device, a pty or socket://host:port"),
        driver=a.choice("driver", DRIVERS, "roboeye"),
        step_delay_ms=a.integer("step_delay_ms", None, minimum=1),
        time_scale=a.number("time_scale", 1.0, above=0.0),
        connect_timeout_s=a.number("connect_timeout_s", 10.0, above=0.0),
        reply_timeout_s=a.number("reply_timeout_s", 0.25, above=0.0),
        reset_wait_s=a.number("reset_wait_s", 2.0, minimum=0.0),
    )

    c = _Section(doc["camera"], file, "camera")
    c.unknown({"source", "device", "width", "height", "fps", "fourcc", "exposure", "path",
               "loop"})
    source = c.choice("source", SOURCES)
    fourcc = c.get("fourcc", str, "four characters, e.g. MJPG", "MJPG")
    if len(fourcc) != 4:
        raise c.fail("fourcc", "four characters, e.g. MJPG or YUYV")
    camera = CameraConfig(
        source=source,
        device=c.get("device", str, "a V4L2 device path or index", "/dev/video0"),
        width=c.integer("width", 1920, minimum=1),
        height=c.integer("height", 1080, minimum=1),
        fps=c.number("fps", 30.0, above=0.0),
        fourcc=fourcc,
        exposure=c.number("exposure", None),
        path=c.path("path", None),
        loop=c.get("loop", bool, "true or false", False),
    )
    if source == "replay" and camera.path is None:
        raise ConfigError(f"{file}: key 'camera.path' is missing (source = \"replay\" needs a "
                          "folder of images or a video)")

    cal = _Section(doc["calibration"], file, "calibration")
    cal.unknown({"dir"})
    calibration_dir = cal.path("dir")

    v = _Section(doc.get("vision", {}), file, "vision")
    v.unknown({"dictionary", "detector", "object_profiles", "colour_profile", "board_layout",
               "mount", "full_search_every"})
    vision = VisionConfig(
        dictionary=v.get("dictionary", str, "an OpenCV dictionary name", "DICT_4X4_50"),
        detector=v.choice("detector", DETECTORS, "roboeye"),
        object_profiles=v.path("object_profiles", None),
        colour_profile=v.get("colour_profile", str, "a colour profile name or path", None),
        board_layout=v.path("board_layout", None),
        mount=v.choice("mount", MOUNTS, "fixed"),
        full_search_every=v.integer("full_search_every", 10, minimum=1),
    )

    places, place_shapes = _places(doc.get("places", {}), file)
    by_marker, by_colour = _bins(doc.get("bins", {}), file, places)

    st = _Section(doc["state"], file, "state")
    st.unknown({"dir"})
    api = _Section(doc["api"], file, "api")
    api.unknown({"socket"})

    r = _Section(doc.get("runner", {}), file, "runner")
    r.unknown({"grasp_retries", "replan_retries", "moved_tolerance_mm", "look_frames",
               "look_timeout_s", "slot_spacing_mm", "place_tolerance_mm"})
    runner = RunnerConfig(
        grasp_retries=r.integer("grasp_retries", 2),
        replan_retries=r.integer("replan_retries", 3),
        moved_tolerance_mm=r.number("moved_tolerance_mm", 8.0, above=0.0),
        look_frames=r.integer("look_frames", 3, minimum=1),
        look_timeout_s=r.number("look_timeout_s", 10.0, above=0.0),
        slot_spacing_mm=r.number("slot_spacing_mm", 70.0, above=0.0),
        place_tolerance_mm=r.number("place_tolerance_mm", 10.0, above=0.0),
    )
    return DaemonConfig(
        path=file,
        robot_profile=profile,
        arm=arm,
        camera=camera,
        calibration_dir=calibration_dir,
        vision=vision,
        places_mm=places,
        bins_by_marker=by_marker,
        bins_by_colour=by_colour,
        state_dir=st.path("dir", must_exist=False),
        socket_path=api.path("socket", must_exist=False),
        runner=runner,
        place_shapes=place_shapes,
    )


def read_toml(file: Path, error: type[UserError], what: str) -> dict[str, Any]:
    """A TOML file's table through the shared bounded reader (a regular file only: a FIFO or
    a folder is refused without blocking); `error(one line)` when it is not one."""
    from roboeye.validation.documents import load_document, parse_toml

    return load_document(file, what, parse_toml, error=error)


def load_config(path: str | os.PathLike[str]) -> DaemonConfig:
    file = Path(path)
    return parse_config(read_toml(file, ConfigError, "config file"), file.resolve())


def check_config(config: DaemonConfig) -> list[str]:
    """Load everything the config points at (profiles, calibration): what a run would read
    first. Returns one line per checked item; raises the first UserError."""
    from roboeye.calibration.calibration_dir import load_calibration_dir
    from roboeye.profiles import load_object_profiles, load_robot_profile

    profile = load_robot_profile(config.robot_profile)
    objects = load_object_profiles(config.vision.object_profiles)
    calibration = load_calibration_dir(config.calibration_dir)
    if calibration.robot is None:
        raise ConfigError(f"{config.calibration_dir}: robot.yaml missing: run `roboeye calibrate "
                          "robot` first (the daemon needs the robot <- camera transform)")
    if (config.camera.source == "v4l2" and
            (config.camera.width, config.camera.height) !=
            (calibration.camera.width, calibration.camera.height)):
        raise ConfigError(
            f"{config.path}: key 'camera.width'/'camera.height' = {config.camera.width}x"
            f"{config.camera.height}: expected the calibrated {calibration.camera.width}x"
            f"{calibration.camera.height} of {config.calibration_dir}/camera.yaml")
    lines = [f"robot profile {profile.name} ({profile.n_joints} joints)",
             f"{len(objects)} object profiles",
             f"calibration {config.calibration_dir} (mount {calibration.robot.mount})"]
    if config.vision.colour_profile:
        from roboeye.vision.blocks_profile import load_colour_profile

        colours = load_colour_profile(config.vision.colour_profile)
        lines.append(f"colour profile with {len(colours.colours)} colours")
    if config.vision.board_layout:
        from roboeye.calibration.extrinsics import load_marker_layout

        layout = load_marker_layout(config.vision.board_layout)
        lines.append(f"board layout with {len(layout.markers)} markers")
    lines.append(f"{len(config.places_mm)} places: {', '.join(sorted(config.places_mm))}")
    return lines
