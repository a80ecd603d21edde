"""Ego-frame transforms: exact numbers, round trips, batch and pixel consistency."""

import numpy as np
import pytest

from sapi_sumo.scene.frames import (
    ego_to_pixel,
    ego_to_world,
    ego_to_world_batch,
    world_to_ego,
    world_to_ego_batch,
    world_to_pixel_affine,
)
from sapi_sumo.scene.raster import RasterConfig


def test_heading_north_exact_numbers():
    origin = np.array([3.0, -2.0])
    pts = origin + np.array([[0.0, 10.0], [10.0, 0.0], [-4.0, 0.0], [0.0, -1.0]])
    ego = world_to_ego(pts, origin, np.pi / 2)
    np.testing.assert_allclose(ego, [[0, 10], [10, 0], [-4, 0], [0, -1]], atol=1e-12)


def test_heading_east_exact_numbers():
    ego = world_to_ego(np.array([[10.0, 0.0], [0.0, -5.0]]), np.zeros(2), 0.0)
    np.testing.assert_allclose(ego, [[0, 10], [5, 0]], atol=1e-12)  # south is right of east


@pytest.mark.parametrize("heading_rad", [0.0, 0.3, np.pi / 2, 2.5, -1.9, np.pi])
def test_round_trip(heading_rad):
    rng = np.random.default_rng(0)
    pts = rng.normal(scale=50.0, size=(20, 2))
    origin = np.array([12.0, -7.0])
    back = ego_to_world(world_to_ego(pts, origin, heading_rad), origin, heading_rad)
    np.testing.assert_allclose(back, pts, atol=1e-9)


def test_batch_matches_single():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(4, 6, 2)) * 30
    origins = rng.normal(size=(4, 2)) * 10
    headings = rng.uniform(-np.pi, np.pi, size=4)
    batch = world_to_ego_batch(pts, origins, headings)
    for b in range(4):
        np.testing.assert_allclose(batch[b], world_to_ego(pts[b], origins[b], headings[b]))
    np.testing.assert_allclose(ego_to_world_batch(batch, origins, headings), pts, atol=1e-9)


def test_ego_to_pixel_convention():
    cfg = RasterConfig()
    px = ego_to_pixel(np.array([[0.0, 0.0], [0.0, 12.0], [6.0, 0.0]]), cfg)
    np.testing.assert_allclose(px, [[24, 96], [24, 86], [29, 96]])


def test_affine_equals_composition():
    cfg = RasterConfig()
    rng = np.random.default_rng(2)
    pts = rng.normal(size=(10, 2)) * 40
    origin, heading = np.array([5.0, 8.0]), 0.77
    affine = world_to_pixel_affine(origin[None], np.array([heading]), cfg)[0]
    direct = ego_to_pixel(world_to_ego(pts, origin, heading), cfg)
    np.testing.assert_allclose(pts @ affine[:, :2].T + affine[:, 2], direct, atol=1e-9)
