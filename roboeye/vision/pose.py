"""Marker pose (RoboEye III-D): linear PnP from the homography, Levenberg-Marquardt refinement
through the lens model with an analytic Jacobian, and the two-fold planar ambiguity.

All functions are batched over markers (leading axis B). Rotations are perturbed on the left,
R <- exp([w]x) R, so the Jacobian of a camera-frame point X_c = R X + t is [-[R X]x | I].
The second planar solution starts from the mirror of the first about the line of sight (the
exact ambiguity of an affine camera: same image of the plane, the normal reflected about the
viewing ray) and is refined the same way; both are kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from roboeye.camera_model import CameraModel
from roboeye.geometry import (
    rotation_angle_between,
    transform_from_rvec_tvec,
)
from roboeye.vision.distortion import (
    distort_normalized,
    normalized_to_pixels,
    pixels_to_normalized,
)

Array = NDArray[np.float64]

#: Below this angle the two planar solutions are one and the same.
SAME_SOLUTION_RAD = np.radians(0.05)
#: The two planar solutions differ in position by well under this fraction of the distance.
TWIN_DISTANCE_RATIO = 0.05


@dataclass(frozen=True)
class PoseSolution:
    R: Array  # (3, 3) marker -> camera
    t: Array  # (3,) metres
    rms_px: float  # reprojection error of the four corners, RMS

    @property
    def rvec(self) -> Array:
        # cv2.Rodrigues: the same vector as geometry.matrix_to_rvec, at a tenth of the cost.
        return cv2.Rodrigues(self.R)[0].reshape(3)


@dataclass(frozen=True)
class MarkerPose:
    best: PoseSolution
    alternative: PoseSolution | None
    linear_rms_px: float  # reprojection error of the linear (homography) solution


def object_points(length_m: float) -> Array:
    """Corners TL, TR, BR, BL in the marker frame (x right, y up, z out of the face)."""
    h = length_m / 2.0
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


def homography_dlt(src: Array, dst: Array) -> Array:
    """(B, 3, 3) homographies with dst ~ H src from (B, N, 2) correspondences: the stacked
    [m_i]x-equations (two per point) solved for the null vector of A by SVD."""
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    B = src.shape[0]
    x, y = src[..., 0], src[..., 1]
    u, v = dst[..., 0], dst[..., 1]
    one, zero = np.ones_like(x), np.zeros_like(x)
    row_u = np.stack([x, y, one, zero, zero, zero, -u * x, -u * y, -u], axis=-1)
    row_v = np.stack([zero, zero, zero, x, y, one, -v * x, -v * y, -v], axis=-1)
    A = np.concatenate([row_u, row_v], axis=1)  # (B, 2N, 9)
    _, _, Vt = np.linalg.svd(A)
    return Vt[:, -1, :].reshape(B, 3, 3)


def linear_pose(normalized: Array, model_xy: Array) -> tuple[Array, Array]:
    """(R, t) batches from the homography of the marker plane to normalised image points:
    lambda = 1/||h1||, r1 = lambda h1, r2 = lambda h2, t = lambda h3, r3 = r1 x r2, SO(3) by SVD."""
    H = homography_dlt(model_xy, normalized)
    lam = 1.0 / np.linalg.norm(H[:, :, 0], axis=1)
    lam = np.where(H[:, 2, 2] * lam < 0, -lam, lam)  # the marker is in front of the camera
    r1 = H[:, :, 0] * lam[:, None]
    r2 = H[:, :, 1] * lam[:, None]
    t = H[:, :, 2] * lam[:, None]
    R = np.stack([r1, r2, np.cross(r1, r2)], axis=2)
    return nearest_rotations(R), t


def nearest_rotations(matrices: Array) -> Array:
    """`project_to_so3` for a (B, 3, 3) batch in one SVD call."""
    U, _, Vt = np.linalg.svd(matrices)
    Vt = Vt.copy()
    Vt[:, 2, :] *= np.sign(np.linalg.det(U @ Vt))[:, None]
    return U @ Vt


def project(
    camera: CameraModel, R: Array, t: Array, points: Array, with_jacobian: bool = False
) -> tuple[Array, Array | None]:
    """Pixels (B, N, 2) of marker points (B, N, 3) under poses (B, 3, 3), (B, 3), and the
    Jacobian (B, N, 2, 6) with respect to (left rotation increment, translation)."""
    rotated = points @ R.transpose(0, 2, 1)
    pc = rotated + t[:, None, :]
    z = pc[..., 2]
    xy = pc[..., :2] / z[..., None]
    distorted, J_dist = distort_normalized(camera, xy, with_jacobian)
    uv = normalized_to_pixels(camera, distorted)
    if not with_jacobian:
        return uv, None
    # d uv / d pc = diag(fx, fy) J_dist d(x/z, y/z)/d pc, with d(x/z, y/z)/d pc =
    # [[1, 0, -x], [0, 1, -y]] / z (x, y normalised).
    A = J_dist * np.array([camera.K[0, 0], camera.K[1, 1]])[:, None]  # no skew, as OpenCV
    inv_z = (1.0 / z)[..., None]
    J_pc = np.empty((*z.shape, 2, 3))
    J_pc[..., 0] = A[..., 0] * inv_z
    J_pc[..., 1] = A[..., 1] * inv_z
    J_pc[..., 2] = -(A[..., 0] * xy[..., None, 0] + A[..., 1] * xy[..., None, 1]) * inv_z
    # d pc / d w = -[R X]x, and a row a times -[v]x is v x a (np.cross, written out: it
    # costs more than the rest of the Jacobian on these small arrays).
    v0, v1, v2 = (rotated[..., None, i] for i in range(3))
    a0, a1, a2 = J_pc[..., 0], J_pc[..., 1], J_pc[..., 2]
    J_rot = np.stack([v1 * a2 - v2 * a1, v2 * a0 - v0 * a2, v0 * a1 - v1 * a0], axis=-1)
    return uv, np.concatenate([J_rot, J_pc], axis=-1)


def rotation_exp(w: Array) -> Array:
    """Batched Rodrigues: (B, 3) rotation vectors -> (B, 3, 3)."""
    theta = np.linalg.norm(w, axis=1)
    small = theta < 1e-12
    safe = np.where(small, 1.0, theta)
    k = w / safe[:, None]
    Kx = np.zeros((len(w), 3, 3))
    Kx[:, 0, 1], Kx[:, 0, 2], Kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    Kx = Kx - Kx.transpose(0, 2, 1)
    s = np.where(small, 0.0, np.sin(theta))[:, None, None]
    c = np.where(small, 0.0, 1.0 - np.cos(theta))[:, None, None]
    return np.eye(3) + s * Kx + c * Kx @ Kx


def rms_error(camera: CameraModel, R: Array, t: Array, points: Array, observed_px: Array) -> Array:
    uv, _ = project(camera, R, t, points)
    return np.sqrt(np.mean(np.sum((uv - observed_px) ** 2, axis=-1), axis=-1))


def refine_lm(
    camera: CameraModel,
    R: Array,
    t: Array,
    points: Array,
    observed_px: Array,
    iterations: int = 20,
) -> tuple[Array, Array, Array]:
    """Levenberg-Marquardt on the pixel reprojection error, per marker damping; returns the
    refined batch and its RMS errors."""
    R, t = R.copy(), t.copy()
    uv, J = project(camera, R, t, points, with_jacobian=True)
    residual = (uv - observed_px).reshape(len(R), -1)
    cost = np.sum(residual**2, axis=1)
    mu = np.full(len(R), 1e-3)
    done = np.zeros(len(R), dtype=bool)
    eye = np.eye(6)
    for _ in range(iterations):
        Jf = J.reshape(len(R), -1, 6)
        Jt = Jf.transpose(0, 2, 1)
        A = Jt @ Jf
        g = (Jt @ residual[..., None])[..., 0]
        damped = A + mu[:, None, None] * (eye * np.diagonal(A, axis1=1, axis2=2)[:, None, :])
        step = -np.linalg.solve(damped + 1e-12 * eye, g[..., None])[..., 0]
        step[done] = 0.0
        R_new = rotation_exp(step[:, :3]) @ R
        t_new = t + step[:, 3:]
        uv_new, J_new = project(camera, R_new, t_new, points, with_jacobian=True)
        res_new = (uv_new - observed_px).reshape(len(R), -1)
        cost_new = np.sum(res_new**2, axis=1)
        better = (cost_new < cost) & (t_new[:, 2] > 0) & ~done
        # An accepted step that moved no corner by 0.01 px: Gauss-Newton near the minimum
        # converges quadratically, so the next step would move them by ~1e-4 px.
        settled = better & (mu <= 1e-3) & (np.abs(res_new - residual).max(axis=1) < 1e-2)
        R = np.where(better[:, None, None], R_new, R)
        t = np.where(better[:, None], t_new, t)
        J = np.where(better[:, None, None, None], J_new, J)
        residual = np.where(better[:, None], res_new, residual)
        gain = cost - cost_new
        cost = np.where(better, cost_new, cost)
        mu = np.where(better, mu / 3.0, mu * 4.0)
        # Converged: a step that changes the cost by under 1e-4 of it either way (1e-4 px
        # on a 1 px error; at the minimum rounding makes steps "fail"), or damping run up.
        done |= (np.abs(gain) <= 1e-4 * cost + 1e-16) | (mu > 1e3) | settled
        if done.all():
            break
    return R, t, np.sqrt(cost / points.shape[1])


def mirror_about_line_of_sight(R: Array, t: Array) -> Array:
    """The rotation of the other planar solution under an affine camera: the reflection
    S = I - 2 m m^T about the plane normal to the viewing ray m, with the marker's z flipped
    so the result is a proper rotation with the same image of the plane."""
    m = t / np.linalg.norm(t, axis=1, keepdims=True)
    S = np.eye(3) - 2.0 * m[:, :, None] * m[:, None, :]
    return S @ R @ np.diag([1.0, 1.0, -1.0])


def estimate_poses(
    camera: CameraModel,
    corners_px: Array,
    corners_ideal_px: Array,
    lengths_m: Array,
    iterations: int = 20,
) -> list[MarkerPose]:
    """Both planar solutions for each marker, best (lower reprojection error) first.

    corners_px (B, 4, 2) are the measured (distorted) corners, corners_ideal_px the same in
    the ideal camera (for the linear step); lengths_m (B,) the outer border lengths.
    """
    B = len(corners_px)
    if B == 0:
        return []
    points = np.stack([object_points(length) for length in lengths_m])
    normalized = pixels_to_normalized(camera, corners_ideal_px)
    R0, t0 = linear_pose(normalized, points[:, :, :2])
    linear_rms = rms_error(camera, R0, t0, points, corners_px)
    R_both = np.concatenate([R0, mirror_about_line_of_sight(R0, t0)])
    t_both = np.concatenate([t0, t0])
    R, t, rms = refine_lm(
        camera,
        R_both,
        t_both,
        np.concatenate([points, points]),
        np.concatenate([corners_px, corners_px]),
        iterations,
    )
    # The angle between the two solutions (rotation_angle_between, batched).
    cos_angle = (np.einsum("bij,bij->b", R[:B], R[B:]) - 1.0) / 2.0
    same = np.arccos(np.clip(cos_angle, -1.0, 1.0)) < SAME_SOLUTION_RAD
    # A planar twin sits where the first solution is; anything else is a spurious minimum.
    t_best = np.where((rms[B:] < rms[:B])[:, None], t[B:], t[:B])
    twin = np.linalg.norm(t[:B] - t[B:], axis=1) < TWIN_DISTANCE_RATIO * np.linalg.norm(
        t_best, axis=1
    )
    keep_other = (twin & ~same).tolist()
    poses = []
    for i in range(B):
        a = PoseSolution(R[i], t[i], float(rms[i]))
        b = PoseSolution(R[B + i], t[B + i], float(rms[B + i]))
        if b.rms_px < a.rms_px:
            a, b = b, a
        poses.append(MarkerPose(a, b if keep_other[i] else None, float(linear_rms[i])))
    return poses


def choose_with_previous(
    pose: MarkerPose, R_previous: Array | None, ambiguity_ratio: float
) -> tuple[PoseSolution, PoseSolution | None]:
    """(chosen, other): in a stream, the alternative wins when it fits almost as well
    (rms <= ratio x best) and is closer to the previous rotation."""
    best, alt = pose.best, pose.alternative
    if alt is None or R_previous is None:
        return best, alt
    plausible = alt.rms_px <= ambiguity_ratio * max(best.rms_px, 0.05)
    if plausible and rotation_angle_between(alt.R, R_previous) < rotation_angle_between(
        best.R, R_previous
    ):
        return alt, best
    return best, alt


def marker_pose_world(T_world_cam: Array, rvec: Array, tvec: Array) -> Array:
    """T_world_marker from a marker -> camera pose and the camera extrinsics T_world_cam."""
    return np.asarray(T_world_cam, dtype=float) @ transform_from_rvec_tvec(rvec, tvec)
