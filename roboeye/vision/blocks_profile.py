"""Colour-block profiles (profiles/colours/*.toml): HSV ranges, sizes and detection settings.

HSV is OpenCV's 8-bit HSV: H 0-179, S and V 0-255. A hue range with h_min > h_max wraps
through 0 (red). `white_balance.table_bgr` is the table's median colour under the light the
ranges were tuned in; at detection time the image is scaled per channel so the table looks
that colour again, which undoes brightness and colour-temperature changes of the lamp.
"""

from __future__ import annotations

import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from roboeye.errors import ProfileError
from roboeye.fileio import atomic_write_text
from roboeye.profiles import _read_toml, _Table, profiles_dir

#: Upper bounds of the detection settings, checked at load time: a kernel or a tile larger
#: than these is no longer a filter for a camera image of blocks on a table, and the work
#: grows with their square (a median of 100001 px ran for more than ten minutes).
DETECTION_MAXIMA = {
    "min_area_mm2": 250_000.0,
    "max_area_mm2": 250_000.0,  # half a metre squared: larger is not a block
    "clahe_clip": 40.0,
    "clahe_tile": 64,
    "median_px": 31,
    "opening_px": 31,
}
MAX_BLOCK_MM = 500.0
#: A colour name given on the command line (`blocks tune --name`): a TOML bare key, so it is
#: written as `[colours.NAME]` and read back as itself.
COLOUR_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_-]{0,31}")
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")
#: What TOML allows neither in a comment nor unescaped in a string: control characters but tab.
_CONTROL = re.compile(r"[\x00-\x08\x0a-\x1f\x7f]")
#: ... and, in a comment, lone surrogates (undecodable bytes of a path) that UTF-8 cannot hold.
_COMMENT_UNSAFE = re.compile(r"[\x00-\x08\x0a-\x1f\x7f\ud800-\udfff]")


@dataclass(frozen=True)
class ColourRange:
    name: str
    h: tuple[int, int]  # inclusive; h[0] > h[1] wraps through 0
    s: tuple[int, int]
    v: tuple[int, int]

    @property
    def wraps(self) -> bool:
        return self.h[0] > self.h[1]


@dataclass(frozen=True)
class DetectionSettings:
    min_area_mm2: float = 150.0  # smaller blobs are noise (a small triangle is ~400 mm^2)
    max_area_mm2: float = 6000.0  # larger ones are not a block (an arm, a hand, a sheet)
    clahe_clip: float = 2.0
    clahe_tile: int = 8
    median_px: int = 5
    opening_px: int = 3


@dataclass(frozen=True)
class ColourProfile:
    colours: tuple[ColourRange, ...]
    sizes_m: dict[str, float]  # size class -> cube edge (also the block height)
    table_bgr: tuple[float, float, float] | None = None
    detection: DetectionSettings = field(default_factory=DetectionSettings)
    path: Path | None = None


def _hsv_interval(table: _Table, name: str, top: int) -> tuple[int, int]:
    lo, hi = table.numbers(name, 2)
    if not (0 <= lo <= top and 0 <= hi <= top) or lo != int(lo) or hi != int(hi):
        raise table.fail(name, f"[min, max] integers within 0..{top}", [lo, hi])
    return int(lo), int(hi)


def _colour(name: str, table: _Table) -> ColourRange:
    h = _hsv_interval(table, "h", 179)
    s, v = _hsv_interval(table, "s", 255), _hsv_interval(table, "v", 255)
    for key, (lo, hi) in (("s", s), ("v", v)):
        if lo > hi:
            raise table.fail(key, "[min, max] with min <= max", [lo, hi])
    return ColourRange(name, h, s, v)


def parse_colour_profile(data: dict, path: Path) -> ColourProfile:
    root = _Table(data, path)
    colours_table = root.table("colours")
    if not colours_table.data:
        raise root.fail("colours", "at least one [colours.NAME] table")
    colours = tuple(_colour(n, colours_table.table(n)) for n in colours_table.data)
    sizes = root.table("sizes")
    if not sizes.data:
        raise root.fail("sizes", "at least one size class, e.g. small_mm = 25")
    sizes_m = {}
    for key in sizes.data:
        if not key.endswith("_mm"):
            raise sizes.fail(key, "a key NAME_mm (the cube edge in millimetres)")
        edge_mm = sizes.number(key, positive=True)
        if edge_mm > MAX_BLOCK_MM:
            raise sizes.fail(key, f"a cube edge of at most {MAX_BLOCK_MM:g} mm", edge_mm)
        sizes_m[key[: -len("_mm")]] = edge_mm / 1000.0
    table_bgr = None
    if "white_balance" in data:
        wb = root.table("white_balance")
        table_bgr = wb.numbers("table_bgr", 3)
        if not all(0 < c <= 255 for c in table_bgr):
            raise wb.fail("table_bgr", "three values in (0, 255]", list(table_bgr))
    detection = DetectionSettings()
    if "detection" in data:
        d = root.table("detection")
        detection = DetectionSettings(
            min_area_mm2=d.number("min_area_mm2", detection.min_area_mm2, positive=True),
            max_area_mm2=d.number("max_area_mm2", detection.max_area_mm2, positive=True),
            clahe_clip=d.number("clahe_clip", detection.clahe_clip, positive=True),
            clahe_tile=d.integer("clahe_tile", detection.clahe_tile, minimum=1),
            median_px=d.integer("median_px", detection.median_px, minimum=1),
            opening_px=d.integer("opening_px", detection.opening_px, minimum=1),
        )
        if detection.median_px % 2 == 0:
            raise d.fail("median_px", "an odd number of pixels", detection.median_px)
        for key, top in DETECTION_MAXIMA.items():
            if getattr(detection, key) > top:
                raise d.fail(key, f"at most {top:g} (a larger one only slows detection down)",
                             getattr(detection, key))
        if detection.min_area_mm2 >= detection.max_area_mm2:
            raise d.fail("min_area_mm2", f"less than max_area_mm2 {detection.max_area_mm2:g}",
                         detection.min_area_mm2)
    return ColourProfile(colours, sizes_m, table_bgr, detection, path)


def resolve_colour_profile_path(name_or_path: str | os.PathLike[str]) -> Path:
    """A path as given, or a bare name looked up as profiles/colours/NAME.toml."""
    text = str(name_or_path)
    if os.sep in text or text.endswith(".toml"):
        return Path(text)
    return profiles_dir() / "colours" / f"{text}.toml"


def load_colour_profile(name_or_path: str | os.PathLike[str] = "default") -> ColourProfile:
    path = resolve_colour_profile_path(name_or_path)
    return parse_colour_profile(_read_toml(path), path)


def _list(values: tuple[float, ...] | tuple[int, ...]) -> str:
    return "[" + ", ".join(f"{v:g}" for v in values) + "]"


def _toml_key(name: str) -> str:
    """`name` as a TOML key: bare when it may be, else a basic string with escapes (a
    profile loaded with a quoted colour name is written back with the same name)."""
    if _BARE_KEY.fullmatch(name):
        return name
    escaped = name.replace("\\", "\\\\").replace('"', '\\"')
    return '"' + _CONTROL.sub(lambda m: f"\\u{ord(m.group()):04x}", escaped) + '"'


def format_colour_profile(profile: ColourProfile, comment: str = "") -> str:
    """TOML text of a profile (comment lines first), readable back by `load_colour_profile`."""
    lines = [f"# {_COMMENT_UNSAFE.sub('?', line)}" for line in comment.split("\n")]
    lines.append("# Colour ranges for roboeye.vision.blocks: OpenCV HSV (H 0-179, S, V 0-255);")
    lines.append("# a hue range with min > max wraps through 0 (red).")
    if profile.table_bgr is not None:
        lines += ["", "[white_balance]", f"table_bgr = {_list(profile.table_bgr)}"]
    d = profile.detection
    lines += [
        "",
        "[detection]",
        f"min_area_mm2 = {d.min_area_mm2:g}",
        f"max_area_mm2 = {d.max_area_mm2:g}",
        f"clahe_clip = {d.clahe_clip:g}",
        f"clahe_tile = {d.clahe_tile}",
        f"median_px = {d.median_px}",
        f"opening_px = {d.opening_px}",
        "",
        "[sizes]",
    ]
    lines += [f"{name}_mm = {edge * 1000:g}" for name, edge in profile.sizes_m.items()]
    for colour in profile.colours:
        lines += [
            "",
            f"[colours.{_toml_key(colour.name)}]",
            f"h = {_list(colour.h)}",
            f"s = {_list(colour.s)}",
            f"v = {_list(colour.v)}",
        ]
    return "\n".join(lines) + "\n"


def save_colour_profile(
    path: str | os.PathLike[str], profile: ColourProfile, comment: str = ""
) -> None:
    """Write atomically: a crash never leaves a half-written profile."""
    text = format_colour_profile(profile, comment)
    try:
        parse_colour_profile(tomllib.loads(text), Path(path))
    except ProfileError as error:  # a bug here must not reach the disk
        raise AssertionError(f"formatted profile does not parse: {error}") from error
    atomic_write_text(path, text)
