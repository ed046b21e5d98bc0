"""Dictionaries: OpenCV's predefined sets by name, custom JSON files, bad files."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from roboeye.errors import UserError
from roboeye.vision.detector import MarkerDetector
from roboeye.vision.dictionary import PREDEFINED_NAMES, load_dictionary, minimum_distance


@pytest.mark.parametrize("name", PREDEFINED_NAMES)
def test_predefined_matches_opencv(name: str) -> None:
    d = load_dictionary(name)
    cv_dict = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
    assert len(d) == len(cv_dict.bytesList)
    assert d.marker_size == cv_dict.markerSize
    for marker_id in (0, len(d) - 1):
        expected = cv_dict.generateImageMarker(marker_id, (d.marker_size + 2) * 3)
        assert np.array_equal(d.marker_image(marker_id, 3), expected)


def test_names_are_case_and_prefix_insensitive() -> None:
    assert load_dictionary("apriltag_36h11") is load_dictionary("DICT_APRILTAG_36h11")


def test_match_finds_rotated_markers() -> None:
    d = load_dictionary("DICT_5X5_100")
    grids = np.stack([np.rot90(d.bits[17], k) for k in range(4)])
    grids[2, 0, 0] ^= 1  # one flipped bit
    ids, rotations, distances = d.match(grids)
    assert list(ids) == [17] * 4
    assert list(rotations) == [0, 1, 2, 3]
    assert list(distances) == [0, 0, 1, 0]


def _write(tmp_path, doc) -> str:
    path = tmp_path / "custom.json"
    path.write_text(json.dumps(doc))
    return str(path)


def test_custom_dictionary_file_detects(tmp_path) -> None:
    rng = np.random.default_rng(3)
    bits = []
    while len(bits) < 6:  # random 7x7 markers far apart, like RoboEye's hand-made set
        candidate = rng.integers(0, 2, (7, 7)).astype(np.uint8)
        if minimum_distance(np.stack([*bits, candidate])) >= 9:
            bits.append(candidate)
    doc = {
        "name": "hand-7x7",
        "marker_size": 7,
        "markers": [["".join(str(b) for b in row) for row in m] for m in bits],
    }
    d = load_dictionary(_write(tmp_path, doc))
    assert d.name == "hand-7x7" and len(d) == 6 and d.max_correction_bits >= 4
    image = np.full((800, 800), 255, np.uint8)  # Table III: sides <= diag / 5 = 226 px
    image[110:290, 110:290] = d.marker_image(4, 20)
    image = cv2.GaussianBlur(image, (0, 0), 1.0)
    for method in ("roboeye", "opencv"):
        found = MarkerDetector(d, method=method).detect(image).markers
        assert [m.marker_id for m in found] == [4]
        assert np.allclose(found[0].corners_px[0], (109.5, 109.5), atol=0.5)


@pytest.mark.parametrize(
    "doc, message",
    [
        ({"marker_size": 4}, "marker_size' and 'markers"),
        ({"marker_size": 4, "markers": [["0101", "01"]]}, "markers[0]"),
        ({"marker_size": 2, "markers": [["01", "10"], ["10", "01"]]}, "identical"),
        ({"marker_size": 1, "markers": [["1"]]}, "2..16"),
    ],
)
def test_bad_custom_files(tmp_path, doc, message) -> None:
    with pytest.raises(UserError, match=message.replace("[", r"\[")):
        load_dictionary(_write(tmp_path, doc))


def test_unknown_name_and_missing_file(tmp_path) -> None:
    with pytest.raises(UserError, match="unknown dictionary 'DICT_4X4_51'"):
        load_dictionary("DICT_4X4_51")
    with pytest.raises(UserError, match="not found"):
        load_dictionary(str(tmp_path / "missing.json"))
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(UserError, match="not valid JSON"):
        load_dictionary(str(tmp_path / "broken.json"))
