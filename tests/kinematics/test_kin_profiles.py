"""Robot/object profile loading, validation messages, servo mapping and the zero writer."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from roboeye.errors import ProfileError
from roboeye.profiles import (
    find_object,
    joints_to_servo_deg,
    load_object_profiles,
    load_robot_profile,
    profiles_dir,
    servo_deg_to_joints,
    write_joint_zero_offsets,
)

ROBOTS = ["braccio", "visarm", "rx200"]


@pytest.mark.parametrize("name", ROBOTS)
def test_shipped_profiles_load_in_si(name: str) -> None:
    profile = load_robot_profile(name)
    assert profile.n_joints == 5
    assert len(profile.home_servo_deg) == 6
    assert profile.within_limits(profile.home_joints_rad)
    assert all(j.limits_rad[0] < j.limits_rad[1] < 2 * math.pi for j in profile.joints)
    assert 0.1 < profile.tool_length_m < 0.3


def test_braccio_values_from_roboeye() -> None:
    p = load_robot_profile("braccio")
    assert [j.d_m for j in p.joints] == pytest.approx([0.071, 0, 0, 0, 0.195])
    assert [j.a_m for j in p.joints] == pytest.approx([0, 0.125, 0.125, 0, 0])
    assert p.max_keypoints == 170
    assert (p.step_delay_ms_min, p.step_delay_ms_max) == (10, 30)
    assert (p.gripper.servo_open_deg, p.gripper.servo_closed_deg) == (10, 73)
    # Shoulder servo 15..165 limits the joint to +-75 degrees.
    assert np.degrees(p.joints[1].limits_rad) == pytest.approx([-75, 75])


def test_servo_range_narrows_joint_limits(tmp_path: Path) -> None:
    text = (profiles_dir() / "robots" / "braccio.toml").read_text()
    path = tmp_path / "b.toml"
    path.write_text(text.replace("servo_zero_deg = 90", "servo_zero_deg = 80", 1))
    base = load_robot_profile(path).joints[0]
    # servo 0..180 with zero 80 allows q in [-80, 100], intersected with [-90, 90].
    assert np.degrees(base.limits_rad) == pytest.approx([-80, 90])


@pytest.mark.parametrize("name", ROBOTS)
@settings(max_examples=30, deadline=None)
@given(data=st.data())
def test_servo_joint_round_trip(name: str, data: st.DataObject) -> None:
    p = load_robot_profile(name)
    q = np.array([data.draw(st.floats(*j.limits_rad)) for j in p.joints])
    servo = joints_to_servo_deg(p, q)
    assert np.allclose(servo_deg_to_joints(p, servo), q, atol=1e-12)
    for s, j in zip(servo, p.joints, strict=True):
        assert j.servo_limits_deg[0] - 1e-9 <= s <= j.servo_limits_deg[1] + 1e-9


def test_visarm_signs_follow_its_dh_rows() -> None:
    p = load_robot_profile("visarm")
    # Visarm's row 3 is -theta3: servo +30 is q3 = -30 degrees.
    q = servo_deg_to_joints(p, [0, 0, 30, 0, 0])
    assert np.degrees(q) == pytest.approx([0, 0, -30, 0, 0])


def _broken(tmp_path: Path, old: str, new: str) -> Path:
    text = (profiles_dir() / "robots" / "braccio.toml").read_text()
    assert old in text
    path = tmp_path / "broken.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        ("a_mm = 125", 'a_mm = "long"', "joints[1].a_mm': expected a finite number"),
        ("limits_deg = [-75, 75]", "limits_deg = [75, -75]", "joints[1].limits_deg"),
        ("servo_sign = 1", "servo_sign = 2", "joints[0].servo_sign': expected 1 or -1"),
        ("max_keypoints = 170", "max_keypoints = 1.5", "motion.max_keypoints': expected an int"),
        ("home_servo_deg = [90, 90, 90, 90, 90, 73]", "home_servo_deg = [90, 90]",
         "home_servo_deg': expected a list of 6 numbers"),
        ("home_servo_deg = [90, 90, 90, 90, 90, 73]", "home_servo_deg = [90, 5, 90, 90, 90, 73]",
         "entry 1 within its servo limits"),
        ("servo_open_deg = 10", "servo_open_deg = 5", "gripper.servo_open_deg"),
        ("open_width_mm = 90", "open_width_mm = -90", "gripper.open_width_mm': expected a num"),
        ("tool_length_mm = 195", "tool_length_mm = 300", "tool_length_mm': expected at most"),
        ("d_mm = 71\n", "", "joints[0].d_mm': expected a value (missing)"),
        ("default = 30", "default = 50", "step_delay_ms.default"),
    ],
)
def test_validation_names_file_and_key(tmp_path: Path, old: str, new: str, expected: str) -> None:
    path = _broken(tmp_path, old, new)
    with pytest.raises(ProfileError) as info:
        load_robot_profile(path)
    assert str(path) in str(info.value)
    assert expected in str(info.value)


def test_bad_toml_and_unknown_name(tmp_path: Path) -> None:
    path = tmp_path / "x.toml"
    path.write_text("name = [")
    with pytest.raises(ProfileError, match="not valid TOML"):
        load_robot_profile(path)
    with pytest.raises(ProfileError, match=r"not found .*braccio"):
        load_robot_profile("no-such-robot")


def test_object_profiles() -> None:
    objects = load_object_profiles()
    cube = objects["aruco-cube-40"]
    assert cube.marker_length_m == pytest.approx(0.030)
    assert cube.offset_z_m == pytest.approx(-0.020)
    assert find_object(objects, 2) is cube
    assert find_object(objects, "2") is cube
    assert objects["block-small"].marker_id is None
    with pytest.raises(ProfileError, match="no such object"):
        find_object(objects, "teapot")


def test_object_validation(tmp_path: Path) -> None:
    shutil.copy(profiles_dir() / "objects" / "aruco_cubes.toml", tmp_path / "a.toml")
    (tmp_path / "b.toml").write_text(
        '[[objects]]\nname = "dup"\nmarker_id = 2\nmarker_length_mm = 30\noffset_r_mm = 0\n'
        "offset_z_mm = 0\noffset_ef_mm = 0\ngrasp_width_mm = 30\n"
    )
    with pytest.raises(ProfileError, match=r"b.toml: key 'objects\[0\].marker_id'.*aruco-cube-40"):
        load_object_profiles(tmp_path)
    (tmp_path / "b.toml").write_text('[[objects]]\nname = "x"\noffset_r_mm = 0\n')
    with pytest.raises(ProfileError, match="exactly one of marker_id or block_class"):
        load_object_profiles(tmp_path)


def test_write_joint_zero_offsets_keeps_the_rest(tmp_path: Path) -> None:
    source = profiles_dir() / "robots" / "braccio.toml"
    path = tmp_path / "braccio.toml"
    shutil.copy(source, path)
    write_joint_zero_offsets(path, [87, 81.5, 99, 95, 90])
    profile = load_robot_profile(path)
    assert [j.servo_zero_deg for j in profile.joints] == [87, 81.5, 99, 95, 90]
    old_lines = source.read_text().splitlines()
    new_lines = path.read_text().splitlines()
    changed = [(a, b) for a, b in zip(old_lines, new_lines, strict=True) if a != b]
    assert len(changed) == 4  # the fifth zero stays 90
    assert all("servo_zero_deg" in a and "servo_zero_deg" in b for a, b in changed)
    assert not list(tmp_path.glob(".braccio.toml.*"))  # no temp file left behind


def test_write_joint_zero_offsets_rejects_bad_values(tmp_path: Path) -> None:
    path = tmp_path / "braccio.toml"
    shutil.copy(profiles_dir() / "robots" / "braccio.toml", path)
    before = path.read_text()
    with pytest.raises(ProfileError, match="expected 5 finite numbers"):
        write_joint_zero_offsets(path, [90, 90])
    # A zero that leaves the home pose outside the joint limits is refused, file untouched.
    with pytest.raises(ProfileError, match="home_servo_deg"):
        write_joint_zero_offsets(path, [90, 170, 90, 90, 90])
    assert path.read_text() == before
