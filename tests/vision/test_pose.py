"""Pose: the analytic Jacobian against finite differences, linear PnP, LM, both planar
solutions, camera -> world."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from roboeye.camera_model import CameraModel
from roboeye.geometry import (
    invert_transform,
    rotation_angle_between,
    rpy_to_matrix,
    rvec_to_matrix,
    transform_points,
)
from roboeye.vision.detector import MarkerDetector
from roboeye.vision.distortion import distort_normalized, normalized_to_pixels
from roboeye.vision.pose import (
    estimate_poses,
    marker_pose_world,
    object_points,
    planar_poses,
    project,
    refine_lm,
    rotation_exp,
)

K = np.array([[1000.4, 2.5, 971.1], [0.0, 996.5, 538.6], [0.0, 0.0, 1.0]])
CAMERAS = {
    "plumb_bob": CameraModel(1920, 1080, K, [0.09, -0.2, 0.001, -0.002, 0.05]),
    "rational_polynomial": CameraModel(
        1920, 1080, K, [0.09, -0.2, 0.001, -0.002, 0.05, 0.01, 0.02, -0.01], "rational_polynomial"
    ),
    "equidistant": CameraModel(1920, 1080, K, [0.1, -0.02, 0.01, 0.003], "equidistant"),
}

angles = st.floats(-0.6, 0.6)
poses = st.tuples(
    angles,
    angles,
    st.floats(-np.pi, np.pi),
    st.floats(-0.2, 0.2),
    st.floats(-0.15, 0.15),
    st.floats(0.3, 1.2),
)


def _pose(p) -> tuple[np.ndarray, np.ndarray]:
    roll, pitch, yaw, x, y, z = p
    # Marker facing the camera (its z towards -z of the camera), tilted by roll/pitch.
    return rpy_to_matrix(np.pi + roll, pitch, yaw), np.array([x, y, z])


@pytest.mark.parametrize("model", CAMERAS)
@settings(max_examples=25, deadline=None)
@given(p=poses)
def test_jacobian_matches_finite_differences(model: str, p) -> None:
    camera = CAMERAS[model]
    R, t = _pose(p)
    X = object_points(0.04)[None]
    _, J = project(camera, R[None], t[None], X, with_jacobian=True)
    eps = 1e-7
    numeric = np.zeros_like(J)
    for k in range(6):
        d = np.zeros(6)
        d[k] = eps
        plus = project(camera, rotation_exp(d[None, :3]) @ R[None], t[None] + d[3:], X)[0]
        minus = project(camera, rotation_exp(-d[None, :3]) @ R[None], t[None] - d[3:], X)[0]
        numeric[..., k] = (plus - minus) / (2 * eps)
    assert np.allclose(J, numeric, rtol=1e-5, atol=1e-3)


@pytest.mark.parametrize("model", CAMERAS)
def test_distortion_matches_opencv(model: str) -> None:
    camera = CAMERAS[model]
    xy = np.random.default_rng(1).uniform(-0.6, 0.6, (40, 2))
    pixels = camera.project_points(np.column_stack([xy, np.ones(40)]))
    mine = normalized_to_pixels(camera, distort_normalized(camera, xy)[0])
    assert np.allclose(mine, pixels, atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(p=poses)
def test_planar_poses_are_exact_without_noise(p) -> None:
    R, t = _pose(p)
    points = object_points(0.05)
    pc = points @ R.T + t
    normalized = pc[:, :2] / pc[:, 2:]
    R1, t1, R2, t2 = planar_poses(normalized[None], points[None, :, :2])
    errors = [rotation_angle_between(R1[0], R) + np.linalg.norm(t1[0] - t),
              rotation_angle_between(R2[0], R) + np.linalg.norm(t2[0] - t)]
    assert min(errors) < 1e-7
    for Ri in (R1[0], R2[0]):
        assert np.isclose(np.linalg.det(Ri), 1.0)


@pytest.mark.parametrize("model", CAMERAS)
def test_lm_converges_through_distortion(model: str) -> None:
    camera = CAMERAS[model]
    R, t = _pose((0.3, -0.2, 1.0, 0.15, -0.1, 0.6))
    points = object_points(0.04)[None]
    observed = project(camera, R[None], t[None], points)[0]
    start_R = rotation_exp(np.array([[0.05, -0.03, 0.04]])) @ R[None]
    R1, t1, rms = refine_lm(camera, start_R, t[None] + [0.01, -0.005, 0.03], points, observed)
    assert rms[0] < 1e-6
    assert np.allclose(R1[0], R, atol=1e-7) and np.allclose(t1[0], t, atol=1e-8)


def test_both_planar_solutions_are_kept() -> None:
    camera = CAMERAS["plumb_bob"]
    R, t = _pose((0.5, 0.0, 0.2, 0.05, 0.02, 0.7))
    points = object_points(0.04)
    corners = project(camera, R[None], t[None], points[None])[0]
    noisy = corners + np.random.default_rng(2).normal(0, 0.05, corners.shape)
    (pose,) = estimate_poses(
        camera, noisy, camera.undistort_pixels(noisy[0])[None], np.array([0.04])
    )
    assert rotation_angle_between(pose.best.R, R) < np.radians(1)
    assert pose.alternative is not None
    assert pose.alternative.rms_px > pose.best.rms_px
    assert rotation_angle_between(pose.alternative.R, R) > np.radians(30)


def test_poses_on_rendered_sample(sample) -> None:
    position_mm, angle_deg, depth_ratio = [], [], []
    for image in sample.images:
        detector = MarkerDetector(
            sample.dictionary, camera=sample.camera, marker_length_m=image.lengths
        )
        for m in detector.detect(image.gray).markers:
            gt = image.markers[m.marker_id]
            position_mm.append(np.linalg.norm(m.tvec - gt["tvec"]) * 1000)
            angle_deg.append(
                np.degrees(
                    rotation_angle_between(rvec_to_matrix(m.rvec), rvec_to_matrix(gt["rvec"]))
                )
            )
            depth_ratio.append(m.tvec[2] / gt["tvec"][2])
            assert m.reprojection_error_px < m.linear_reprojection_error_px + 1e-9
            # Camera -> world with the extrinsics: the marker centre lands where it was put.
            T_world_marker = marker_pose_world(invert_transform(image.T_cam_world), m.rvec, m.tvec)
            assert np.linalg.norm(T_world_marker[:3, 3] - gt["position_world"]) < 0.005
    assert len(position_mm) == 32
    assert np.median(position_mm) < 1.5
    assert np.median(angle_deg) < 0.4
    assert abs(np.median(depth_ratio) - 1) < 0.002


def test_marker_pose_world_composes_frames() -> None:
    T_world_cam = np.eye(4)
    T_world_cam[:3, :3] = rpy_to_matrix(0.1, 0.2, 0.3)
    T_world_cam[:3, 3] = [0.1, -0.2, 0.7]
    rvec, tvec = np.array([0.2, -0.1, 3.0]), np.array([0.05, 0.02, 0.6])
    T = marker_pose_world(T_world_cam, rvec, tvec)
    corner_marker = object_points(0.04)[0]
    corner_cam = rvec_to_matrix(rvec) @ corner_marker + tvec
    assert np.allclose(
        transform_points(T, corner_marker), transform_points(T_world_cam, corner_cam)
    )


@settings(max_examples=60, deadline=None)
@given(p=st.tuples(st.floats(-0.35, 0.35), st.floats(-0.35, 0.35), st.floats(-np.pi, np.pi),
                   st.floats(-0.25, 0.25), st.floats(-0.15, 0.15), st.floats(0.6, 1.0)),
       seed=st.integers(0, 2**16))
def test_a_small_far_marker_is_found_as_well_as_opencv_finds_it(p, seed: int) -> None:
    """A 24 mm marker at 0.6-1 m spans 25-40 px: its corners 0.1 px off must not send the
    pose along the line of sight. Peer: OpenCV's IPPE_SQUARE on the same corners."""
    import cv2

    camera = CAMERAS["plumb_bob"]
    R, t = _pose(p)
    points = object_points(0.024)
    corners = project(camera, R[None], t[None], points[None])[0]
    noisy = corners + np.random.default_rng(seed).normal(0, 0.1, corners.shape)
    (pose,) = estimate_poses(camera, noisy, camera.undistort_pixels(noisy[0])[None],
                             np.array([0.024]))
    _, _, tvecs, errors = cv2.solvePnPGeneric(points, noisy[0], camera.K, camera.dist,
                                              flags=cv2.SOLVEPNP_IPPE_SQUARE)
    opencv_t = tvecs[int(np.argmin(np.ravel(errors)))].ravel()
    # OpenCV's RMS is per coordinate (sqrt(sum / 2N)), ours per corner (sqrt(sum / N)).
    assert pose.best.rms_px <= np.sqrt(2) * float(np.min(errors)) + 0.01
    # Depth along the line of sight: as close to the truth as OpenCV's, within 1 % of it.
    assert abs(np.linalg.norm(pose.best.t) - np.linalg.norm(t)) <= max(
        abs(np.linalg.norm(opencv_t) - np.linalg.norm(t)) + 0.01 * np.linalg.norm(t), 1e-3)
