"""Real photos (tag36h11 on cubes, NASA Swarmathon) against AprilTag 3's corners.

Mapping found on these files: AprilTag lists corners in the order (TR, TL, BL, BR) of
OpenCV's TL, TR, BR, BL, and its pixel centres are at +0.5 (the top-left pixel's centre is
(0.5, 0.5)), so reference - 0.5 is in OpenCV's convention.
"""

from __future__ import annotations

import numpy as np

from roboeye.vision.detector import MarkerDetector

APRILTAG_TO_OPENCV_ORDER = [1, 0, 3, 2]


def _match(photos, method: str):
    found, errors, unmatched_ids, total = 0, [], [], 0
    for _, image, references in photos:
        markers = MarkerDetector("DICT_APRILTAG_36h11", method=method).detect(image).markers
        used = set()
        for ref_id, ref in references:
            total += 1
            ref_cv = ref[APRILTAG_TO_OPENCV_ORDER] - 0.5
            near = [
                i
                for i, m in enumerate(markers)
                if np.linalg.norm(m.corners_px.mean(0) - ref_cv.mean(0)) < 4.0
            ]
            if near:
                found += 1
                used.add(near[0])
                assert markers[near[0]].marker_id == ref_id
                errors += list(np.linalg.norm(markers[near[0]].corners_px - ref_cv, axis=1))
        unmatched_ids += [m.marker_id for i, m in enumerate(markers) if i not in used]
    return found, total, np.array(errors), unmatched_ids


def test_roboeye_on_real_photos(photos) -> None:
    found, total, errors, others = _match(photos, "roboeye")
    assert total == 47
    assert found >= 45
    assert np.median(errors) <= 0.5
    # Every photo shows only cubes with tag 0; detections not in the reference (far cubes,
    # side faces AprilTag did not list) are real tags too, never another id.
    assert set(others) <= {0}


def test_opencv_peer_finds_fewer(photos) -> None:
    found, *_ = _match(photos, "opencv")
    roboeye_found, *_ = _match(photos, "roboeye")
    assert found < roboeye_found  # FACTS: OpenCV's detector finds 36 of the 47
