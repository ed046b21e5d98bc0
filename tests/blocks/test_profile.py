from __future__ import annotations

import pytest

from roboeye.errors import ProfileError
from roboeye.vision.blocks_profile import (
    format_colour_profile,
    load_colour_profile,
    save_colour_profile,
)

GOOD = """
[white_balance]
table_bgr = [100, 120, 150]
[sizes]
small_mm = 25
[colours.red]
h = [170, 8]
s = [100, 255]
v = [40, 255]
"""


def test_default_profile_has_six_colours_and_armlab_sizes() -> None:
    profile = load_colour_profile("default")
    assert [c.name for c in profile.colours] == [
        "red",
        "orange",
        "yellow",
        "green",
        "blue",
        "purple",
    ]
    assert profile.sizes_m == {"small": 0.025, "large": 0.038}
    red = profile.colours[0]
    assert red.wraps and not profile.colours[1].wraps


def test_roundtrip_and_atomic_save(tmp_path) -> None:
    path = tmp_path / "p.toml"
    path.write_text(GOOD)
    profile = load_colour_profile(path)
    out = tmp_path / "sub" / "copy.toml"
    save_colour_profile(out, profile, comment="a test")
    again = load_colour_profile(out)
    assert again.colours == profile.colours and again.sizes_m == profile.sizes_m
    assert again.table_bgr == profile.table_bgr
    assert out.read_text().startswith("# a test\n")
    assert [p.name for p in out.parent.iterdir()] == ["copy.toml"]  # no temp file left
    assert format_colour_profile(again) == format_colour_profile(profile)


@pytest.mark.parametrize(
    "change, key",
    [
        (("h = [170, 8]", "h = [170, 200]"), "colours.red.h"),
        (("s = [100, 255]", "s = [200, 100]"), "colours.red.s"),
        (("v = [40, 255]", 'v = "bright"'), "colours.red.v"),
        (("small_mm = 25", "small = 25"), "sizes.small"),
        (("small_mm = 25", "small_mm = -3"), "sizes.small_mm"),
        (("table_bgr = [100, 120, 150]", "table_bgr = [100, 0, 150]"), "white_balance.table_bgr"),
        (("[sizes]", "[detection]\nmedian_px = 4\n[sizes]"), "detection.median_px"),
    ],
)
def test_bad_values_name_the_file_and_key(tmp_path, change, key) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(GOOD.replace(*change))
    with pytest.raises(ProfileError) as info:
        load_colour_profile(path)
    assert str(path) in str(info.value) and f"'{key}'" in str(info.value)


def test_missing_and_malformed_files(tmp_path) -> None:
    with pytest.raises(ProfileError, match="profile file not found"):
        load_colour_profile(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[colours\n")
    with pytest.raises(ProfileError, match="not valid TOML"):
        load_colour_profile(bad)
    empty = tmp_path / "empty.toml"
    empty.write_text("[sizes]\nsmall_mm = 25\n[colours]\n")
    with pytest.raises(ProfileError, match="'colours'"):
        load_colour_profile(empty)
