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
    assert set(line) == {"image", "t", "markers", "timing_ms"} and line["image"] == IMAGE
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
    # Three 50 mm markers share one page.
    assert pdf.read_bytes().startswith(b"%PDF") and pdf.read_bytes().count(b"/Type /Page\n") == 1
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


def test_json_lines_carry_the_capture_time_and_feed_track_directly(tmp_path) -> None:
    """"t" is the file's modification time, or index / --fps; `detect --json | track` needs
    no jq (real processes and a real pipe)."""
    import os
    import shutil
    import subprocess
    import sys

    frames = []
    for index, mtime in enumerate((1_700_000_000.25, 1_700_000_000.5, 1_700_000_001.0)):
        frame = tmp_path / f"frame_{index}.jpg"
        shutil.copy(IMAGE, frame)
        os.utime(frame, (mtime, mtime))
        frames.append(str(frame))
    base = [sys.executable, "-m", "roboeye.cli", "detect", *frames, "--camera", CAMERA,
            "--dictionary", "DICT_4X4_50", "--marker-length", "0.04", "--json"]
    by_mtime = subprocess.run(base, capture_output=True, text=True, timeout=120, check=True)
    assert [json.loads(x)["t"] for x in by_mtime.stdout.splitlines()] == [
        1_700_000_000.25, 1_700_000_000.5, 1_700_000_001.0]
    detect = subprocess.Popen([*base, "--fps", "8"], stdout=subprocess.PIPE)
    track = subprocess.run([sys.executable, "-m", "roboeye.cli", "track", "--camera", CAMERA],
                           stdin=detect.stdout, capture_output=True, text=True, timeout=120)
    assert detect.wait(timeout=120) == 0 and track.returncode == 0, track.stderr
    records = [json.loads(x) for x in track.stdout.splitlines()]
    assert [r["t"] for r in records] == [0.0, 0.125, 0.25]
    assert {t["state"] for t in records[-1]["tracks"]} == {"confirmed"}
    assert len(records[-1]["tracks"]) == len(json.loads(by_mtime.stdout.splitlines()[0])["markers"])


def test_fps_must_be_positive(capsys) -> None:
    assert main(["detect", IMAGE, "--dictionary", "DICT_4X4_50", "--json", "--fps", "0"]) == 2
    assert "argument --fps: '0': expected a number in" in capsys.readouterr().err


def test_markers_are_tiled_on_a4_pages_at_their_size(tmp_path) -> None:
    from roboeye.vision.dictionary import load_dictionary
    from roboeye.vision.markers_print import A4_MM, marker_sheets

    dictionary = load_dictionary("DICT_4X4_50")
    ids = list(range(3, 27))  # 24 markers of 35 mm: 4 x 5 on the first page, 4 on the next
    pages = marker_sheets(dictionary, ids, 35.0, 5.0, 150.0)
    assert len(pages) == 2
    found = []
    for page, dpi in pages:
        assert abs(page.width / dpi * 25.4 - A4_MM[0]) < 0.3
        pixels = np.asarray(page)
        markers = MarkerDetector("DICT_4X4_50").detect(pixels).markers
        for marker in markers:
            side_px = np.linalg.norm(marker.corners_px[1] - marker.corners_px[0])
            assert abs(side_px / dpi * 25.4 - 35.0) < 0.5
        found += sorted(m.marker_id for m in markers)
    assert found == ids
    pdf = tmp_path / "sheet.pdf"
    assert main(["markers", "print", "--dictionary", "DICT_4X4_50", "--ids", "3-26",
                 "--length-mm", "35", "--dpi", "150", "--output", str(pdf)]) == 0
    assert pdf.read_bytes().count(b"/Type /Page\n") == 2


def test_a_marker_larger_than_the_page_is_an_error(capsys, tmp_path) -> None:
    pdf = tmp_path / "big.pdf"
    assert main(["markers", "print", "--dictionary", "DICT_4X4_50", "--ids", "1",
                 "--length-mm", "300", "--output", str(pdf)]) == 2
    error = capsys.readouterr().err
    assert "--length-mm 300: a marker that large does not fit on an A4 page" in error
    assert error.count("\n") == 1 and not pdf.exists()
    # The largest size it names does fit.
    largest = float(error.split("at most ")[1].split(" mm")[0])
    assert main(["markers", "print", "--dictionary", "DICT_4X4_50", "--ids", "1",
                 "--length-mm", f"{largest:g}", "--dpi", "100", "--output", str(pdf)]) == 0
