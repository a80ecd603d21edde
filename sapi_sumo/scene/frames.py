"""The ego-frame transform, written once and used everywhere.

Frames:
- world: the SUMO network's x/y in metres; heading is a math angle in radians,
  counter-clockwise from +x (east). North = pi/2.
- ego (of a target at one step): origin at the target's centre, +y forward along its heading,
  +x to its right. A point 10 m ahead is (0, 10); one 5 m to the right is (5, 0).
- pixel (of the raster, see `RasterConfig`): continuous image coordinates (u, v) with u to the
  right along columns and v down along rows; pixel (row j, col i) covers [i, i+1) x [j, j+1).
  u = W/2 + x/res, v = H - y/res: the target centre sits at (W/2, H), the middle of the
  image's bottom edge, and row 0 is the far end ahead. Every drawing (renders, frame
  panels, the world view) maps metres to pixels with `to_canvas_px` and its own anchor.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from sapi_sumo.scene.raster import RasterConfig


def _axes(heading_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward and right unit vectors in world, each (..., 2), for math headings (...,)."""
    cos, sin = np.cos(heading_rad), np.sin(heading_rad)
    forward = np.stack([cos, sin], axis=-1)
    right = np.stack([sin, -cos], axis=-1)
    return forward, right


def world_to_ego_batch(
    points_xy_m: np.ndarray, origin_xy_m: np.ndarray, heading_rad: np.ndarray
) -> np.ndarray:
    """World points (B, N, 2) to the ego frames of B origins (B, 2) with headings (B,)."""
    forward, right = _axes(np.asarray(heading_rad, dtype=np.float64))
    delta = np.asarray(points_xy_m, dtype=np.float64) - np.asarray(origin_xy_m)[:, None, :]
    x = np.einsum("bnk,bk->bn", delta, right)
    y = np.einsum("bnk,bk->bn", delta, forward)
    return np.stack([x, y], axis=-1)


def ego_to_world_batch(
    points_ego_m: np.ndarray, origin_xy_m: np.ndarray, heading_rad: np.ndarray
) -> np.ndarray:
    """Ego points (B, N, 2) of B frames (origins (B, 2), headings (B,)) back to world (B, N, 2)."""
    forward, right = _axes(np.asarray(heading_rad, dtype=np.float64))
    pts = np.asarray(points_ego_m, dtype=np.float64)
    world = pts[..., 0:1] * right[:, None, :] + pts[..., 1:2] * forward[:, None, :]
    return world + np.asarray(origin_xy_m, dtype=np.float64)[:, None, :]


def world_to_ego(
    points_xy_m: np.ndarray, origin_xy_m: np.ndarray, heading_rad: float
) -> np.ndarray:
    """World points (N, 2) to the ego frame at origin (2,) with math heading (radians)."""
    pts = np.asarray(points_xy_m, dtype=np.float64)[None]
    return world_to_ego_batch(pts, np.asarray(origin_xy_m)[None], np.asarray([heading_rad]))[0]


def ego_to_world(
    points_ego_m: np.ndarray, origin_xy_m: np.ndarray, heading_rad: float
) -> np.ndarray:
    """Ego points (N, 2) of the frame at origin (2,) with math heading back to world (N, 2)."""
    pts = np.asarray(points_ego_m, dtype=np.float64)[None]
    return ego_to_world_batch(pts, np.asarray(origin_xy_m)[None], np.asarray([heading_rad]))[0]


def to_canvas_px(
    points_m: np.ndarray, metres_per_px: float, anchor_px: tuple[float, float]
) -> np.ndarray:
    """Points (..., 2) of a frame with +y up (ego metres, or world offsets for a north-up
    view) to continuous pixels (u, v) of an image whose frame origin sits at `anchor_px`:
    u = anchor_u + x / res, v = anchor_v - y / res (image rows grow downwards)."""
    pts = np.asarray(points_m, dtype=np.float64)
    u = anchor_px[0] + pts[..., 0] / metres_per_px
    v = anchor_px[1] - pts[..., 1] / metres_per_px
    return np.stack([u, v], axis=-1)


def from_canvas_px(
    points_px: np.ndarray, metres_per_px: float, anchor_px: tuple[float, float]
) -> np.ndarray:
    """Inverse of `to_canvas_px`: continuous pixels (..., 2) back to metres (..., 2)."""
    pts = np.asarray(points_px, dtype=np.float64)
    x = (pts[..., 0] - anchor_px[0]) * metres_per_px
    y = (anchor_px[1] - pts[..., 1]) * metres_per_px
    return np.stack([x, y], axis=-1)


def ego_to_pixel(points_ego_m: np.ndarray, config: RasterConfig) -> np.ndarray:
    """Ego points (..., 2) in metres to continuous raster pixels (u, v) (..., 2): the target
    centre at (W/2, H), the middle of the image's bottom edge."""
    return to_canvas_px(
        points_ego_m, config.metres_per_px, (config.width_px / 2.0, config.height_px)
    )


def world_to_pixel_affine(
    origin_xy_m: np.ndarray, heading_rad: np.ndarray, config: RasterConfig
) -> np.ndarray:
    """Affine maps (B, 2, 3) from world metres to continuous pixels for B frames.

    origin_xy_m: (B, 2); heading_rad: (B,). For one frame's matrix A and world point p (2,),
    A[:, :2] @ p + A[:, 2] equals ego_to_pixel(world_to_ego(p, ...)).
    """
    origin = np.asarray(origin_xy_m, dtype=np.float64)
    forward, right = _axes(np.asarray(heading_rad, dtype=np.float64))
    inv_res = 1.0 / config.metres_per_px
    affine = np.empty((origin.shape[0], 2, 3))
    affine[:, 0, :2] = right * inv_res
    affine[:, 1, :2] = -forward * inv_res
    affine[:, 0, 2] = config.width_px / 2.0 - inv_res * np.einsum("bk,bk->b", right, origin)
    affine[:, 1, 2] = config.height_px + inv_res * np.einsum("bk,bk->b", forward, origin)
    return affine
