"""A constant-velocity pose filter: filterpy's linear Kalman filter plus an orientation error state.

State (12): position p, velocity v, orientation error d (rotation vector), angular velocity w,
all in the tracker's frame. The orientation itself lives outside the linear state as a
rotation matrix `R_ref`; the filter only carries the small error `d` about it
(`R = exp([d]x) @ R_ref`), which is folded into `R_ref` and reset to zero after every predict
and update. Quaternion components are never filtered linearly.

Why constant angular velocity rather than an orientation random walk: the objects we track
are moved by the arm (base yaw, wrist roll), so their orientation changes smoothly; a random
walk lags by a constant angle during any steady rotation, a constant-rate model does not, and
for a static marker the estimated rate settles at zero and smooths as much.

Process noise is white acceleration (continuous), per axis, so any frame interval works. It
is low, so a still or steadily moving marker is smoothed hard; a sudden start or stop fails
the gate for a few frames in a row, and the track restarts from the measurement (see Track).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter
from numpy.typing import NDArray

from roboeye.geometry import make_transform, matrix_to_rvec, rot_z, rvec_to_matrix

Array = NDArray[np.float64]

#: Measurement rows of the state: position and orientation error.
_H = np.zeros((6, 12))
_H[0:3, 0:3] = np.eye(3)
_H[3:6, 6:9] = np.eye(3)


@dataclass(frozen=True)
class MotionNoise:
    """White-acceleration spectral densities (m^2/s^3 and rad^2/s^3) and the initial spreads."""

    accel_psd: float = 2e-7
    angular_accel_psd: float = 2e-5
    initial_speed_std_m_s: float = 0.5
    initial_rate_std_rad_s: float = 1.0


def _block(dt: float, psd: float) -> Array:
    """Discretised white-acceleration noise of one axis pair (value, rate)."""
    return psd * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])


def _transition_and_noise(dt: float, motion: MotionNoise) -> tuple[Array, Array]:
    F = np.eye(12)
    Q = np.zeros((12, 12))
    for value, rate, psd in ((0, 3, motion.accel_psd), (6, 9, motion.angular_accel_psd)):
        block = _block(dt, psd)
        for axis in range(3):
            i, j = value + axis, rate + axis
            F[i, j] = dt
            Q[np.ix_([i, j], [i, j])] = block
    return F, Q


def symmetric_closest(R_measured: Array, R_ref: Array, symmetry_order: int) -> Array:
    """The measured orientation, turned about its own z by the symmetry nearest R_ref.

    A cube seen from above reads the same every 90 degrees (order 4), a cuboid every 180 (2);
    order 0 is full rotational symmetry (a cylinder): the yaw is taken from R_ref.
    """
    if symmetry_order == 1:
        return R_measured
    if symmetry_order == 0:
        relative = R_measured.T @ R_ref
        yaw = np.arctan2(relative[1, 0], relative[0, 0])
        return R_measured @ rot_z(yaw)
    turns = (rot_z(2.0 * np.pi * k / symmetry_order) for k in range(symmetry_order))
    candidates = [R_measured @ turn for turn in turns]
    return min(candidates, key=lambda R: np.linalg.norm(matrix_to_rvec(R @ R_ref.T)))


class PoseFilter:
    """Filtered pose and twist of one object; all poses are in the tracker's frame."""

    def __init__(
        self,
        T_frame_object: Array,
        covariance: Array,
        motion: MotionNoise,
        velocity: tuple[Array, Array] | None = None,
    ) -> None:
        """Start at a measured pose; `velocity` (mean, 3x3 covariance) when two measurements
        gave one, else at rest with the motion model's initial spread."""
        self.motion = motion
        self.kf = KalmanFilter(dim_x=12, dim_z=6)
        self.kf.x = np.zeros((12, 1))
        self.kf.x[0:3, 0] = T_frame_object[:3, 3]
        self.kf.H = _H.copy()
        P = np.zeros((12, 12))
        P[np.ix_([0, 1, 2, 6, 7, 8], [0, 1, 2, 6, 7, 8])] = covariance
        P[3:6, 3:6] = np.eye(3) * motion.initial_speed_std_m_s**2
        if velocity is not None:
            self.kf.x[3:6, 0] = velocity[0]
            P[3:6, 3:6] = velocity[1]
        P[9:12, 9:12] = np.eye(3) * motion.initial_rate_std_rad_s**2
        self.kf.P = P
        self.R_ref = T_frame_object[:3, :3].copy()

    # -- state -------------------------------------------------------------------------------
    @property
    def position_m(self) -> Array:
        return self.kf.x[0:3, 0].copy()

    @property
    def velocity_m_s(self) -> Array:
        return self.kf.x[3:6, 0].copy()

    @property
    def angular_velocity_rad_s(self) -> Array:
        return self.kf.x[9:12, 0].copy()

    @property
    def T_frame_object(self) -> Array:
        return make_transform(self.R_ref, self.position_m)

    @property
    def covariance(self) -> Array:
        """6x6 covariance of [position, orientation error]."""
        return _H @ self.kf.P @ _H.T

    def _fold_orientation_error(self) -> None:
        self.R_ref = rvec_to_matrix(self.kf.x[6:9, 0]) @ self.R_ref
        self.kf.x[6:9, 0] = 0.0

    # -- filtering ---------------------------------------------------------------------------
    def predict(self, dt_s: float) -> None:
        """Advance by dt_s seconds (0 does nothing; the caller rejects negative steps)."""
        if dt_s <= 0.0:
            return
        F, Q = _transition_and_noise(dt_s, self.motion)
        self.kf.predict(F=F, Q=Q)
        self._fold_orientation_error()

    def _measurement_vector(self, T_frame_object: Array, symmetry_order: int) -> Array:
        R_meas = symmetric_closest(T_frame_object[:3, :3], self.R_ref, symmetry_order)
        return np.concatenate([T_frame_object[:3, 3], matrix_to_rvec(R_meas @ self.R_ref.T)])

    def innovation(
        self, T_frame_object: Array, covariance: Array, symmetry_order: int = 1
    ) -> tuple[Array, Array]:
        """Residual z - Hx (position, rotation vector) and its covariance S."""
        y = self._measurement_vector(T_frame_object, symmetry_order) - _H @ self.kf.x[:, 0]
        return y, _H @ self.kf.P @ _H.T + covariance

    def update(self, T_frame_object: Array, covariance: Array, symmetry_order: int = 1) -> None:
        z = self._measurement_vector(T_frame_object, symmetry_order)
        self.kf.update(z.reshape(6, 1), R=covariance)
        self._fold_orientation_error()
