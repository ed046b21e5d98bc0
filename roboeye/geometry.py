"""SE(3) and rotation helpers: the one place for frame arithmetic.

Naming: `T_a_b` maps points in frame b to frame a (`p_a = T_a_b @ p_b`). Rotations are 3x3
matrices; rotation vectors (`rvec`) are axis * angle in radians, as OpenCV's Rodrigues.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def make_transform(rotation: ArrayLike, translation: ArrayLike) -> Array:
    """4x4 homogeneous transform from a 3x3 rotation and a 3-vector translation."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(rotation, dtype=float)
    T[:3, 3] = np.asarray(translation, dtype=float).reshape(3)
    return T


def invert_transform(T_a_b: ArrayLike) -> Array:
    """T_b_a from T_a_b, using the rotation's transpose (exact for rigid transforms)."""
    T = np.asarray(T_a_b, dtype=float)
    R = T[:3, :3]
    return make_transform(R.T, -R.T @ T[:3, 3])


def transform_points(T_a_b: ArrayLike, points_b: ArrayLike) -> Array:
    """Map an (N, 3) or (3,) array of points from frame b to frame a."""
    T = np.asarray(T_a_b, dtype=float)
    p = np.asarray(points_b, dtype=float)
    return p @ T[:3, :3].T + T[:3, 3]


def skew(v: ArrayLike) -> Array:
    """The cross-product matrix [v]x, so that skew(a) @ b == cross(a, b)."""
    x, y, z = np.asarray(v, dtype=float).reshape(3)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def rvec_to_matrix(rvec: ArrayLike) -> Array:
    """Rotation matrix from a rotation vector (Rodrigues' formula, stable near zero)."""
    r = np.asarray(rvec, dtype=float).reshape(3)
    theta = float(np.linalg.norm(r))
    K = skew(r)
    if theta < 1e-8:
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + np.sin(theta) / theta * K + (1.0 - np.cos(theta)) / theta**2 * K @ K


def matrix_to_rvec(rotation: ArrayLike) -> Array:
    """Rotation vector of a rotation matrix, with the angle in [0, pi]."""
    R = np.asarray(rotation, dtype=float)
    cos_theta = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    theta = float(np.arccos(cos_theta))
    axis_sin = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2.0
    if theta < 1e-8:
        return axis_sin
    if np.pi - theta < 1e-6:
        # Near pi the antisymmetric part vanishes: take the axis from R + I.
        B = (R + np.eye(3)) / 2.0
        axis = np.sqrt(np.clip(np.diag(B), 0.0, None))
        k = int(np.argmax(axis))
        axis = B[:, k] / axis[k]
        return axis / np.linalg.norm(axis) * theta
    return axis_sin / np.sin(theta) * theta


def transform_from_rvec_tvec(rvec: ArrayLike, tvec: ArrayLike) -> Array:
    """T_a_b from OpenCV's (rvec, tvec) pair, which maps frame b into frame a."""
    return make_transform(rvec_to_matrix(rvec), tvec)


def transform_to_rvec_tvec(T_a_b: ArrayLike) -> tuple[Array, Array]:
    """OpenCV's (rvec, tvec) pair of a transform."""
    T = np.asarray(T_a_b, dtype=float)
    return matrix_to_rvec(T[:3, :3]), T[:3, 3].copy()


def project_to_so3(matrix: ArrayLike) -> Array:
    """The nearest rotation matrix (Frobenius norm), by SVD with the determinant fixed to +1."""
    U, _, Vt = np.linalg.svd(np.asarray(matrix, dtype=float))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def rotation_angle_between(R_a: ArrayLike, R_b: ArrayLike) -> float:
    """The angle in radians of the rotation that takes R_a to R_b."""
    R = np.asarray(R_a, dtype=float).T @ np.asarray(R_b, dtype=float)
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def rot_x(angle_rad: float) -> Array:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> Array:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> Array:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rpy_to_matrix(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Array:
    """R = Rz(yaw) @ Ry(pitch) @ Rx(roll) (extrinsic x-y-z, the ROS convention)."""
    return rot_z(yaw_rad) @ rot_y(pitch_rad) @ rot_x(roll_rad)


def matrix_to_rpy(rotation: ArrayLike) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians, inverse of `rpy_to_matrix` away from pitch = +-90 deg."""
    R = np.asarray(rotation, dtype=float)
    pitch = float(np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0])))
    roll = float(np.arctan2(R[2, 1], R[2, 2]))
    yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    return roll, pitch, yaw


def wrap_angle(angle_rad: ArrayLike) -> Array:
    """Angles wrapped into [-pi, pi)."""
    return (np.asarray(angle_rad, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def look_at(
    eye_world: ArrayLike, target_world: ArrayLike, up_world: ArrayLike = (0.0, 0.0, 1.0),
    roll_rad: float = 0.0,
) -> Array:
    """T_cam_world of a camera (OpenCV axes) at `eye` looking at `target`, image x horizontal
    with respect to `up_world`, then rolled about the optical axis by `roll_rad`."""
    eye = np.asarray(eye_world, dtype=float)
    z = np.asarray(target_world, dtype=float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up_world, dtype=float))
    if np.linalg.norm(x) < 1e-9:  # looking along `up`: any horizontal x will do
        x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R_world_cam = np.column_stack([x, y, z]) @ rot_z(roll_rad)
    return invert_transform(make_transform(R_world_cam, eye))
