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
    linear_rms_px: float  # reprojection error of the better IPPE start, before LM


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


def _translations(normalized: Array, model: Array, R: Array) -> Array:
    """(B, 3) least-squares t putting the model points (B, N, 3) rotated by R on their
    normalised image points (B, N, 2): [I | -m_i] (R X_i + t) = 0, stacked."""
    n = normalized.shape[1]
    A = np.zeros((len(R), 2 * n, 3))
    A[:, 0::2, 0] = A[:, 1::2, 1] = 1.0
    A[:, 0::2, 2], A[:, 1::2, 2] = -normalized[..., 0], -normalized[..., 1]
    RX = np.einsum("bij,bnj->bni", R, model)
    b = -np.concatenate([RX[..., 0:1] - normalized[..., 0:1] * RX[..., 2:3],
                         RX[..., 1:2] - normalized[..., 1:2] * RX[..., 2:3]], axis=-1)
    b = b.reshape(len(R), 2 * n)
    AtA = A.transpose(0, 2, 1) @ A
    return np.linalg.solve(AtA, (A.transpose(0, 2, 1) @ b[..., None]))[..., 0]


def planar_poses(normalized: Array, model_xy: Array) -> tuple[Array, Array, Array, Array]:
    """Both poses of a centred planar target from its normalised image points, by IPPE
    (Collins and Bartoli 2014): the homography's Jacobian at the target's centre fixes the
    rotation up to the planar twin. (R1, t1, R2, t2), batched (B, ...).

    A small marker's pose is flat along its tilt (its cost is quartic near fronto-parallel),
    so refinement starts where this puts it: from a homography decomposition 0.1 px of
    corner noise left the LM crawling along that valley at several pixels and 20 % of depth.
    """
    B = len(normalized)
    H = homography_dlt(model_xy, normalized)
    H = H / H[:, 2:3, 2:3]
    v = H[:, :2, 2]  # the centre's image
    J = H[:, :2, :2] - v[:, :, None] * H[:, 2:3, :2]  # d image / d model at the centre
    # Rv turns the optical axis onto the centre's line of sight.
    norm_v = np.linalg.norm(v, axis=1)
    s = np.sqrt(1.0 + norm_v**2)
    cos_th, sin_th = 1.0 / s, np.sqrt(np.maximum(1.0 - 1.0 / s**2, 0.0))
    k = np.zeros((B, 3, 3))
    safe = np.where(norm_v > 1e-12, norm_v, 1.0)
    k[:, 0, 2], k[:, 1, 2] = v[:, 0] / safe, v[:, 1] / safe
    k[:, 2, 0], k[:, 2, 1] = -k[:, 0, 2], -k[:, 1, 2]
    Rv = np.eye(3) + sin_th[:, None, None] * k + (1.0 - cos_th)[:, None, None] * (k @ k)
    Bm = np.concatenate([np.broadcast_to(np.eye(2), (B, 2, 2)), -v[:, :, None]], axis=2) \
        @ Rv[:, :, :2]
    A = np.linalg.solve(Bm, J)
    AAt = A @ A.transpose(0, 2, 1)
    gamma = np.sqrt(0.5 * (AAt[:, 0, 0] + AAt[:, 1, 1] + np.sqrt(
        (AAt[:, 0, 0] - AAt[:, 1, 1]) ** 2 + 4.0 * AAt[:, 0, 1] ** 2)))
    R22 = A / gamma[:, None, None]
    h = np.eye(2) - R22.transpose(0, 2, 1) @ R22
    b = np.stack([np.sqrt(np.maximum(h[:, 0, 0], 0.0)), np.sqrt(np.maximum(h[:, 1, 1], 0.0))],
                 axis=1)
    b[:, 1] = np.where(h[:, 0, 1] < 0, -b[:, 1], b[:, 1])
    d = np.cross(np.concatenate([R22[:, :, 0], b[:, 0:1]], axis=1),
                 np.concatenate([R22[:, :, 1], b[:, 1:2]], axis=1))
    c, a = d[:, :2], d[:, 2]

    def rotation(sign: float) -> Array:
        top = np.concatenate([R22, sign * c[:, :, None]], axis=2)
        bottom = np.concatenate([sign * b[:, None, :], a[:, None, None]], axis=2)
        return nearest_rotations(Rv @ np.concatenate([top, bottom], axis=1))

    model = np.concatenate([model_xy, np.zeros((*model_xy.shape[:2], 1))], axis=2)
    R1, R2 = rotation(1.0), rotation(-1.0)
    return R1, _translations(normalized, model, R1), R2, _translations(normalized, model, R2)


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
    R1, t1, R2, t2 = planar_poses(normalized, points[:, :, :2])
    linear_rms = np.minimum(rms_error(camera, R1, t1, points, corners_px),
                            rms_error(camera, R2, t2, points, corners_px))
    R_both = np.concatenate([R1, R2])
    t_both = np.concatenate([t1, t2])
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
