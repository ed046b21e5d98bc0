"""`roboeye detect` and `roboeye markers print`: the JSON contract and the bad inputs."""

from __future__ import annotations

import json

import numpy as np
from PIL import Image

from roboeye.cli import main
from roboeye.vision.detector import MarkerDetector, marker_lengths_from_profiles

from .conftest import SAMPLE

IMAGE = str(SAMPLE / "rendered-sample_01.jpg")
CAMERA = str(SAMPLE / "camera.yaml")


def _lines(capsys) -> tuple[list[dict], str]:
    out, err = capsys.readouterr()
    return [json.loads(line) for line in out.splitlines()], err


def test_json_line_format(capsys, sample) -> None:
    status = main(
        [
            "detect",
            IMAGE,
            "--camera",
            CAMERA,
            "--dictionary",
            "DICT_4X4_50",
            "--marker-length",
            "0.04",
            "--json",
        ]
    )
    assert status == 0
    (line,), _ = _lines(capsys)
    assert set(line) == {"image", "markers", "timing_ms"} and line["image"] == IMAGE
    assert {"total", "roi_extraction", "roi_refinement", "roi_matching", "pose_estimation"} <= set(
        line["timing_ms"]
    )
    truth = sample.images[1].markers
    assert sorted(m["id"] for m in line["markers"]) == sorted(truth)
    for m in line["markers"]:
        assert set(m) == {"id", "corners", "rvec", "tvec", "reprojection_error_px"}
        assert np.allclose(m["corners"], truth[m["id"]]["corners"], atol=0.5)  # TL, TR, BR, BL
        assert len(m["rvec"]) == 3 and 0.3 < m["tvec"][2] < 1.2


def test_without_camera_no_pose_and_opencv_method(capsys) -> None:
    assert (
        main(["detect", IMAGE, "--dictionary", "DICT_4X4_50", "--json", "--method", "opencv"]) == 0
    )
    (line,), _ = _lines(capsys)
    assert line["markers"] and all(set(m) == {"id", "corners"} for m in line["markers"])
    assert (
        main(
            [
                "detect",
                IMAGE,
                "--dictionary",
                "DICT_4X4_50",
                "--json",
                "--camera",
                CAMERA,
                "--extraction",
                "canny-dfs",
                "--refinement",
                "rdp",
            ]
        )
        == 0
    )
    (line,), _ = _lines(capsys)  # a camera but no length: still no pose
    assert len(line["markers"]) == 8 and all("rvec" not in m for m in line["markers"])


def test_one_bad_image_among_good_ones(capsys, tmp_path) -> None:
    bad = tmp_path / "broken.jpg"
    bad.write_bytes(b"not a jpeg")
    status = main(
        [
            "detect",
            IMAGE,
            str(bad),
            str(tmp_path / "missing.png"),
            IMAGE,
            "--dictionary",
            "DICT_4X4_50",
            "--json",
            "--draw",
            str(tmp_path / "out"),
        ]
    )
    assert status == 2
    lines, err = _lines(capsys)
    assert [line["image"] for line in lines] == [IMAGE, IMAGE]
    assert err.splitlines() == [
        f"roboeye detect: {bad}: cannot read image (missing or not an image file)",
        f"roboeye detect: {tmp_path / 'missing.png'}: cannot read image (missing or not an "
        "image file)",
        f"roboeye detect: --draw {tmp_path / 'out'}: nothing written",
    ]
    assert not (tmp_path / "out").exists()  # a failed run writes no drawings (issue 11)


def _detect(*args: str) -> int:
    return main(["detect", IMAGE, "--dictionary", "DICT_4X4_50", *args])


def test_missing_camera_unknown_dictionary_bad_length(capsys, tmp_path) -> None:
    assert _detect("--camera", str(tmp_path / "nope.yaml")) == 2
    assert "nope.yaml: camera file not found" in capsys.readouterr().err
    assert main(["detect", IMAGE, "--dictionary", "DICT_9X9_7"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("roboeye detect: unknown dictionary 'DICT_9X9_7'")
    assert err.count("\n") == 1
    assert _detect("--marker-length", "-1") == 2
    assert "argument --marker-length: '-1'" in capsys.readouterr().err


def test_lengths_from_object_profiles(capsys) -> None:
    image = str(SAMPLE / "rendered-sample_00.jpg")  # holds ids 1 and 2, two profiled cubes
    args = ["detect", image, "--dictionary", "DICT_4X4_50", "--camera", CAMERA, "--json"]
    assert main([*args, "--objects", "profiles/objects"]) == 0
    (line,), _ = _lines(capsys)
    known = marker_lengths_from_profiles("profiles/objects")
    with_pose = {m["id"] for m in line["markers"] if "tvec" in m}
    assert with_pose == {m["id"] for m in line["markers"]} & set(known) and len(with_pose) >= 2
    # The pose scales with the profile's length: same direction, distance x length ratio.
    assert main([*args, "--marker-length", "0.01"]) == 0
    (unit,), _ = _lines(capsys)
    for m in line["markers"]:
        if m["id"] in with_pose:
            ref = next(u for u in unit["markers"] if u["id"] == m["id"])
            assert np.allclose(np.array(m["tvec"]), np.array(ref["tvec"]) * known[m["id"]] / 0.01)


def test_markers_print_png_and_pdf(capsys, tmp_path) -> None:
    png = tmp_path / "m.png"
    assert (
        main(
            [
                "markers",
                "print",
                "--dictionary",
                "DICT_4X4_50",
                "--ids",
                "7",
                "--length-mm",
                "40",
                "--dpi",
                "300",
                "--output",
                str(png),
            ]
        )
        == 0
    )
    with Image.open(png) as image:
        dpi = float(image.info["dpi"][0])
        pixels = np.asarray(image.convert("L"))
    dark_cols = np.flatnonzero((pixels < 128).any(axis=0))
    assert abs((dark_cols[-1] - dark_cols[0] + 1) / dpi * 25.4 - 40.0) < 1e-6
    page = np.full((2400, 2400), 255, np.uint8)  # a marker's side is at most diag / 5
    page[100 : 100 + pixels.shape[0], 100 : 100 + pixels.shape[1]] = pixels
    assert [m.marker_id for m in MarkerDetector("DICT_4X4_50").detect(page).markers] == [7]
    pdf = tmp_path / "m.pdf"
    assert (
        main(
            [
                "markers",
                "print",
                "--dictionary",
                "DICT_APRILTAG_36h11",
                "--ids",
                "0-2",
                "--length-mm",
                "50",
                "--output",
                str(pdf),
            ]
        )
        == 0
    )
    assert pdf.read_bytes().startswith(b"%PDF") and pdf.read_bytes().count(b"/Type /Page\n") == 3
    assert (
        main(
            [
                "markers",
                "print",
                "--dictionary",
                "DICT_4X4_50",
                "--ids",
                "49-50",
                "--length-mm",
                "40",
                "--output",
                str(tmp_path),
            ]
        )
        == 2
    )
    assert "ids 0..49" in capsys.readouterr().err
