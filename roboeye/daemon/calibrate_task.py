"""The daemon's `calibrate` task: the fixed camera's robot <-> camera calibration, done by the
arm itself, with a calibration marker stuck on its gripper.

The arm visits well-spread poses (sampled in joint space within the limits, the tip above
the objects and pointing down, so that a marker on the back of the wrist faces the camera;
a move is refused unless its path passes the planner's safety checks), waits at each
for `look_frames` fresh frames, and averages the marker's corners over the frames that saw
it. With the firmware-confirmed joint angles these make the PoseObservations of
roboeye.calibration.robot_camera: the closed form, then the joint refinement, give
T_robot_cam and T_gripper_marker. The result (and the residuals) goes into the task result;
unless the fit is poor (over MAX_RMS_PX) it replaces robot.yaml atomically, after the previous
file is copied to robot.yaml.bak, and the perception uses it from the next frame on (the
trackers restart: what they hold is in the old robot frame). The arm goes home before the
solve, so it is home whatever the outcome.

T_robot_world is written as T_robot_cam @ T_cam_world of extrinsics.yaml (the chain the
calibration directory checks on load); it is what the board re-localisation of every frame
builds on.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from roboeye.calibration.calibration_dir import (
    ROBOT_FILE,
    CalibrationDir,
    RobotCalibration,
    save_robot_calibration,
)
from roboeye.calibration.patterns import square_corners
from roboeye.calibration.robot_camera import MIN_POSES, PoseObservation, calibrate_robot_camera
from roboeye.camera_model import CameraModel
from roboeye.control.errors import ArmError
from roboeye.fileio import atomic_write_text
from roboeye.geometry import invert_transform, rotation_angle_between, transform_points
from roboeye.kinematics.dh import DHChain, fk
from roboeye.kinematics.safety import check_path
from roboeye.kinematics.trajectory import Keypoint, keypoint_servo_deg, roboeye_path
from roboeye.profiles import RobotProfile, servo_deg_to_joints
from roboeye.tracking.manager import BlockTracker, MarkerTracker

if TYPE_CHECKING:
    from roboeye.daemon.runner import TaskRunner
    from roboeye.daemon.supervisor import Daemon

Array = NDArray[np.float64]

DEFAULT_POSES = 12
#: The calibration marker (of the daemon's [vision] dictionary): the simulated world's.
DEFAULT_MARKER_ID = 40
DEFAULT_MARKER_LENGTH_MM = 40.0
#: A fit worse than this (reprojection RMS over all corners) is reported, not saved: a
#: marker that slipped on the gripper, or a wrong marker length, gives several pixels.
MAX_RMS_PX = 2.0
#: The tip stays this high above the table: over the tallest object (50 mm) with the fingers.
MIN_TIP_Z_M = 0.10
#: Pose sampling, in joint space: the base turned at most this far from straight ahead, the
#: wrist roll at most this far from 0, the other joints within their limits less a margin.
BASE_RAD = math.radians(35)
ROLL_RAD = math.radians(60)
LIMIT_MARGIN_RAD = math.radians(10)
#: The tip at most this high; the back of the wrist (where the marker goes, facing back along
#: the approach axis) turned at most this far from the camera, and the tip inside the image
#: less this fraction of its size at each side, both by the calibration in use.
MAX_TIP_Z_M = 0.30
MAX_FACING_RAD = math.radians(60)
IMAGE_MARGIN = 0.1
#: Candidates sampled per wanted pose (most miss the constraints), and the planned poses
#: tried per wanted one (the marker is not seen in every pose).
CANDIDATES_PER_POSE = 200
SPARE_FACTOR = 2


def plan_poses(profile: RobotProfile, n: int, camera: CameraModel, T_robot_cam: Array,
               seed: int = 0) -> list[Array]:
    """Up to SPARE_FACTOR * n servo keypoints, the most spread first (farthest-point order in
    joint space), within the joint limits, the tip between MIN_TIP_Z_M and MAX_TIP_Z_M and
    in view, the back of the wrist facing the camera (by T_robot_cam, the calibration in use:
    a few centimetres off only changes which poses are picked)."""
    rng = np.random.default_rng(seed)
    chain = DHChain.from_profile(profile)
    gripper = float(profile.home_servo_deg[profile.n_joints])
    low = profile.lower_limits_rad + LIMIT_MARGIN_RAD
    high = profile.upper_limits_rad - LIMIT_MARGIN_RAD
    low[0], high[0] = max(low[0], -BASE_RAD), min(high[0], BASE_RAD)
    low[-1], high[-1] = max(low[-1], -ROLL_RAD), min(high[-1], ROLL_RAD)
    Q = rng.uniform(low, high, (CANDIDATES_PER_POSE * n, profile.n_joints))
    T = fk(chain, Q)
    tip, approach = T[:, :3, 3], T[:, :3, 2]
    to_camera = T_robot_cam[:3, 3] - tip
    to_camera /= np.linalg.norm(to_camera, axis=1, keepdims=True)
    tip_cam = transform_points(invert_transform(T_robot_cam), tip)
    in_front = tip_cam[:, 2] > 0.05
    uv = camera.project_points(np.where(in_front[:, None], tip_cam, [0.0, 0.0, 1.0]))
    size = np.array([camera.width, camera.height])
    in_view = in_front & np.all((uv >= IMAGE_MARGIN * size) & (uv <= (1 - IMAGE_MARGIN) * size),
                                axis=1)
    keep = ((tip[:, 2] >= MIN_TIP_Z_M) & (tip[:, 2] <= MAX_TIP_Z_M) & in_view
            & (np.sum(-approach * to_camera, axis=1) >= math.cos(MAX_FACING_RAD)))
    candidates = Q[keep]
    if not len(candidates):
        return []
    points = (candidates - low) / (high - low)
    order = [int(np.argmin(np.linalg.norm(points - 0.5, axis=1)))]
    distance = np.linalg.norm(points - points[order[0]], axis=1)
    while len(order) < min(SPARE_FACTOR * n, len(candidates)):
        order.append(int(np.argmax(distance)))
        distance = np.minimum(distance, np.linalg.norm(points - points[order[-1]], axis=1))
    return [keypoint_servo_deg(profile, Keypoint("pose", candidates[i], gripper))
            for i in order]


def _safe_move(profile: RobotProfile, start_servo: Array, servo: Array,
               delta_t_ms: float) -> str | None:
    """None when the interpolated move passes the safety checks, else the reason."""
    path = roboeye_path(profile, np.array([start_servo, servo]), delta_t_ms)
    report = check_path(profile, path, ["current", "calibration pose"])
    return None if report.ok else report.violations[0].describe()


async def _corners_px(d: Daemon, marker_id: int, frames: int, timeout_s: float) -> Array | None:
    """The marker's corners (4, 2) averaged over `frames` frames captured from now on, or None
    when fewer than half of them saw it."""
    t0 = d.now()
    seen: list[Array] = []
    counted: set[int] = set()
    while len(counted) < frames:
        remaining = t0 + timeout_s - d.now()
        await d.fresh_world(1, max(remaining, 1e-3))  # TaskFailed when the camera stalls
        detections = d.latest_detections
        if detections is None or detections.t_capture_s < t0 \
                or detections.frame_index in counted:
            continue
        counted.add(detections.frame_index)
        seen += [m.corners_px for m in detections.markers if m.marker_id == marker_id]
    if 2 * len(seen) < frames:
        return None
    return np.mean(seen, axis=0)


def _mat(T: Array | None) -> list[list[float]] | None:
    return None if T is None else [[round(float(v), 6) for v in row] for row in T]


def use_calibration(d: Daemon, robot: RobotCalibration) -> CalibrationDir:
    """The daemon and its perception on the new robot.yaml from the next frame on."""
    calibration = dataclasses.replace(d.calibration, robot=robot)
    p = d.perception
    T_robot_world = calibration.T_robot_world()
    p.calibration, d.calibration = calibration, calibration
    p.T_robot_world = np.eye(4) if T_robot_world is None else T_robot_world
    p.mount, p.T_robot_cam_calibrated, p.T_gripper_cam = (robot.mount, robot.T_robot_cam,
                                                          robot.T_gripper_cam)
    p.marker_tracker = MarkerTracker(marker_length_m=p.marker_lengths)
    p.block_tracker = BlockTracker()
    return calibration


def save_with_backup(d: Daemon, robot: RobotCalibration) -> dict[str, str | None]:
    """robot.yaml replaced atomically; the previous one kept as robot.yaml.bak."""
    file = d.config.calibration_dir / ROBOT_FILE
    backup = None
    if file.exists():
        backup = file.with_name(ROBOT_FILE + ".bak")
        atomic_write_text(backup, file.read_text(encoding="utf-8"))
    save_robot_calibration(file, robot)
    return {"saved": str(file), "backup": None if backup is None else str(backup)}


async def _visit(runner: TaskRunner, poses: list[Array], wanted: int, marker_id: int,
                 corners_m: Array) -> tuple[list[PoseObservation], list[str]]:
    """Move through the poses until `wanted` saw the marker; the observations and why the
    other poses gave none."""
    d = runner.d
    profile = d.profile
    observations: list[PoseObservation] = []
    skipped: list[str] = []
    faults = 0
    for i, servo in enumerate(poses):
        if len(observations) >= wanted:
            break
        runner._checkpoint(f"calibrate: pose {i + 1} ({len(observations)}/{wanted} seen)",
                           0.9 * len(observations) / wanted)
        start = np.asarray(d.arm.servo_deg or profile.home_servo_deg, float)
        unsafe = _safe_move(profile, start, servo, d.arm.delta_t_ms)
        if unsafe is not None:
            skipped.append(f"pose {i + 1}: {unsafe}")
            continue
        try:
            await d.arm.ensure_ready()
            state = await d.arm.execute([servo])
        except ArmError as error:  # a link fault or reset: back to READY, the next pose
            faults += 1
            skipped.append(f"pose {i + 1}: arm: {error}")
            if faults > d.config.runner.replan_retries:
                raise
            continue
        reached = np.asarray(state.servo_deg or servo, float)[: profile.n_joints]
        corners = await _corners_px(d, marker_id, d.config.runner.look_frames,
                                    d.config.runner.look_timeout_s)
        if corners is None:
            skipped.append(f"pose {i + 1}: marker {marker_id} not seen")
            continue
        observations.append(PoseObservation(servo_deg_to_joints(profile, reached), corners_m,
                                            corners))
    return observations, skipped


async def calibrate(runner: TaskRunner, params: dict[str, Any]) -> dict[str, Any]:
    """The `calibrate` task (docs/API.md): poses, observations, solve, save, apply."""
    from roboeye.daemon.runner import TaskFailed

    d = runner.d
    previous = d.calibration.robot
    if previous is not None and previous.mount != "fixed":
        raise TaskFailed(f"calibrate: robot.yaml's mount is {previous.mount}: the daemon "
                         "calibrates a fixed camera (marker on the gripper); calibrate a "
                         "wrist camera with `roboeye calibrate robot`")
    wanted = int(params.get("poses", DEFAULT_POSES))
    marker_id = int(params.get("marker_id", DEFAULT_MARKER_ID))
    length_m = float(params.get("marker_length_mm", DEFAULT_MARKER_LENGTH_MM)) / 1000.0
    poses = plan_poses(d.profile, wanted, d.calibration.camera,
                       d.perception.T_robot_world @ invert_transform(d.perception.T_cam_world)
                       if d.perception.T_cam_world is not None
                       else d.perception.T_robot_cam_calibrated)
    try:
        observations, skipped = await _visit(runner, poses, wanted, marker_id,
                                             square_corners(length_m))
    finally:  # home, also when cancelled (after the current motion) or failed
        if not d.stopping:
            await d.arm.ensure_ready()
            await d.arm.home()
    result: dict[str, Any] = {"mount": "fixed", "marker_id": marker_id,
                              "poses_tried": len(observations) + len(skipped),
                              "poses_observed": len(observations), "skipped": skipped}
    if len(observations) < MIN_POSES:
        error = TaskFailed(f"calibrate: marker {marker_id} seen in {len(observations)} of "
                           f"{result['poses_tried']} poses, at least {MIN_POSES} needed (is "
                           "the marker on the gripper and in view?)")
        error.result = result  # type: ignore[attr-defined]
        raise error
    runner._checkpoint("calibrate: solve", 0.95)
    chain = DHChain.from_profile(d.profile)
    fit = calibrate_robot_camera(d.calibration.camera, observations, lambda Q: fk(chain, Q))
    T_robot_cam = invert_transform(fit.A)
    extrinsics = d.calibration.extrinsics
    T_robot_world = None if extrinsics is None else T_robot_cam @ extrinsics.T_cam_world
    result.update({
        "rms_px": round(fit.rms_px, 4), "initial_rms_px": round(fit.initial_rms_px, 4),
        "per_pose_rms_px": [round(float(v), 4) for v in fit.per_pose_rms_px],
        "T_robot_cam": _mat(T_robot_cam), "T_gripper_marker": _mat(fit.B),
        "T_robot_world": _mat(T_robot_world)})
    old = d.perception.T_robot_world
    if T_robot_world is not None:
        result["change"] = {
            "moved_mm": round(1000 * float(np.linalg.norm(T_robot_world[:3, 3] - old[:3, 3])), 2),
            "turned_deg": round(math.degrees(rotation_angle_between(T_robot_world[:3, :3],
                                                                    old[:3, :3])), 3)}
    if fit.rms_px > MAX_RMS_PX:
        error = TaskFailed(f"calibrate: reprojection RMS {fit.rms_px:.2f} px over "
                           f"{MAX_RMS_PX:g} px: not saved (marker_length_mm right? the marker "
                           "firmly on the gripper?)")
        error.result = result  # type: ignore[attr-defined]
        raise error
    robot = RobotCalibration("fixed", T_robot_cam, None, fit.B, T_robot_world, fit.rms_px,
                             len(observations), f"daemon calibrate task: marker {marker_id}, "
                             f"{len(observations)} poses, closed form + refinement")
    result.update(save_with_backup(d, robot))
    use_calibration(d, robot)
    return result
