"""`roboeye render-scenes`: a data set in rendered-sample's layout that OpenCV agrees with."""

from __future__ import annotations

import json

import cv2
import numpy as np

from roboeye.calibration.camera_file import load_camera, save_camera_ros
from roboeye.cli import main

from .conftest import WEBCAM_DIST, make_camera


def test_render_scenes_writes_images_camera_and_ground_truth(tmp_path, capsys):
    camera_file = tmp_path / "cam.yaml"
    save_camera_ros(camera_file, make_camera(640, 480, dist=WEBCAM_DIST))
    out = tmp_path / "set"
    status = main(["render-scenes", str(out), "--count", "3", "--seed", "4", "--camera",
                   str(camera_file), "--markers", "3", "--distractor-fraction", "0.34"])
    assert status == 0
    gt = json.loads((out / "gt.json").read_text())
    assert gt["dictionary"] == "DICT_4X4_50" and len(gt["images"]) == 3
    assert load_camera(out / gt["camera"]).width == 640
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    counts = []
    for entry in gt["images"]:
        image = cv2.imread(str(out / entry["file"]))
        assert image.shape == (480, 640, 3)
        corners, ids, _ = detector.detectMarkers(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY))
        found = {} if ids is None else dict(zip(np.ravel(ids).tolist(), corners, strict=True))
        assert set(found) == {m["id"] for m in entry["markers"]}
        for marker in entry["markers"]:
            # OpenCV without refinement: whole-pixel corners.
            assert np.abs(found[marker["id"]].reshape(4, 2) - marker["corners"]).max() < 1.5
        counts.append(len(entry["markers"]))
    assert sorted(counts) == [0, 3, 3]
    assert f"{out}: 3 markers image(s), camera.yaml, gt.json" in capsys.readouterr().out


def test_render_scenes_reports_bad_input(tmp_path, capsys):
    assert main(["render-scenes", str(tmp_path), "--count", "0"]) == 2
    assert "argument --count: '0'" in capsys.readouterr().err
    assert main(["render-scenes", str(tmp_path), "--camera", str(tmp_path / "no.yaml")]) == 2
    assert "no.yaml" in capsys.readouterr().err
