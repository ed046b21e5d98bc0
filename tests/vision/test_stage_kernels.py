"""The vectorised kernels of the RoboEye stages against plain references: duplicate quads by
all pairs, line fits by the scatter matrix's eigenvector, the pose Jacobian by differences."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from roboeye.camera_model import CameraModel
from roboeye.vision.pose import project, rotation_exp
from roboeye.vision.roi_refinement import unique_quads
from roboeye.vision.subpixel import _fit_lines


def _unique_all_pairs(quads: np.ndarray, tolerance_px: float = 2.0) -> np.ndarray:
    keep = []
    for i, quad in enumerate(quads):
        same = any(
            np.linalg.norm(quad - np.roll(quads[j], s, axis=0), axis=1).max() <= tolerance_px
            for j in range(i)
            for s in range(4)
        )
        keep.append(not same)
    return quads[np.array(keep, dtype=bool)] if len(quads) else quads


@given(st.integers(0, 2**32 - 1), st.integers(0, 14), st.floats(0.1, 3.0))
@settings(max_examples=200, deadline=None)
def test_unique_quads_equals_the_all_pairs_check(seed, n, spread_px) -> None:
    """Traces of one region under two thresholds: the same corners up to noise, another start
    corner, in any order among distinct regions (some of them close together)."""
    rng = np.random.default_rng(seed)
    regions = rng.uniform(0, 40, (max(n // 2, 1), 4, 2))
    traces = np.concatenate(
        [regions, np.roll(regions, int(rng.integers(4)), axis=1)
         + rng.normal(0, spread_px, regions.shape)]
    )
    quads = traces[rng.permutation(len(traces))][:n]
    np.testing.assert_array_equal(unique_quads(quads), _unique_all_pairs(quads))


@given(st.integers(0, 2**32 - 1), st.floats(0.0, np.pi), st.floats(0.0, 2.0))
@settings(max_examples=100, deadline=None)
def test_line_fit_normal_is_the_scatter_matrix_minor_eigenvector(seed, angle, noise_px) -> None:
    rng = np.random.default_rng(seed)
    direction = np.array([np.cos(angle), np.sin(angle)])
    t = rng.uniform(-20, 20, (3, 4, 15, 1))
    points = rng.uniform(0, 100, (3, 4, 1, 2)) + t * direction
    points = points + rng.normal(0, noise_px + 1e-3, points.shape)
    valid = rng.random((3, 4, 15)) > 0.2
    normal, c, enough = _fit_lines(points, valid)
    assert np.allclose(np.linalg.norm(normal, axis=-1), 1.0)
    # The same robust reweighting with the eigenvector of the weighted scatter matrix.
    w = valid.astype(float)
    for _ in range(2):
        safe = np.maximum(w.sum(axis=-1), 1.0)[..., None]
        centre = (points * w[..., None]).sum(axis=-2) / safe
        diff = points - centre[..., None, :]
        scatter = np.einsum("...s,...si,...sj->...ij", w, diff, diff)
        expected = np.linalg.eigh(scatter)[1][..., :, 0]
        residual = np.abs(np.einsum("...si,...i->...s", diff, expected))
        spread = np.sqrt((residual**2 * w).sum(axis=-1) / safe[..., 0])
        w = w * (residual <= np.maximum(2.5 * spread, 0.3)[..., None])
    alignment = np.abs(np.einsum("...i,...i->...", normal, expected))
    assert np.all(alignment[enough] > 1 - 1e-9)
    np.testing.assert_allclose(c, np.einsum("...i,...i->...", normal, centre), atol=1e-9)


def test_projection_jacobian_matches_differences() -> None:
    camera = CameraModel(1920, 1080, [[1400.0, 0, 960], [0, 1400.0, 540], [0, 0, 1]],
                         [0.1, -0.2, 0.001, -0.002, 0.05])
    rng = np.random.default_rng(3)
    R = rotation_exp(rng.normal(0, 1, (6, 3)))
    t = rng.normal(0, 0.1, (6, 3)) + np.array([0.0, 0.0, 0.7])
    points = rng.normal(0, 0.02, (6, 4, 3))
    _, J = project(camera, R, t, points, with_jacobian=True)
    eps = 1e-7
    for k in range(6):
        step = np.zeros((6, 6))
        step[:, k] = eps
        plus, _ = project(camera, rotation_exp(step[:, :3]) @ R, t + step[:, 3:], points)
        minus, _ = project(camera, rotation_exp(-step[:, :3]) @ R, t - step[:, 3:], points)
        np.testing.assert_allclose(J[..., k], (plus - minus) / (2 * eps), rtol=1e-5, atol=1e-4)
