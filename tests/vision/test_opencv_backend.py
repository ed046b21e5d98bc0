"""The opencv method: same result types, both IPPE solutions, refinement options."""

from __future__ import annotations

import numpy as np
import pytest

from roboeye.errors import UserError
from roboeye.geometry import rotation_angle_between, rvec_to_matrix
from roboeye.vision.detector import MarkerDetector


@pytest.mark.parametrize("refinement", ["none", "subpix"])
def test_opencv_method_on_sample(sample, refinement) -> None:
    image = sample.images[2]
    detector = MarkerDetector(
        sample.dictionary,
        method="opencv",
        refinement=refinement,
        camera=sample.camera,
        marker_length_m=image.lengths,
    )
    result = detector.detect(image.gray)
    assert set(result.timing_ms) == {"detection", "pose_estimation", "total"}
    assert sorted(m.marker_id for m in result.markers) == sorted(image.markers)
    for m in result.markers:
        gt = image.markers[m.marker_id]
        assert np.linalg.norm(m.corners_px - gt["corners"], axis=1).max() < 2.5
        # The peer without sub-pixel corners is several degrees off on small markers.
        assert rotation_angle_between(rvec_to_matrix(m.rvec), rvec_to_matrix(gt["rvec"])) < 0.2
        assert m.alternative is not None and m.alternative[2] >= m.reprojection_error_px


def test_unknown_method_and_refinement() -> None:
    with pytest.raises(UserError, match="method 'fast'"):
        MarkerDetector("DICT_4X4_50", method="fast")
    with pytest.raises(UserError, match="opencv refinement 'best'"):
        MarkerDetector("DICT_4X4_50", method="opencv", refinement="best")
    with pytest.raises(UserError, match="unknown detector parameter"):
        MarkerDetector("DICT_4X4_50", roi_hamming=3)
