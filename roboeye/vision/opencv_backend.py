"""The `opencv` method: cv2.aruco.ArucoDetector for corners, solvePnPGeneric with
SOLVEPNP_IPPE_SQUARE for both planar solutions. The peer the RoboEye pipeline is measured
against (same frames, same result types)."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from roboeye.camera_model import CameraModel
from roboeye.errors import UserError
from roboeye.geometry import rotation_angle_between, rvec_to_matrix
from roboeye.vision.dictionary import PREDEFINED_NAMES, Dictionary
from roboeye.vision.pose import MarkerPose, PoseSolution, object_points

REFINEMENTS = {
    "none": "CORNER_REFINE_NONE",
    "subpix": "CORNER_REFINE_SUBPIX",
    "contour": "CORNER_REFINE_CONTOUR",
    "apriltag": "CORNER_REFINE_APRILTAG",
}


def cv_dictionary(dictionary: Dictionary) -> cv2.aruco.Dictionary:
    if dictionary.name in PREDEFINED_NAMES:
        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary.name))
    byte_list = np.concatenate(
        [cv2.aruco.Dictionary.getByteListFromBits(b.astype(np.uint8)) for b in dictionary.bits]
    )
    return cv2.aruco.Dictionary(byte_list, dictionary.marker_size, dictionary.max_correction_bits)


class OpenCVBackend:
    """ArucoDetector with a chosen corner refinement ("none", "subpix", "contour", "apriltag")."""

    def __init__(self, dictionary: Dictionary, refinement: str = "none") -> None:
        if refinement not in REFINEMENTS:
            raise UserError(
                f"opencv refinement {refinement!r}: expected one of {', '.join(REFINEMENTS)}"
            )
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = getattr(cv2.aruco, REFINEMENTS[refinement])
        self.refinement = refinement
        self._detector = cv2.aruco.ArucoDetector(cv_dictionary(dictionary), params)

    def detect(self, gray: NDArray[np.uint8]) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """Corners (N, 4, 2) TL, TR, BR, BL and ids (N,)."""
        corners, ids, _ = self._detector.detectMarkers(gray)
        if ids is None or len(ids) == 0:
            return np.zeros((0, 4, 2)), np.zeros(0, dtype=np.int64)
        return (
            np.stack([c.reshape(4, 2) for c in corners]).astype(np.float64),
            np.asarray(ids).reshape(-1).astype(np.int64),
        )


def ippe_square_pose(camera: CameraModel, corners_px: NDArray, length_m: float) -> MarkerPose:
    """Both IPPE_SQUARE solutions, best first (fisheye: on undistorted corners)."""
    obj = object_points(length_m)
    image = np.asarray(corners_px, dtype=np.float64).reshape(4, 1, 2)
    K, dist = camera.K, camera.dist
    if camera.is_fisheye:
        image = camera.undistort_pixels(image.reshape(4, 2)).reshape(4, 1, 2)
        dist = np.zeros(5)
    _, rvecs, tvecs, errors = cv2.solvePnPGeneric(
        obj, image, K, dist, flags=cv2.SOLVEPNP_IPPE_SQUARE
    )
    solutions = [
        PoseSolution(rvec_to_matrix(r.reshape(3)), t.reshape(3).astype(float), float(e))
        for r, t, e in zip(rvecs, tvecs, np.asarray(errors).reshape(-1), strict=True)
    ]
    solutions.sort(key=lambda s: s.rms_px)
    alt = solutions[1] if len(solutions) > 1 else None
    if alt is not None and rotation_angle_between(alt.R, solutions[0].R) < 1e-6:
        alt = None
    return MarkerPose(solutions[0], alt, solutions[0].rms_px)
