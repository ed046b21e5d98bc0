"""Each RoboEye stage on the rendered sample, whose exact corners are known."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from roboeye.vision.dictionary import load_dictionary
from roboeye.vision.params import RoboEyeParams
from roboeye.vision.roi_extraction import adaptive_threshold, extract_rois
from roboeye.vision.roi_matching import match_rois, read_cells
from roboeye.vision.roi_refinement import refine_rois, validate_quads
from roboeye.vision.subpixel import COARSE_PASSES, refine_corners

METHODS = [(e, r) for e in ("adaptth-moore", "canny-dfs") for r in ("geometric", "rdp")]


def _nearest(quads: np.ndarray, corners: np.ndarray) -> float:
    """Largest corner distance of the quad best matching `corners` (any start corner)."""
    best = np.inf
    for quad in quads:
        for shift in range(4):
            best = min(best, np.linalg.norm(np.roll(quad, shift, 0) - corners, axis=1).max())
    return best


@pytest.mark.parametrize("extraction, refinement", METHODS)
def test_extraction_refinement_matching(sample, extraction, refinement) -> None:
    params = RoboEyeParams(roi_extraction_method=extraction, roi_refinement_method=refinement)
    dictionary = load_dictionary(sample.dictionary)
    for image in sample.images:
        rois = extract_rois(image.gray, params)
        quads = refine_rois(rois, params, image.gray.shape, ordered=extraction == "adaptth-moore")
        assert len(rois) > len(quads) >= len(image.markers)
        for marker in image.markers.values():
            corners = np.array(marker["corners"])
            # Integer boundary pixels found at half resolution: within a few pixels.
            assert _nearest(quads, corners) < 6.0
        # As in the detector: one coarse sub-pixel pass, then the cells are read.
        coarse, _, _ = refine_corners(image.gray, quads, 6, None, COARSE_PASSES)
        matches = match_rois(image.gray, coarse, dictionary, params)
        assert sorted(m.marker_id for m in matches) == sorted(image.markers)
        for m in matches:  # TL, TR, BR, BL in the marker's own order
            err = np.linalg.norm(m.corners_px - image.markers[m.marker_id]["corners"], axis=1)
            assert err.max() < 6.0


def test_adaptive_threshold_marks_the_black_border(sample) -> None:
    image = sample.images[0]
    dark = adaptive_threshold(image.gray, RoboEyeParams())
    for marker in image.markers.values():
        corners = np.array(marker["corners"])
        # A point one twelfth of the way from a corner to the centre lies on the border.
        u, v = np.round(corners[0] + (corners.mean(axis=0) - corners[0]) / 6).astype(int)
        assert dark[v, u] == 255


def test_validation_rejects_bad_quads() -> None:
    params = RoboEyeParams()
    square = np.array([[100.0, 100.0], [150.0, 100.0], [150.0, 150.0], [100.0, 150.0]])
    bad = {
        "square": square,
        "tiny": square / 20,
        "huge": square * 10,
        "concave": np.array([[100.0, 100], [150, 100], [110, 110], [100, 150]]),
        "trapezoid": np.array([[100.0, 100], [150, 100], [170, 150], [80, 150]]),
        "sliver": np.array([[100.0, 100], [150, 100], [190, 108], [140, 108]]),
        "self-crossing": square[[0, 2, 1, 3]],
    }
    ok = validate_quads(np.stack(list(bad.values())), params, image_diag=2203.0)
    assert dict(zip(bad, ok, strict=True)) == {
        "square": True,
        "tiny": False,
        "huge": False,
        "concave": False,
        "trapezoid": False,
        "sliver": False,
        "self-crossing": False,
    }


@pytest.mark.parametrize("k", range(4))
def test_matching_orders_corners_from_the_marker_tl(k: int) -> None:
    d = load_dictionary("DICT_4X4_50")
    image = np.full((1200, 1200), 255, np.uint8)
    image[100:220, 100:220] = np.rot90(d.marker_image(7, 20), k)
    quad = np.array([[99.5, 99.5], [219.5, 99.5], [219.5, 219.5], [99.5, 219.5]])
    grids, valid = read_cells(image, quad[None], 6, RoboEyeParams())
    assert valid[0] and grids[0, 0].sum() == 0  # black border
    assert np.array_equal(grids[0, 1:-1, 1:-1], np.rot90(d.bits[7], k))
    (match,) = match_rois(image, quad[None], d, RoboEyeParams())
    assert match.marker_id == 7 and match.hamming == 0
    # np.rot90 turns the print counter-clockwise: its TL moves to image corner 3, 2, 1 ...
    assert np.allclose(match.corners_px[0], quad[(-k) % 4])


def test_subpixel_corners_on_rendered_sample(sample) -> None:
    params = RoboEyeParams()
    errors = []
    for image in sample.images:
        quads = refine_rois(extract_rois(image.gray, params), params, image.gray.shape)
        coarse, _, _ = refine_corners(image.gray, quads, 6, None, COARSE_PASSES)
        matches = match_rois(image.gray, coarse, load_dictionary(sample.dictionary), params)
        corners = np.stack([m.corners_px for m in matches])
        refined, ideal, ok = refine_corners(image.gray, corners, 6, sample.camera)
        assert ok.all()
        assert np.allclose(
            sample.camera.undistort_pixels(refined.reshape(-1, 2)), ideal.reshape(-1, 2), atol=1e-6
        )
        for m, c in zip(matches, refined, strict=True):
            errors += list(np.linalg.norm(c - image.markers[m.marker_id]["corners"], axis=1))
    # FACTS: OpenCV SUBPIX is about 0.5 px on such renders; the line fits reach < 0.1 px.
    assert np.median(errors) < 0.1
    assert np.percentile(errors, 95) < 0.25


def test_finer_patterns_are_not_read_as_markers() -> None:
    """A 5x5-bit print read on the 6x6 grid of DICT_4X4_50: cells split by the print's own
    cell edges are mixed, so the quad is rejected whatever code its cell means spell."""
    d = load_dictionary("DICT_4X4_50")
    rng = np.random.default_rng(4)
    quad = np.array([[99.5, 99.5], [239.5, 99.5], [239.5, 239.5], [99.5, 239.5]])
    image = np.full((1200, 1200), 255, np.uint8)
    finer = np.zeros((7, 7), np.uint8)
    finer[1:-1, 1:-1] = rng.integers(0, 2, (5, 5)) * 255
    image[100:240, 100:240] = np.kron(finer, np.ones((20, 20), np.uint8))
    _, valid = read_cells(image, quad[None], 6, RoboEyeParams())
    assert not valid[0]
    image[100:240, 100:240] = cv2.resize(
        d.marker_image(3, 20), (140, 140), interpolation=cv2.INTER_NEAREST
    )
    grids, valid = read_cells(image, quad[None], 6, RoboEyeParams())
    assert valid[0] and np.array_equal(grids[0, 1:-1, 1:-1], d.bits[3])


def test_table_iii_preset_runs_the_paper_pipeline(sample) -> None:
    """The paper's own parameters find the sample's markers too, with contour corners only
    (about a pixel off), which is what the sub-pixel stage is for."""
    from roboeye.vision.detector import MarkerDetector
    from roboeye.vision.params import TABLE_III

    errors = []
    for image in sample.images:
        found = MarkerDetector(sample.dictionary, **TABLE_III).detect(image.gray).markers
        assert sorted(m.marker_id for m in found) == sorted(image.markers)
        for m in found:
            errors += list(
                np.linalg.norm(m.corners_px - image.markers[m.marker_id]["corners"], axis=1)
            )
    assert 0.5 < np.median(errors) < 3.0


def test_the_parallelism_tolerance_allows_for_the_contour_pitch() -> None:
    """A 24 px marker traced at half resolution: its corners are off by up to one contour
    pixel (2 px here), which turns a side by up to atan(2 / 24) at each end."""
    params = RoboEyeParams()

    def leaning(deg: float) -> np.ndarray:  # a 24 px quad whose right side leans by deg
        return np.array([[100.0, 100], [124, 100], [124 + 24 * np.tan(np.radians(deg)), 124],
                         [100, 124]])

    quads = np.stack([leaning(8.0), leaning(17.0), leaning(25.0)])
    at_full = validate_quads(quads, params, image_diag=1469.0)
    at_half = validate_quads(quads, params, image_diag=1469.0, pitch_px=2.0)
    # 10 degrees + 2 atan(pitch / 24): 14.8 at full resolution, 19.5 at half.
    assert list(at_full) == [True, False, False]
    assert list(at_half) == [True, True, False]
