"""OpenCV rasteriser of the SAPI environment representation E_t = stack(X1 LRA, X2 traffic).

Image layout (see `sapi_sumo.scene.frames` for the frames): continuous pixel coordinates
u = W/2 + x/res, v = H - y/res of ego metres (x right, y forward). The target centre sits at
(u, v) = (W/2, H): the middle of the bottom edge; row 0 is the far end ahead. A pixel (row j,
col i) is filled when its centre (i + 0.5, j + 0.5) lies inside a drawn shape. OpenCV's LINE_8
fill takes every pixel the polygon touches (a half-pixel growth on all sides), so shapes are
inset by half a pixel before drawing; vertices are passed with 1/16 pixel precision. A shape
thinner than a pixel still fills at least one pixel.

Channels (uint8):
- 0, LRA: 255 on every legally reachable lane segment (`reachable_segments`), drawn as the
  lane's strip of its own width along its shape, cut at the segment ends; else 0.
- 1, traffic: every vehicle other than the target as an oriented box of its real length and
  width centred on its true centre, value round(255 * (1 - exp(-1 / (0.01 * s * v^2 + 1))))
  with v its speed (m/s) and s its size (length*width m^2, or length m). The value is raised
  to at least 1 so that a vehicle never vanishes into the 0 background. Where boxes overlap
  the pixel gets the MAXIMUM of their values (boxes are drawn in increasing value order).
  Boxes partly outside the image are clipped; vehicles whose box cannot reach the image are
  culled by a distance test before drawing.

Caching: full-lane strip polygons are built once per network; the LRA of a
(lane, lane position quantised to `lra_pos_step_m`, vClass) is cached as one world-vertex
array, mapped to pixels with one affine multiply per frame. The uncached path
(`cache_lra=False`) computes the same polygons afresh and gives identical pixels. There is no
prerendered map layer: every frame is drawn directly.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from sapi_sumo.scene.frames import world_to_pixel_affine
from sapi_sumo.scene.lanegraph import BEHIND_M, reachable_segments, segment_polygon
from sapi_sumo.sumo.netreader import LaneGraph

_SHIFT = 4  # cv2 fixed-point bits: vertices at 1/16 pixel
_SCALE = float(1 << _SHIFT)
LRA_VALUE = 255
# LRA of one target in world metres: vertices (M, 2), each polygon's (start, end) rows
LraPolygons = tuple[np.ndarray, tuple[tuple[int, int], ...]]


@dataclass(frozen=True)
class RasterConfig:
    """Raster geometry and content options.

    Default 96 x 48 px at 1.2 m/px covers 115.2 m ahead of the target and +-28.8 m sideways:
    more than the LRA's d = 100 m ahead, so the LRA's far end (which a test measures) is in
    view. behind_m: how far behind the lane position (SUMO's, the front bumper) c1/c3 start;
    None (the default) = the target's own length, so its LRA starts at its rear and the
    whole vehicle sits on it (a 12 m bus as much as a car). lra_pos_step_m: lane positions
    (and lengths) are quantised to this step for the LRA and its cache.
    """

    height_px: int = 96
    width_px: int = 48
    metres_per_px: float = 1.2
    d_m: float = 100.0
    anti_alias: bool = False
    size_mode: str = "area"
    behind_m: float | None = None
    lra_pos_step_m: float = 0.5

    def __post_init__(self) -> None:
        if self.height_px <= 0 or self.width_px <= 0:
            raise ValueError(f"raster size must be positive, got {self.height_px}x{self.width_px}")
        if self.metres_per_px <= 0 or self.d_m <= 0 or self.lra_pos_step_m <= 0:
            raise ValueError("metres_per_px, d_m and lra_pos_step_m must be positive")
        if self.size_mode not in ("area", "length"):
            raise ValueError(f"size_mode must be 'area' or 'length', got {self.size_mode!r}")


def traffic_value(
    speed_mps: np.ndarray, length_m: np.ndarray, width_m: np.ndarray, size_mode: str = "area"
) -> np.ndarray:
    """Traffic pixel values (N,) uint8 in 1..255: 255*(1-exp(-1/(0.01*s*v^2+1)))."""
    speed = np.asarray(speed_mps, dtype=np.float64)
    size = np.asarray(length_m, dtype=np.float64)
    if size_mode == "area":
        size = size * np.asarray(width_m, dtype=np.float64)
    value = 255.0 * (1.0 - np.exp(-1.0 / (0.01 * size * speed**2 + 1.0)))
    return np.clip(np.rint(value), 1, 255).astype(np.uint8)


def box_corners(
    x_m: np.ndarray,
    y_m: np.ndarray,
    heading_rad: np.ndarray,
    length_m: np.ndarray,
    width_m: np.ndarray,
) -> np.ndarray:
    """World corners (N, 4, 2) of oriented boxes centred on (x, y), in drawing order."""
    cos, sin = np.cos(heading_rad), np.sin(heading_rad)
    half_l = np.asarray(length_m, dtype=np.float64) / 2.0
    half_w = np.asarray(width_m, dtype=np.float64) / 2.0
    fwd = np.stack([cos * half_l, sin * half_l], axis=-1)  # (N, 2)
    left = np.stack([-sin * half_w, cos * half_w], axis=-1)
    centre = np.stack([x_m, y_m], axis=-1).astype(np.float64)
    return np.stack(
        [centre + fwd + left, centre + fwd - left, centre - fwd - left, centre - fwd + left], axis=1
    )


def _to_fixed(points_px: np.ndarray) -> np.ndarray:
    """Continuous pixel coords -> cv2 fixed-point int32 (cv2 integer = pixel centre)."""
    return np.rint((points_px - 0.5) * _SCALE).astype(np.int32)


class Rasteriser:
    """Renders (K, 2, H, W) uint8 frames for K targets among the vehicles of one step."""

    def __init__(
        self,
        graph: LaneGraph,
        config: RasterConfig | None = None,
        cache_lra: bool = True,
        max_cache_entries: int = 200_000,
    ) -> None:
        self.graph = graph
        self.config = config or RasterConfig()
        self.cache_lra = cache_lra
        self.max_cache_entries = max_cache_entries
        self._line = cv2.LINE_AA if self.config.anti_alias else cv2.LINE_8
        # half-pixel inset undoing LINE_8's growth (anti-aliased edges are drawn as given)
        self.inset_m = 0.0 if self.config.anti_alias else 0.5 * self.config.metres_per_px
        # lane id -> world strip polygon (P, 2) of the whole lane, built once per network
        self.lane_strips = {
            lane_id: segment_polygon(lane, 0.0, lane.length_m, self.inset_m)
            for lane_id, lane in graph.lanes.items()
        }
        self._lra_cache: dict[tuple[str, int, str, int], LraPolygons] = {}

    def lra_polygons(
        self, lane_id: str, lane_pos_m: float, vclass: str, length_m: float = BEHIND_M
    ) -> LraPolygons:
        """LRA strips in world metres: all vertices (M, 2) and each polygon's (start, end) rows.

        length_m: the target's length; c1 starts that far behind its front bumper (unless the
        config fixes `behind_m`).
        """
        step = self.config.lra_pos_step_m
        pos_q = int(round(float(lane_pos_m) / step))
        behind = self.config.behind_m if self.config.behind_m is not None else float(length_m)
        behind_q = int(round(behind / step))
        key = (lane_id, pos_q, vclass, behind_q)
        if self.cache_lra:
            hit = self._lra_cache.get(key)
            if hit is not None:
                return hit
        result = self._compute_lra(lane_id, pos_q * step, vclass, behind_q * step)
        if self.cache_lra:
            if len(self._lra_cache) >= self.max_cache_entries:
                self._lra_cache.clear()
            self._lra_cache[key] = result
        return result

    def _compute_lra(
        self, lane_id: str, lane_pos_m: float, vclass: str, behind_m: float
    ) -> LraPolygons:
        cfg = self.config
        polygons = []
        for seg_lane, s0, s1 in reachable_segments(
            self.graph, lane_id, lane_pos_m, vclass, cfg.d_m, behind_m
        ):
            lane = self.graph.lanes[seg_lane]
            if s0 <= 0.0 and s1 >= lane.length_m:
                poly = self.lane_strips[seg_lane]
            else:
                poly = segment_polygon(lane, s0, s1, self.inset_m)
            if len(poly) >= 3:
                polygons.append(poly)
        if not polygons:
            return np.zeros((0, 2)), ()
        ends = np.cumsum([len(p) for p in polygons]).tolist()
        return np.vstack(polygons), tuple(zip([0] + ends[:-1], ends, strict=True))

    def render(
        self,
        target_idx: np.ndarray,
        x_m: np.ndarray,
        y_m: np.ndarray,
        heading_rad: np.ndarray,
        speed_mps: np.ndarray,
        length_m: np.ndarray,
        width_m: np.ndarray,
        lane_ids: list[str],
        lane_pos_m: np.ndarray,
        vclass: list[str],
    ) -> np.ndarray:
        """Frames (K, 2, H, W) uint8 for targets `target_idx` (K,) among N vehicles of one step.

        Per-vehicle inputs are (N,): centre x/y (world m), math heading (rad), speed (m/s),
        length/width (m), SUMO lane id, lane position (m, the LRA's d is measured from it)
        and vClass. Each frame is in its target's ego frame at this step (module doc).
        """
        cfg = self.config
        targets = np.asarray(target_idx, dtype=np.int64).reshape(-1)
        x = np.asarray(x_m, dtype=np.float64)
        y = np.asarray(y_m, dtype=np.float64)
        heading = np.asarray(heading_rad, dtype=np.float64)
        out = np.zeros((len(targets), 2, cfg.height_px, cfg.width_px), dtype=np.uint8)
        if len(targets) == 0:
            return out
        affine = world_to_pixel_affine(np.stack([x, y], axis=1)[targets], heading[targets], cfg)
        self._draw_lra(out, affine, targets, lane_ids, lane_pos_m, vclass, length_m)
        self._draw_traffic(out, affine, targets, x, y, heading, speed_mps, length_m, width_m)
        return out

    def _draw_lra(self, out, affine, targets, lane_ids, lane_pos_m, vclass, length_m) -> None:
        """Channel 0 of every frame; all targets' vertices mapped to pixels in one pass."""
        lra = [
            self.lra_polygons(lane_ids[t], lane_pos_m[t], vclass[t], length_m[t])
            for t in targets.tolist()
        ]
        counts = [len(verts) for verts, _ in lra]
        if not sum(counts):
            return
        rep = np.repeat(np.arange(len(lra)), counts)
        fixed = _to_fixed(_apply(affine[rep], np.concatenate([verts for verts, _ in lra])))
        base = 0
        for k, ((_, bounds), count) in enumerate(zip(lra, counts, strict=True)):
            image = out[k, 0]
            for start, end in bounds:
                cv2.fillPoly(
                    image, [fixed[base + start : base + end]], LRA_VALUE, self._line, _SHIFT
                )
            base += count

    def _draw_traffic(self, out, affine, targets, x, y, heading, speed_mps, length_m, width_m):
        """Channel 1: other vehicles' boxes, culled, drawn in increasing value (max wins)."""
        cfg = self.config
        length = np.asarray(length_m, dtype=np.float64)
        width = np.asarray(width_m, dtype=np.float64)
        values = traffic_value(speed_mps, length, width, cfg.size_mode)
        order = np.argsort(values, kind="stable")  # ascending: later (larger) boxes win
        inset2 = 2.0 * self.inset_m
        corners = box_corners(  # (N, 4, 2), sorted by value
            x, y, heading, np.maximum(length - inset2, 1e-3), np.maximum(width - inset2, 1e-3)
        )[order]
        centres = np.stack([x, y], axis=1)[order]
        margin_px = 0.5 * np.hypot(length, width)[order] / cfg.metres_per_px + 1.0
        # Cull on (K, N) centre pixels: keep boxes that may touch the image, never the target.
        centre_px = centres @ affine[:, :, :2].transpose(0, 2, 1) + affine[:, None, :, 2]
        u, v = centre_px[..., 0], centre_px[..., 1]
        visible = (u > -margin_px) & (u < cfg.width_px + margin_px)
        visible &= (v > -margin_px) & (v < cfg.height_px + margin_px)
        rank = np.empty_like(order)
        rank[order] = np.arange(len(order))
        visible[np.arange(len(targets)), rank[targets]] = False
        frame_idx, veh_idx = np.nonzero(visible)  # frame-major, value-ascending within a frame
        if not len(frame_idx):
            return
        boxes = _to_fixed(_apply(affine[frame_idx][:, None], corners[veh_idx]))  # (P, 4, 2)
        box_values = values[order][veh_idx].tolist()
        images = out[:, 1]
        for box, k, value in zip(boxes, frame_idx.tolist(), box_values, strict=True):
            cv2.fillConvexPoly(images[k], box, value, self._line, _SHIFT)


def _apply(affine: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Affine maps (..., 2, 3) applied to points (..., 2), broadcasting leading axes."""
    px = affine[..., 0, 0] * points[..., 0] + affine[..., 0, 1] * points[..., 1]
    py = affine[..., 1, 0] * points[..., 0] + affine[..., 1, 1] * points[..., 1]
    return np.stack([px + affine[..., 0, 2], py + affine[..., 1, 2]], axis=-1)
