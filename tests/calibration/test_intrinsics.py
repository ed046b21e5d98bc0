"""Intrinsics on rendered boards: accuracy, bad views named and dropped, coverage feedback."""

from __future__ import annotations

import numpy as np
import pytest

from roboeye.calibration.intrinsics import calibrate_intrinsics, coverage_counts
from roboeye.calibration.patterns import PatternView
from roboeye.errors import UserError
from roboeye.vision.images import to_gray

from .rendered import CHARUCO, CHECKERBOARD, rendered_views


def _views(pattern, width, height, n, supersample=3):
    camera, _, images = rendered_views(pattern, width, height, n, supersample=supersample)
    return camera, [(f"view{i:02d}", pattern.detect(to_gray(im))) for i, im in enumerate(images)]


def test_full_size_checkerboard_meets_the_acceptance_figures() -> None:
    camera, views = _views(CHECKERBOARD, 1280, 720, 15, supersample=4)
    assert all(view is not None for _, view in views)
    result = calibrate_intrinsics(views, camera.width, camera.height)
    K = result.camera.K
    assert abs(K[0, 0] / camera.K[0, 0] - 1) < 0.003
    assert abs(K[1, 1] / camera.K[1, 1] - 1) < 0.003
    assert np.hypot(*(K[:2, 2] - camera.K[:2, 2])) < 1.0
    assert result.rms_px < 0.3
    assert not result.rejected


@pytest.mark.parametrize("pattern", [CHECKERBOARD, CHARUCO], ids=["checkerboard", "charuco"])
@pytest.mark.parametrize("model", ["plumb_bob", "rational_polynomial"])
def test_small_images_both_patterns_and_models(pattern, model) -> None:
    camera, views = _views(pattern, 640, 360, 10)
    result = calibrate_intrinsics(views, camera.width, camera.height, model)
    assert result.camera.distortion_model == model
    assert result.camera.dist.size == (8 if model == "rational_polynomial" else 5)
    assert abs(result.camera.K[0, 0] / camera.K[0, 0] - 1) < 0.02
    assert np.hypot(*(result.camera.K[:2, 2] - camera.K[:2, 2])) < 6.0
    assert len(result.views) == 10 and result.rms_px < 0.5


def test_missing_pattern_and_outlier_views_are_named_and_dropped() -> None:
    camera, views = _views(CHECKERBOARD, 640, 360, 10)
    bad = views[3][1]
    shifted = bad.image_points_px.copy()
    shifted[:20] += 4.0  # a view whose corners were mis-detected
    views[3] = ("smudged.png", PatternView(bad.object_points_m, shifted))
    views.append(("empty.png", None))
    result = calibrate_intrinsics(views, camera.width, camera.height)
    rejected = {view.name: view.rejected for view in result.rejected}
    assert set(rejected) == {"smudged.png", "empty.png"}
    assert rejected["empty.png"] == "pattern not found"
    assert "reprojection error" in rejected["smudged.png"]
    assert result.rms_px < 0.5
    kept = calibrate_intrinsics([v for v in views if v[0] not in rejected], 640, 360)
    np.testing.assert_allclose(kept.camera.K, result.camera.K)


def test_too_few_views_names_the_rejected_ones() -> None:
    camera, views = _views(CHECKERBOARD, 640, 360, 10)
    with pytest.raises(UserError, match=r"only 3 usable view\(s\), at least 4 .*a.png: pattern"):
        calibrate_intrinsics([*views[:3], ("a.png", None)], camera.width, camera.height)


def test_coverage_names_the_empty_regions() -> None:
    points = [np.array([[10.0, 10.0], [630.0, 350.0], [320.0, 180.0]])]
    counts = coverage_counts(points, 640, 360, (3, 3))
    assert counts.tolist() == [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    camera, views = _views(CHECKERBOARD, 640, 360, 10)
    result = calibrate_intrinsics(views, camera.width, camera.height)
    top_left_only = coverage_counts([np.array([[5.0, 5.0]])], 640, 360)
    result.coverage_counts = top_left_only
    empty = result.empty_cells()
    assert "top-left" not in empty and "bottom-right" in empty and len(empty) == 11
