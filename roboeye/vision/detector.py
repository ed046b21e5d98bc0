"""MarkerDetector: the one entry point for marker detection, whichever method runs it.

method="roboeye": the RoboEye pipeline (extraction, refinement, matching), then sub-pixel
corners and the pose (linear PnP + LM, both planar solutions). method="opencv":
cv2.aruco.ArucoDetector + solvePnPGeneric(IPPE_SQUARE). Both return the same types, so the
benchmark and the daemon can swap them. In a stream (successive detect() calls) the planar
solution closest to a marker's previous pose is kept when it fits almost as well, so a
face-on marker does not flip between the two; `reset_stream()` forgets the history. Given a
prediction (roboeye.vision.stream), the roboeye method skips the search and finds the
predicted markers again where they are predicted.
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from roboeye.camera_model import CameraModel
from roboeye.errors import UserError
from roboeye.vision.dictionary import Dictionary, load_dictionary
from roboeye.vision.images import to_gray, to_gray_in_windows
from roboeye.vision.opencv_backend import OpenCVBackend, ippe_square_pose
from roboeye.vision.params import RoboEyeParams
from roboeye.vision.pose import MarkerPose, choose_with_previous, estimate_poses
from roboeye.vision.roi_extraction import extract_rois, search_downscale
from roboeye.vision.roi_matching import match_rois
from roboeye.vision.roi_refinement import refine_rois, validate_quads
from roboeye.vision.stream import Prediction
from roboeye.vision.subpixel import COARSE_PASSES, FINE_PASSES, Undistorter, refine_corners

METHODS = ("roboeye", "opencv")
#: A marker found again whose corners the first fine pass moved less than this (px) has not
#: moved: a second pass would leave them where they are.
SETTLED_PX = 0.25

#: What a method hands to the pose stage: corners (M, 4, 2), (id, Hamming distance) pairs,
#: the corners undistorted (or None to compute them) and the ROI counts.
_Stage = tuple[
    NDArray[np.float64], list[tuple[int, int | None]], NDArray[np.float64] | None, dict[str, int]
]


@dataclass(frozen=True)
class MarkerDetection:
    marker_id: int
    corners_px: NDArray[np.float64]  # (4, 2) TL, TR, BR, BL, OpenCV pixel convention
    rvec: NDArray[np.float64] | None  # marker -> camera (None without camera/length)
    tvec: NDArray[np.float64] | None  # metres
    reprojection_error_px: float | None
    alternative: tuple[NDArray[np.float64], NDArray[np.float64], float] | None
    linear_reprojection_error_px: float | None = None  # the homography pose, before LM
    hamming: int | None = None  # bits corrected when matching (roboeye method)


@dataclass
class DetectionResult:
    markers: list[MarkerDetection]
    timing_ms: dict[str, float]
    roi_counts: dict[str, int] = field(default_factory=dict)


def marker_lengths_from_profiles(
    dir_or_path: str | os.PathLike[str] | None = None,
) -> dict[int, float]:
    """{marker id: outer border length in metres} from the object profiles."""
    from roboeye.profiles import load_object_profiles

    return {
        obj.marker_id: obj.marker_length_m
        for obj in load_object_profiles(dir_or_path).values()
        if obj.marker_id is not None and obj.marker_length_m is not None
    }


class MarkerDetector:
    """Detect markers of one dictionary; poses when a camera and lengths are given."""

    def __init__(
        self,
        dictionary: str | os.PathLike[str] | Dictionary,
        *,
        method: str = "roboeye",
        camera: CameraModel | None = None,
        marker_length_m: float | Mapping[int, float] | None = None,
        refinement: str = "subpix",
        **params: object,
    ) -> None:
        """`refinement` is the OpenCV corner refinement (method="opencv" only); `params`
        override RoboEyeParams fields (method="roboeye")."""
        if method not in METHODS:
            raise UserError(f"method {method!r}: expected one of {', '.join(METHODS)}")
        self.dictionary = load_dictionary(dictionary)
        self.method = method
        self.camera = camera
        self.params = RoboEyeParams.from_kwargs(**params)
        self._backend = OpenCVBackend(self.dictionary, refinement) if method == "opencv" else None
        if isinstance(marker_length_m, Mapping):
            self._lengths: dict[int, float] = {int(k): float(v) for k, v in marker_length_m.items()}
            self._default_length: float | None = None
        else:
            self._lengths = {}
            self._default_length = None if marker_length_m is None else float(marker_length_m)
        self._previous_R: dict[int, NDArray[np.float64]] = {}

    def length_of(self, marker_id: int) -> float | None:
        return self._lengths.get(marker_id, self._default_length)

    def reset_stream(self) -> None:
        self._previous_R.clear()

    def detect(self, image: NDArray, prediction: Prediction | None = None) -> DetectionResult:
        """The markers of one frame; with a `prediction` (roboeye method), the predicted
        markers found again, and no other."""
        start = time.perf_counter()
        timing: dict[str, float] = {}
        if prediction is None:
            gray = to_gray(image)
        else:
            gray = to_gray_in_windows(image, prediction.windows(np.shape(image)))
        if self.camera is not None and gray.shape != (self.camera.height, self.camera.width):
            raise UserError(
                f"image of {gray.shape[1]}x{gray.shape[0]} pixels, but the camera is "
                f"{self.camera.width}x{self.camera.height}: wrong camera file or resolution?"
            )
        if self._backend is not None:
            if prediction is not None:
                raise ValueError("a prediction needs the roboeye method")
            corners, ids, ideal, counts = self._detect_opencv(gray, timing)
        else:
            corners, ids, ideal, counts = self._detect_roboeye(gray, timing, prediction)
        t0 = time.perf_counter()
        markers = self.poses_from_corners(corners, [i for i, _ in ids], ideal, [h for _, h in ids])
        timing["pose_estimation"] = (time.perf_counter() - t0) * 1e3
        timing["total"] = (time.perf_counter() - start) * 1e3
        counts["detected"] = len(markers)
        return DetectionResult(markers, timing, counts)

    def _detect_opencv(self, gray: NDArray[np.uint8], timing: dict[str, float]) -> _Stage:
        t0 = time.perf_counter()
        corners, ids = self._backend.detect(gray)
        timing["detection"] = (time.perf_counter() - t0) * 1e3
        return corners, [(int(i), None) for i in ids], None, {}

    def _detect_roboeye(self, gray: NDArray[np.uint8], timing: dict[str, float],
                        prediction: Prediction | None) -> _Stage:
        p = self.params
        if prediction is not None:
            return self._find_again(gray, timing, prediction)
        t0 = time.perf_counter()
        rois = extract_rois(gray, p)
        t1 = time.perf_counter()
        ordered = p.roi_extraction_method == "adaptth-moore"
        quads = refine_rois(rois, p, gray.shape, ordered=ordered,
                            pitch_px=search_downscale(p, gray.shape[1]))
        counts = {"extracted": len(rois), "refined": len(quads)}
        t2 = time.perf_counter()
        cells = self.dictionary.marker_size + 2
        # A coarse sub-pixel pass before matching: cells of 2 px read right only on good
        # corners. The fine passes then run on the matched markers alone, and all passes
        # again where they fail (the coarse pass had failed too: contour corners far off).
        if p.subpixel and len(quads):
            quads, _, _ = refine_corners(gray, quads, cells, None, COARSE_PASSES)
        t3 = time.perf_counter()
        matches = match_rois(gray, quads, self.dictionary, p)
        t4 = time.perf_counter()
        corners = np.stack([m.corners_px for m in matches]) if matches else np.zeros((0, 4, 2))
        if p.subpixel and len(corners):
            refined, ideal, ok = refine_corners(gray, corners, cells, self.camera, FINE_PASSES)
            failed = ~ok
            if failed.any():
                retry = refine_corners(gray, corners[failed], cells, self.camera)
                refined[failed], ideal[failed], ok[failed] = retry
            # A marker whose four border edges cannot be fitted was read through a wrong quad.
            corners, ideal = refined[ok], ideal[ok]
            matches = [m for m, keep in zip(matches, ok, strict=True) if keep]
        else:
            ideal = Undistorter(self.camera).undistort(corners)
        t5 = time.perf_counter()
        timing.update(
            roi_extraction=(t1 - t0) * 1e3,
            roi_refinement=(t2 - t1) * 1e3,
            roi_matching=(t4 - t3) * 1e3,
            subpixel=(t3 - t2 + t5 - t4) * 1e3,
        )
        counts["matched"] = len(matches)
        return corners, [(m.marker_id, m.hamming) for m in matches], ideal, counts

    def _find_again(self, gray: NDArray[np.uint8], timing: dict[str, float],
                    prediction: Prediction) -> _Stage:
        """The predicted markers, from corners a full search refined in an earlier frame. With
        sub-pixel corners on: a fine pass from where they should be, the second one where the
        first moved a corner more than SETTLED_PX (the marker moved), every pass again where
        an edge was not found, the quad checked as a searched one is (III-B). Then the cells
        read again through the corners (the id check)."""
        t0 = time.perf_counter()
        cells = self.dictionary.marker_size + 2
        start = prediction.corners_px
        if self.params.subpixel:
            corners, ideal, ok = refine_corners(gray, start, cells, self.camera,
                                                FINE_PASSES[:1])
            moved = ok & (np.abs(corners - start).max(axis=(1, 2)) > SETTLED_PX)
            if moved.any():
                corners[moved], ideal[moved], _ = refine_corners(gray, corners[moved], cells,
                                                                 self.camera, FINE_PASSES[1:])
            if not ok.all():
                corners[~ok], ideal[~ok], ok[~ok] = refine_corners(gray, start[~ok], cells,
                                                                   self.camera)
            # Edges fitted where a marker should be are a marker's only if they make a quad
            # the search would accept (not, say, a neighbour's border and a shadow's edge).
            ok &= validate_quads(corners, self.params, float(np.hypot(*gray.shape)))
            corners, ideal = corners[ok], ideal[ok]
        else:  # without sub-pixel corners: read through the predicted ones
            corners, ideal = start, Undistorter(self.camera).undistort(start)
        t1 = time.perf_counter()
        matches = match_rois(gray, corners, self.dictionary, self.params)
        timing.update(roi_extraction=0.0, roi_refinement=0.0, subpixel=(t1 - t0) * 1e3,
                      roi_matching=(time.perf_counter() - t1) * 1e3)
        counts = {"predicted": len(start), "matched": len(matches)}
        if not matches:
            return np.zeros((0, 4, 2)), [], np.zeros((0, 4, 2)), counts
        return (np.stack([m.corners_px for m in matches]),
                [(m.marker_id, m.hamming) for m in matches],
                np.stack([ideal[m.quad_index][m.order] for m in matches]), counts)

    def poses_from_corners(
        self,
        corners: NDArray[np.float64],
        marker_ids: list[int],
        ideal: NDArray[np.float64] | None = None,
        hamming: list[int | None] | None = None,
    ) -> list[MarkerDetection]:
        """Detections with poses for measured corners (M, 4, 2) of the given ids, with this
        detector's camera, lengths, method and stream history (`ideal`: the same corners
        undistorted, computed when not given)."""
        corners = np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2)
        if ideal is None:
            ideal = Undistorter(self.camera).undistort(corners)
        hamming = hamming or [None] * len(marker_ids)
        lengths = [self.length_of(marker_id) for marker_id in marker_ids]
        with_pose = [i for i, length in enumerate(lengths) if length and self.camera is not None]
        poses: dict[int, MarkerPose] = {}
        if with_pose and self._backend is not None:
            poses = {i: ippe_square_pose(self.camera, corners[i], lengths[i]) for i in with_pose}
        elif with_pose:
            solved = estimate_poses(
                self.camera,
                corners[with_pose],
                ideal[with_pose],
                np.array([lengths[i] for i in with_pose]),
                self.params.lm_iterations,
            )
            poses = dict(zip(with_pose, solved, strict=True))
        out = []
        for i, (marker_id, bits) in enumerate(zip(marker_ids, hamming, strict=True)):
            pose = poses.get(i)
            if pose is None:
                out.append(
                    MarkerDetection(
                        marker_id, corners[i].copy(), None, None, None, None, hamming=bits
                    )
                )
                continue
            chosen, other = choose_with_previous(
                pose, self._previous_R.get(marker_id), self.params.ambiguity_ratio
            )
            self._previous_R[marker_id] = chosen.R
            out.append(
                MarkerDetection(
                    marker_id,
                    corners[i].copy(),
                    chosen.rvec,
                    chosen.t.copy(),
                    chosen.rms_px,
                    None if other is None else (other.rvec, other.t.copy(), other.rms_px),
                    linear_reprojection_error_px=pose.linear_rms_px,
                    hamming=bits,
                )
            )
        return out
