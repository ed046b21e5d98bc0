"""A video stream's markers found again where they were (roboeye.vision.stream), and the
full-frame searches between."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from roboeye.vision.detector import MarkerDetector
from roboeye.vision.stream import Prediction, StreamSearch

SQUARE = np.array([[0.0, 0.0], [40.0, 0.0], [40.0, 40.0], [0.0, 40.0]])


def _at(x: float, y: float) -> np.ndarray:
    return SQUARE + np.array([x, y])


def _detector(sample, image, method: str = "roboeye") -> MarkerDetector:
    return MarkerDetector(sample.dictionary, method=method, camera=sample.camera,
                          marker_length_m=image.lengths)


def _prediction(result) -> Prediction:
    return Prediction([m.marker_id for m in result.markers],
                      np.stack([m.corners_px for m in result.markers]))


def _by_id(result) -> dict[int, np.ndarray]:
    return {m.marker_id: m.corners_px for m in result.markers}


def _shifted(gray: np.ndarray, dx: float, dy: float) -> np.ndarray:
    M = np.array([[1.0, 0.0, dx], [0.0, 1.0, dy]])
    return cv2.warpAffine(gray, M, gray.shape[::-1], flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REPLICATE)


def test_found_again_as_accurately_as_a_full_search(sample) -> None:
    for image in sample.images:
        detector = _detector(sample, image)
        full = detector.detect(image.gray)
        again = detector.detect(image.gray, _prediction(full))
        assert again.roi_counts["predicted"] == len(full.markers)
        assert sorted(_by_id(again)) == sorted(_by_id(full))
        truth = {i: np.array(m["corners"]) for i, m in image.markers.items()}
        for marker_id, corners in _by_id(again).items():
            full_error = np.abs(_by_id(full)[marker_id] - truth[marker_id]).max()
            assert np.abs(corners - _by_id(full)[marker_id]).max() < 0.05
            assert np.abs(corners - truth[marker_id]).max() <= full_error + 0.05
        # Poses too: the same corners give the same pose.
        for a, b in zip(sorted(full.markers, key=lambda m: m.marker_id),
                        sorted(again.markers, key=lambda m: m.marker_id), strict=True):
            if a.tvec is not None:
                assert np.linalg.norm(a.tvec - b.tvec) < 1e-3


@pytest.mark.parametrize(("dx", "dy", "all_found"), [
    (0.6, 0.0, True), (-0.7, 0.8, True), (1.0, -1.0, True),  # noise, slow motion
    (3.0, 0.0, False), (-2.5, 4.0, False), (6.0, -6.0, False),  # a jump
])
def test_a_moved_marker_is_found_from_where_it_was(sample, dx: float, dy: float,
                                                    all_found: bool) -> None:
    """A marker a pixel from where it was is found again; one that jumped further may be
    lost (the next frame's full search finds it), never reported at wrong corners."""
    image = sample.images[0]
    detector = _detector(sample, image)
    before = detector.detect(image.gray)
    moved = _shifted(image.gray, dx, dy)
    again = _by_id(detector.detect(moved, _prediction(before)))
    full = _by_id(detector.detect(moved))
    both = set(_by_id(before)) & set(full)  # the shift brings some into view, takes others
    assert set(again) <= both
    if all_found:
        assert set(again) == both
    for marker_id, corners in again.items():
        assert np.abs(corners - full[marker_id]).max() < 0.05


def test_a_marker_that_left_is_not_reported_and_forces_a_full_search(sample) -> None:
    image = sample.images[0]
    detector = _detector(sample, image)
    search = StreamSearch(full_search_every=10)
    first = detector.detect(image.gray)
    search.observe([m.marker_id for m in first.markers],
                   [m.corners_px for m in first.markers], None)
    gone = first.markers[0]
    covered = image.gray.copy()
    hull = cv2.convexHull(gone.corners_px.astype(np.float32)).astype(np.int32)
    cv2.fillConvexPoly(covered, hull, 255)
    cv2.polylines(covered, [hull], True, 255, 9)
    prediction = search.plan()
    assert prediction is not None and gone.marker_id in prediction.marker_ids
    result = detector.detect(covered, prediction)
    found = _by_id(result)
    assert gone.marker_id not in found
    assert sorted(found) == sorted(m.marker_id for m in first.markers[1:])
    search.observe(list(found), list(found.values()), prediction)
    assert search.plan() is None


@pytest.mark.parametrize("side", [0, 1, 2, 3])
def test_a_finger_across_a_marker_never_moves_its_corners(sample, side: int) -> None:
    """A dark bar (a gripper finger) over one border edge: the marker is found again at its
    true corners, or not at all."""
    image = sample.images[0]
    detector = _detector(sample, image)
    before = detector.detect(image.gray)
    truth = {i: np.array(m["corners"]) for i, m in image.markers.items()}
    covered = image.gray.copy()
    for m in before.markers:
        a, b = m.corners_px[side], m.corners_px[(side + 1) % 4]
        middle = (a + b) / 2
        outward = middle - m.corners_px.mean(axis=0)
        width = max(3, int(np.linalg.norm(b - a) / 4))
        cv2.line(covered, tuple(np.rint(middle - 0.2 * outward).astype(int)),
                 tuple(np.rint(middle + 0.6 * outward).astype(int)), 15, width)
    again = _by_id(detector.detect(covered, _prediction(before)))
    assert len(again) >= len(before.markers) // 2  # the line fits leave the finger out
    for marker_id, corners in again.items():
        assert np.abs(corners - truth[marker_id]).max() < 0.3, marker_id


def test_a_stream_of_moving_frames_is_followed_between_full_searches(sample) -> None:
    image = sample.images[1]
    detector = _detector(sample, image)
    search = StreamSearch(full_search_every=5)
    for k in range(12):
        frame = _shifted(image.gray, 2.0 * k, -1.5 * k)
        prediction = search.plan()
        result = detector.detect(frame, prediction)
        search.observe([m.marker_id for m in result.markers],
                       [m.corners_px for m in result.markers], prediction)
        full = set(_by_id(detector.detect(frame)))
        assert len(full) >= 5
        assert set(_by_id(result)) == (full if prediction is None
                                       else full & set(prediction.marker_ids))
    # 12 frames, a full search every 5th: 1, 6, 11; nothing lost, so no other.
    assert (search.full_searches, search.tracked_searches) == (3, 9)


def test_the_opencv_method_cannot_start_from_a_prediction(sample) -> None:
    image = sample.images[0]
    detector = _detector(sample, image, "opencv")
    prediction = Prediction([1], SQUARE[None] + 100.0)
    with pytest.raises(ValueError, match="roboeye method"):
        detector.detect(image.gray, prediction)


def _observe_full(search: StreamSearch, corners: dict[int, np.ndarray]) -> None:
    search.observe(list(corners), list(corners.values()), None)


def test_full_searches_come_every_n_frames_and_nothing_seen_means_full() -> None:
    search = StreamSearch(full_search_every=4)
    plans = []
    for _ in range(9):
        plan = search.plan()
        plans.append(plan is None)
        search.observe([3], [SQUARE + 50.0], plan)
    assert plans == [True, False, False, False, True, False, False, False, True]
    empty = StreamSearch(full_search_every=4)
    for _ in range(3):
        assert empty.plan() is None
        empty.observe([], [], None)
    assert StreamSearch(full_search_every=1).plan() is None


def test_every_frame_full_when_asked() -> None:
    search = StreamSearch(full_search_every=100)
    _observe_full(search, {3: SQUARE})
    assert search.plan() is not None
    search.search_everywhere(2)
    # Two frames, and one more for the frame whose search may have started already.
    for _ in range(3):
        plan = search.plan()
        assert plan is None
        search.observe([3], [SQUARE], plan)
    assert search.plan() is not None


def test_a_moving_marker_is_predicted_on_by_its_last_displacement() -> None:
    search = StreamSearch(full_search_every=10)
    _observe_full(search, {5: _at(100.0, 200.0), 6: _at(300.0, 50.0)})
    plan = search.plan()
    assert plan is not None
    search.observe([5, 6], [_at(103.0, 198.0), _at(300.0, 50.0)], plan)
    plan = search.plan()
    assert plan is not None and plan.marker_ids == [5, 6]
    np.testing.assert_allclose(plan.corners_px[0], _at(106.0, 196.0))
    np.testing.assert_allclose(plan.corners_px[1], _at(300.0, 50.0))


def test_a_lost_marker_is_searched_for_once_in_full_then_not_expected() -> None:
    search = StreamSearch(full_search_every=10)
    _observe_full(search, {5: SQUARE, 6: SQUARE + 100.0})
    plan = search.plan()
    search.observe([6], [SQUARE + 100.0], plan)  # 5 lost
    assert search.plan() is None
    search.observe([6], [SQUARE + 100.0], None)  # not in the full search either
    plan = search.plan()
    assert plan is not None and plan.marker_ids == [6]


@settings(max_examples=200, deadline=None)
@given(
    centre=st.tuples(st.floats(-50, 700), st.floats(-50, 500)),
    side=st.floats(8.0, 200.0),
    angle=st.floats(0.0, 2 * np.pi),
)
def test_windows_hold_the_grown_marker_inside_the_image(centre, side, angle) -> None:
    c, s = np.cos(angle), np.sin(angle)
    quad = (SQUARE - 20.0) / 40.0 * side @ np.array([[c, s], [-s, c]]) + centre
    (x0, y0, x1, y1), = Prediction([1], quad[None]).windows((480, 640))
    assert 0 <= x0 <= x1 <= 640 and 0 <= y0 <= y1 <= 480
    grow = side / 2 + 4.0
    low = np.clip(quad.min(axis=0) - grow, 0, [640, 480])
    high = np.clip(quad.max(axis=0) + grow, 0, [640, 480])
    assert x0 <= low[0] and y0 <= low[1] and x1 >= high[0] and y1 >= high[1]


def test_without_subpixel_corners_markers_are_read_through_the_predicted_ones(sample) -> None:
    image = sample.images[0]
    detector = MarkerDetector(sample.dictionary, camera=sample.camera,
                              marker_length_m=image.lengths, subpixel=False)
    full = detector.detect(image.gray)
    again = detector.detect(image.gray, _prediction(full))
    assert sorted(_by_id(again)) == sorted(_by_id(full))
    for marker_id, corners in _by_id(again).items():
        np.testing.assert_allclose(corners, _by_id(full)[marker_id])
