"""Traffic-channel encodings beyond the paper's: the direction a vehicle faces.

The paper's traffic channel (scene/raster.py) draws every other vehicle as a box whose value
says how fast and how big it is, 255 * (1 - exp(-1 / (0.01 * s * v^2 + 1))): always in
1..161 (161 at v = 0), and the same whichever way the box faces, so a car coming towards the
target and one driving away from it look alike. `heading_mark` adds the direction of motion
to the same channel, in a value the paper's formula never gives: the front `MARK_M` metres of
every box (at most a third of its length) are drawn over it at MARK_VALUE = 255, a bright nose.
SUMO vehicles never reverse, so the nose is also the sign of the speed along the box's axis.

Only `Rasteriser.render` calls this, after the paper's boxes, and only when
`RasterConfig.traffic_encoding` is not "paper": a dataset of the paper's encoding keeps its
bytes.
"""

from __future__ import annotations

import cv2
import numpy as np

TRAFFIC_ENCODINGS = ("paper", "heading_mark")
MARK_VALUE = 255
MARK_M = 1.5


def draw_heading_marks(
    images: np.ndarray,
    to_pixels,
    affine: np.ndarray,
    targets: np.ndarray,
    x_m: np.ndarray,
    y_m: np.ndarray,
    heading_rad: np.ndarray,
    length_m: np.ndarray,
    width_m: np.ndarray,
    *,
    inset_m: float,
    metres_per_px: float,
    line: int,
    shift: int,
) -> None:
    """Draw every vehicle's nose into `images` (K, H, W) uint8, the traffic channel of the K
    frames of `targets`, never the frame's own target.

    to_pixels(affine (P, 1, 2, 3), world points (P, 4, 2)) -> cv2 fixed-point (P, 4, 2) int32:
    the rasteriser's own mapping, so marks sit exactly on its boxes. Per-vehicle inputs are
    (N,), world metres and radians; inset_m shrinks each mark as the boxes are shrunk.
    """
    k, h, w = images.shape
    length = np.asarray(length_m, dtype=np.float64)
    width = np.asarray(width_m, dtype=np.float64)
    heading = np.asarray(heading_rad, dtype=np.float64)
    mark = np.minimum(MARK_M, length / 3.0)
    front = length / 2.0 - inset_m  # the drawn box's front edge, from the centre
    back = np.maximum(front - mark, -front)
    half_w = np.maximum(width / 2.0 - inset_m, 5e-4)
    cos, sin = np.cos(heading), np.sin(heading)
    fwd, left = np.stack([cos, sin], -1), np.stack([-sin, cos], -1)  # (N, 2)
    centre = np.stack([x_m, y_m], -1).astype(np.float64)
    corners = np.stack(
        [
            centre + fwd * front[:, None] + left * half_w[:, None],
            centre + fwd * front[:, None] - left * half_w[:, None],
            centre + fwd * back[:, None] - left * half_w[:, None],
            centre + fwd * back[:, None] + left * half_w[:, None],
        ],
        axis=1,
    )  # (N, 4, 2)
    # cull: vehicles whose box may touch the frame, never the frame's target
    centre_px = centre @ affine[:, :, :2].transpose(0, 2, 1) + affine[:, None, :, 2]  # (K, N, 2)
    margin = 0.5 * np.hypot(length, width) / metres_per_px + 1.0
    u, v = centre_px[..., 0], centre_px[..., 1]
    visible = (u > -margin) & (u < w + margin) & (v > -margin) & (v < h + margin)
    visible[np.arange(k), np.asarray(targets, dtype=np.int64)] = False
    frame_idx, veh_idx = np.nonzero(visible)
    if not len(frame_idx):
        return
    polygons = to_pixels(affine[frame_idx][:, None], corners[veh_idx])
    for polygon, frame in zip(polygons, frame_idx.tolist(), strict=True):
        cv2.fillConvexPoly(images[frame], polygon, MARK_VALUE, line, shift)


__all__ = ["MARK_M", "MARK_VALUE", "TRAFFIC_ENCODINGS", "draw_heading_marks"]
