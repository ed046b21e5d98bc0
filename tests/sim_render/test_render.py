"""Renderer geometry: rendered edges where the projection puts them, occlusion, depth."""

from __future__ import annotations

import numpy as np
import pytest

from roboeye.camera_model import CameraModel
from roboeye.geometry import make_transform, rot_x
from roboeye.sim import render as R

#: Face-down camera at 0.5 m above the table: the world x axis is image right.
T_CAM_WORLD = make_transform(rot_x(np.pi), [0.0, 0.0, 0.5])


def small_camera(dist=(0.0, 0.0, 0.0, 0.0, 0.0)) -> CameraModel:
    K = [[400.0, 0.0, 159.3], [0.0, 401.0, 119.6], [0.0, 0.0, 1.0]]
    return CameraModel(320, 240, K, np.asarray(dist))


def black_square(side_m: float, centre_world, z_m: float = 0.0) -> R.TexturedPlane:
    texture = np.zeros((1, 1), np.uint8)
    T = make_transform(np.eye(3), [centre_world[0], centre_world[1], z_m])
    return R.TexturedPlane(texture, side_m, side_m, T)


@pytest.mark.parametrize("offset", [(0.0, 0.0), (0.00031, -0.00017), (0.0123, 0.0071)])
def test_black_square_area_and_centroid_match_projection(offset):
    """Box filtering means darkness per row sums to the square's width in pixels, and its
    centroid is the projected centre: an edge bias of 0.02 px would fail this."""
    camera = small_camera()
    side = 0.05
    scene = R.Scene(planes=[black_square(side, offset)], table=None,
                    lighting=R.Lighting(ambient=1.0), background_bgr=(255, 255, 255))
    out = R.render(scene, camera, T_CAM_WORLD, supersample=8)
    darkness = 1.0 - out.image[..., 1].astype(float) / 255.0
    corners = R.project_world_points(camera, T_CAM_WORLD, R.marker_corners_world(
        side, make_transform(np.eye(3), [offset[0], offset[1], 0.0])))
    width_px = corners[:, 0].max() - corners[:, 0].min()
    height_px = corners[:, 1].max() - corners[:, 1].min()
    rows = np.arange(int(corners[:, 1].min()) + 2, int(corners[:, 1].max()) - 1)
    # Per row: uint8 rounding and 64 multi-jittered rays per pixel; averaged: no bias.
    assert darkness[rows].sum(axis=1) == pytest.approx(width_px, abs=0.025)
    assert darkness[rows].sum(axis=1).mean() == pytest.approx(width_px, abs=0.01)
    cols = np.arange(int(corners[:, 0].min()) + 2, int(corners[:, 0].max()) - 1)
    assert darkness[:, cols].sum(axis=0).mean() == pytest.approx(height_px, abs=0.01)
    u, v = np.meshgrid(np.arange(camera.width), np.arange(camera.height))
    centroid = np.array([(darkness * u).sum(), (darkness * v).sum()]) / darkness.sum()
    assert centroid == pytest.approx(corners.mean(axis=0), abs=0.01)


def test_nearer_plane_occludes_and_depth_is_camera_z():
    camera = small_camera(dist=(0.08, -0.02, 0.0, 0.0, 0.0))
    low = black_square(0.2, (0.0, 0.0), z_m=0.0)
    high = R.TexturedPlane(np.full((1, 1), 255, np.uint8), 0.04, 0.04,
                           make_transform(np.eye(3), [0.0, 0.0, 0.1]))
    scene = R.Scene(planes=[low, high], table=None)
    out = R.render(scene, camera, T_CAM_WORLD)
    centre = R.project_world_points(camera, T_CAM_WORLD, [[0.0, 0.0, 0.1]])[0]
    u, v = np.rint(centre).astype(int)
    assert out.labels[v, u] == 2
    assert out.image[v, u, 0] > 100
    assert out.depth_m[v, u] == pytest.approx(0.4, abs=1e-9)
    ring = R.project_world_points(camera, T_CAM_WORLD, [[0.05, 0.0, 0.0]])[0]
    u, v = np.rint(ring).astype(int)
    assert out.labels[v, u] == 1
    assert out.image[v, u, 0] < 5
    assert out.depth_m[v, u] == pytest.approx(0.5, abs=1e-9)
    assert np.isinf(out.depth_m[0, 0]) and out.labels[0, 0] == -1
