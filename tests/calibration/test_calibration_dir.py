"""The calibration directory: written atomically, read back exactly, bad files named."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from roboeye.calibration.calibration_dir import (
    RobotCalibration,
    load_calibration_dir,
    load_extrinsics,
    load_robot_calibration,
    save_extrinsics,
    save_robot_calibration,
)
from roboeye.calibration.camera_file import save_camera_ros
from roboeye.calibration.extrinsics import Extrinsics
from roboeye.errors import CalibrationFileError
from roboeye.geometry import look_at, make_transform, rpy_to_matrix

from .rendered import make_camera

T_CAM_WORLD = look_at([0.3, -0.4, 0.5], [0.1, 0.1, 0.0])
T_ROBOT_WORLD = make_transform(rpy_to_matrix(0, 0, 0.25), [0.1, -0.2, 0.0])


def _write_dir(directory: Path, robot_world=T_ROBOT_WORLD) -> None:
    save_camera_ros(directory / "camera.yaml", make_camera(1280, 720))
    save_extrinsics(directory / "extrinsics.yaml",
                    Extrinsics(T_CAM_WORLD, 0.123, 54, 1280, 720, "9x6 checkerboard"))
    T_robot_cam = T_ROBOT_WORLD @ np.linalg.inv(T_CAM_WORLD)
    save_robot_calibration(directory / "robot.yaml", RobotCalibration(
        "fixed", T_robot_cam, None, np.eye(4), robot_world, 0.4, 20, "test"))


def test_round_trip_is_exact(tmp_path: Path) -> None:
    _write_dir(tmp_path)
    loaded = load_calibration_dir(tmp_path)
    assert np.array_equal(loaded.extrinsics.T_cam_world, T_CAM_WORLD)
    assert loaded.extrinsics.reprojection_error_px == 0.123
    assert np.array_equal(loaded.robot.T_robot_world, T_ROBOT_WORLD)
    assert loaded.robot.T_gripper_cam is None and loaded.robot.n_poses == 20
    np.testing.assert_allclose(loaded.T_robot_world(), T_ROBOT_WORLD)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "camera.yaml", "extrinsics.yaml", "robot.yaml"]  # no temp files left behind


def test_robot_world_from_the_camera_chain(tmp_path: Path) -> None:
    _write_dir(tmp_path, robot_world=None)
    np.testing.assert_allclose(load_calibration_dir(tmp_path).T_robot_world(), T_ROBOT_WORLD,
                               atol=1e-12)


def test_image_size_mismatch_is_named(tmp_path: Path) -> None:
    _write_dir(tmp_path)
    save_camera_ros(tmp_path / "camera.yaml", make_camera(640, 360))
    with pytest.raises(CalibrationFileError, match=r"extrinsics.yaml: image size 1280x720 "
                                                   r"does not match camera.yaml \(640x360\)"):
        load_calibration_dir(tmp_path)


def test_stale_robot_file_is_named(tmp_path: Path) -> None:
    _write_dir(tmp_path)
    moved = T_CAM_WORLD.copy()
    moved[0, 3] += 0.01
    save_extrinsics(tmp_path / "extrinsics.yaml", Extrinsics(moved, 0.1, 54, 1280, 720, "x"))
    with pytest.raises(CalibrationFileError, match=r"robot.yaml: T_robot_world disagrees .* "
                                                   r"10.0 mm"):
        load_calibration_dir(tmp_path)


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (lambda text: text[: len(text) // 2], "not valid YAML|missing field|must be"),
        (lambda text: text.replace("image_width: 1280", "image_width: -3"), "image size"),
        (lambda text: text.replace("T_cam_world:", "T_cam_wrld:"), "missing field 'T_cam_world'"),
        (lambda text: "", "expected a mapping"),
    ],
)
def test_bad_extrinsics_files_are_named(tmp_path: Path, edit, expected: str) -> None:
    _write_dir(tmp_path)
    file = tmp_path / "extrinsics.yaml"
    file.write_text(edit(file.read_text()))
    with pytest.raises(CalibrationFileError, match=expected) as error:
        load_extrinsics(file)
    assert str(file) in str(error.value)


def test_non_rigid_and_bad_robot_files_are_named(tmp_path: Path) -> None:
    _write_dir(tmp_path)
    scaled = T_CAM_WORLD.copy()
    scaled[:3, :3] *= 1.1
    save_extrinsics(tmp_path / "e.yaml", Extrinsics(scaled, 0.1, 54, 1280, 720, "x"))
    with pytest.raises(CalibrationFileError, match="'T_cam_world' is not a rigid transform"):
        load_extrinsics(tmp_path / "e.yaml")
    robot = tmp_path / "robot.yaml"
    robot.write_text(robot.read_text().replace("mount: fixed", "mount: ceiling"))
    with pytest.raises(CalibrationFileError, match="mount 'ceiling'"):
        load_robot_calibration(robot)
    with pytest.raises(CalibrationFileError, match="calibration directory not found"):
        load_calibration_dir(tmp_path / "nowhere")
    (tmp_path / "camera.yaml").unlink()
    with pytest.raises(CalibrationFileError, match=r"camera\.yaml: camera file not found"):
        load_calibration_dir(tmp_path)
