"""Property tests of the SE(3) helpers."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from roboeye import geometry as g

finite = st.floats(-3.0, 3.0, allow_nan=False)
vec3 = st.tuples(finite, finite, finite).map(np.array)


@given(vec3)
def test_rvec_round_trip(rvec: np.ndarray) -> None:
    R = g.rvec_to_matrix(rvec)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-10)
    assert np.isclose(np.linalg.det(R), 1.0)
    assert np.allclose(g.rvec_to_matrix(g.matrix_to_rvec(R)), R, atol=1e-7)


@given(vec3, vec3, vec3)
def test_inverse_transform_round_trip(rvec, tvec, point) -> None:
    T = g.transform_from_rvec_tvec(rvec, tvec)
    back = g.transform_points(g.invert_transform(T), g.transform_points(T, point))
    assert np.allclose(back, point, atol=1e-9)


@given(finite, st.floats(-1.5, 1.5), finite)
def test_rpy_round_trip(roll, pitch, yaw) -> None:
    R = g.rpy_to_matrix(roll, pitch, yaw)
    assert np.allclose(g.rpy_to_matrix(*g.matrix_to_rpy(R)), R, atol=1e-7)


def test_rvec_near_pi_keeps_axis() -> None:
    axis = np.array([1.0, 2.0, -2.0]) / 3.0
    R = g.rvec_to_matrix(axis * (np.pi - 1e-9))
    assert np.allclose(np.abs(g.matrix_to_rvec(R)), np.abs(axis * np.pi), atol=1e-6)


def test_project_to_so3_fixes_reflection_and_scale() -> None:
    M = 2.0 * g.rot_z(0.3) + 0.01
    R = g.project_to_so3(M)
    assert np.isclose(np.linalg.det(R), 1.0)
    assert g.rotation_angle_between(R, g.rot_z(0.3)) < 0.02
