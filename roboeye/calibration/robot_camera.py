"""Robot <-> camera calibration from N arm poses, then a joint least-squares refinement.

Two set-ups, one chain: the pixel of target point p in pose i is
    project(A @ G_i @ B @ p),
    fixed camera, marker on the gripper:  A = T_cam_robot,   G_i = T_robot_gripper(q_i),
                                          B = T_gripper_marker
    wrist camera, target fixed in world:  A = T_cam_gripper, G_i = T_gripper_robot(q_i),
                                          B = T_robot_target
OpenCV's calibrateRobotWorldHandEye (fixed) or calibrateHandEye (wrist) gives A and B from
per-pose PnP; scipy's least_squares then refines A, B (and, for `joint_offsets`, constant
joint zero errors and optional per-joint gravity-deflection gains) on the reprojection error
of every corner at once, so a marker pose that PnP got wrong (the planar IPPE flip) does not
bias the answer. RoboEye's manual method (a known world point under aligned axes) is
`manual_robot_world`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from roboeye.calibration.extrinsics import solve_pnp_refined
from roboeye.camera_model import CameraModel
from roboeye.errors import UserError
from roboeye.geometry import (
    invert_transform,
    make_transform,
    rpy_to_matrix,
    transform_from_rvec_tvec,
    transform_points,
    transform_to_rvec_tvec,
)

Array = NDArray[np.float64]
#: T_robot_gripper (N, 4, 4) of joint angles (N, n) in radians: the robot's kinematics.
ForwardKinematics = Callable[[Array], Array]
#: Fewest poses; the hand-eye problem needs >= 3 with distinct rotation axes.
MIN_POSES = 5


@dataclass(frozen=True)
class PoseObservation:
    """One arm pose: its joint angles and the target's points seen by the camera."""

    joints_rad: Array  # (n,) as commanded / read back from the servos
    object_points_m: Array  # (N, 3) in the target frame (marker or world)
    image_points_px: Array  # (N, 2)


def _check(observations: Sequence[PoseObservation], mount: str) -> None:
    if mount not in ("fixed", "wrist"):
        raise UserError(f"mount {mount!r}: expected 'fixed' or 'wrist'")
    if len(observations) < MIN_POSES:
        raise UserError(f"{len(observations)} usable poses, at least {MIN_POSES} needed")


def closed_form(
    camera: CameraModel,
    observations: Sequence[PoseObservation],
    fk: ForwardKinematics,
    mount: str = "fixed",
) -> tuple[Array, Array]:
    """(A, B) from OpenCV's hand-eye solvers on per-pose PnP (Shah / Tsai)."""
    _check(observations, mount)
    try:
        return _closed_form(camera, observations, fk, mount)
    except cv2.error as error:  # degenerate poses (too little rotation between them)
        reason = str(error).strip().splitlines()[-1][:160]
        raise UserError(
            f"{len(observations)} poses: the hand-eye solver failed ({reason}); "
            "use poses that rotate the gripper about different axes"
        ) from None


def _closed_form(
    camera: CameraModel,
    observations: Sequence[PoseObservation],
    fk: ForwardKinematics,
    mount: str,
) -> tuple[Array, Array]:
    T_cam_target = [
        solve_pnp_refined(camera, o.object_points_m, o.image_points_px).T_cam_world
        for o in observations
    ]
    T_robot_gripper = list(fk(np.array([o.joints_rad for o in observations])))
    if mount == "fixed":
        T_target_cam = [invert_transform(T) for T in T_cam_target]
        T_gripper_robot = [invert_transform(T) for T in T_robot_gripper]
        R_a, t_a, R_b, t_b = cv2.calibrateRobotWorldHandEye(
            [T[:3, :3] for T in T_target_cam], [T[:3, 3:4] for T in T_target_cam],
            [T[:3, :3] for T in T_gripper_robot], [T[:3, 3:4] for T in T_gripper_robot],
            method=cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH,
        )
        T_cam_robot = make_transform(R_a, t_a.reshape(3))
        T_marker_gripper = make_transform(R_b, t_b.reshape(3))
        return T_cam_robot, invert_transform(T_marker_gripper)
    R, t = cv2.calibrateHandEye(
        [T[:3, :3] for T in T_robot_gripper], [T[:3, 3:4] for T in T_robot_gripper],
        [T[:3, :3] for T in T_cam_target], [T[:3, 3:4] for T in T_cam_target],
        method=cv2.CALIB_HAND_EYE_TSAI,
    )
    T_gripper_cam = make_transform(R, t.reshape(3))
    # The fixed target in the robot frame: the average over poses (rotations projected).
    T_robot_target = np.mean(
        [G @ T_gripper_cam @ T for G, T in zip(T_robot_gripper, T_cam_target, strict=True)],
        axis=0,
    )
    U, _, Vt = np.linalg.svd(T_robot_target[:3, :3])
    T_robot_target[:3, :3] = U @ Vt
    T_robot_target[3] = [0, 0, 0, 1]
    return invert_transform(T_gripper_cam), T_robot_target


def _pose_vector(T: Array) -> Array:
    rvec, tvec = transform_to_rvec_tvec(T)
    return np.concatenate([rvec, tvec])


def _pose_matrix(x: Array) -> Array:
    return transform_from_rvec_tvec(x[:3], x[3:6])


#: T_robot_gripper (N, 4, 4) of joint angles (N, n) under kinematic parameters k (m,):
#: the corrections that `joint_offsets` estimates (empty for a plain hand-eye solve).
KinematicModel = Callable[[Array, Array], Array]


@dataclass(frozen=True)
class RefineResult:
    A: Array
    B: Array
    k: Array  # kinematic parameters; the unobservable ones are held at their start value
    held: tuple[int, ...]  # indices of k the data could not separate from A or B
    rms_px: float
    initial_rms_px: float
    per_pose_rms_px: Array


def refine(
    camera: CameraModel,
    observations: Sequence[PoseObservation],
    model: KinematicModel,
    A: Array,
    B: Array,
    mount: str = "fixed",
    *,
    k0: ArrayLike = (),
    refine_A: bool = True,
    refine_B: bool = True,
) -> RefineResult:
    """Least squares on every corner's reprojection error over A, B and k.

    Parameters of k that the data cannot separate from A or B (a base offset against the
    camera yaw, a last-joint offset against the marker mount) are found from the Jacobian's
    null space, held at their start value and listed in `held`.
    """
    _check(observations, mount)
    k_start = np.asarray(k0, dtype=float).reshape(-1)
    free = list(range(len(k_start)))
    Q = np.array([o.joints_rad for o in observations])
    args = (camera, observations, Q, model, mount, refine_A, refine_B, A, B, k_start)
    while True:
        x0 = _pack(refine_A, refine_B, A, B, k_start[free])
        solution = least_squares(_residuals, x0, method="lm", x_scale="jac", args=(*args, free))
        dropped = _null_space_params(solution.jac, len(free))
        if not dropped:
            break
        free = [index for i, index in enumerate(free) if i not in dropped]
    A_fit, B_fit, k_fit = _unpack(solution.x, refine_A, refine_B, A, B, k_start, free)
    initial = _residuals(x0, *args, free).reshape(-1, 2)
    per_point = solution.fun.reshape(-1, 2)
    counts = np.cumsum([len(o.image_points_px) for o in observations])[:-1]
    per_pose = np.array([_rms(chunk) for chunk in np.split(per_point, counts)])
    held = tuple(i for i in range(len(k_start)) if i not in free)
    return RefineResult(A_fit, B_fit, k_fit, held, _rms(per_point), _rms(initial), per_pose)


def _pack(refine_A: bool, refine_B: bool, A: Array, B: Array, k: Array) -> Array:
    parts = [_pose_vector(A)] if refine_A else []
    if refine_B:
        parts.append(_pose_vector(B))
    return np.concatenate([*parts, k])


def _unpack(
    x: Array, refine_A: bool, refine_B: bool, A: Array, B: Array, k_start: Array,
    free: list[int],
) -> tuple[Array, Array, Array]:
    i = 0
    if refine_A:
        A, i = _pose_matrix(x[:6]), 6
    if refine_B:
        B, i = _pose_matrix(x[i:i + 6]), i + 6
    k = k_start.copy()
    k[free] = x[i:]
    return A, B, k


def _residuals(
    x: Array, camera: CameraModel, observations: Sequence[PoseObservation], Q: Array,
    model: KinematicModel, mount: str, refine_A: bool, refine_B: bool, A0: Array, B0: Array,
    k_start: Array, free: list[int],
) -> Array:
    A, B, k = _unpack(x, refine_A, refine_B, A0, B0, k_start, free)
    G = model(k, Q)
    if mount == "wrist":
        G = np.array([invert_transform(T) for T in G])
    out = []
    for obs, G_i in zip(observations, G, strict=True):
        T_cam_target = A @ G_i @ B
        projected = camera.project_points(transform_points(T_cam_target, obs.object_points_m))
        out.append(projected - obs.image_points_px)
    return np.concatenate(out).reshape(-1)


def _null_space_params(jac: Array, n_k: int) -> set[int]:
    """Positions (among the last n_k columns) of parameters in the Jacobian's null space."""
    if n_k == 0:
        return set()
    J = np.asarray(jac)
    J = J / np.maximum(np.linalg.norm(J, axis=0), 1e-300)
    _, s, Vt = np.linalg.svd(J, full_matrices=False)
    dropped = set()
    for value, vector in zip(s, Vt, strict=True):
        weights = np.abs(vector[-n_k:])
        if value < 1e-5 * s[0] and weights.max() > 0.1:
            dropped.add(int(np.argmax(weights)))
    return dropped


def _rms(residuals: Array) -> float:
    return float(np.sqrt(np.mean(np.sum(np.asarray(residuals) ** 2, axis=-1))))


def calibrate_robot_camera(
    camera: CameraModel,
    observations: Sequence[PoseObservation],
    fk: ForwardKinematics,
    mount: str = "fixed",
) -> RefineResult:
    """Closed form, then the joint refinement of both transforms (A, B as in the module doc)."""
    A, B = closed_form(camera, observations, fk, mount)
    return refine(camera, observations, lambda _k, Q: fk(Q), A, B, mount)


def manual_robot_world(
    origin_robot_m: ArrayLike, yaw_rad: float = 0.0
) -> Array:
    """RoboEye VI-C: T_robot_world when the world (board) origin sits at a measured point of
    the robot frame with its axes aligned to the robot's (up to a measured yaw)."""
    return make_transform(rpy_to_matrix(0.0, 0.0, yaw_rad), origin_robot_m)
