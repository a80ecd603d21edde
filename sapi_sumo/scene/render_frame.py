"""One explanatory PNG of a target's environment representation (like the paper's figure).

Panels, left to right: the scene in a north-up world view around the target (lanes grey, the
target's LRA green, other vehicles white boxes, the target red, the raster's field of view
yellow), the LRA channel, the traffic channel, and the stacked image (LRA in green, traffic
in red).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from sapi_sumo.scene.frames import ego_to_world, to_canvas_px
from sapi_sumo.scene.maps import read_map
from sapi_sumo.scene.raster import RasterConfig, Rasteriser, box_corners
from sapi_sumo.viz.grid import save_png

ARRAY_KEYS = ("x_m", "y_m", "heading_rad", "speed_mps", "length_m", "width_m", "lane_pos_m")
LIST_KEYS = ("lane_ids", "vclass")
ID_KEYS = ("vehicle_ids", "ids")
_HEADER_PX = 22
_GREY = (110, 110, 110)  # BGR colours
_GREEN = (60, 200, 60)
_WHITE = (235, 235, 235)
_RED = (40, 40, 230)
_YELLOW = (0, 220, 230)


def render_frame_png(
    net_path: str | Path,
    vehicles_at_step: Mapping[str, Sequence],
    target_id: str,
    out_path: str | Path,
    config: RasterConfig | None = None,
    scale: int = 4,
    world_half_extent_m: float = 90.0,
) -> Path:
    """Write one PNG explaining the target's raster at one simulation step; return its path.

    vehicles_at_step: per-vehicle sequences of one step, keys `vehicle_ids` (or `ids`),
    x_m, y_m (centre, world m), heading_rad (math), speed_mps, length_m, width_m,
    lane_ids, lane_pos_m, vclass (as `Rasteriser.render`). Raises ValueError for missing keys
    or a target id that is not among the vehicles.
    """
    cfg = config or RasterConfig()
    ids_key = next((k for k in ID_KEYS if k in vehicles_at_step), None)
    missing = [k for k in ARRAY_KEYS + LIST_KEYS if k not in vehicles_at_step]
    if ids_key is None or missing:
        raise ValueError(f"vehicles_at_step lacks keys: {', '.join(missing or ['vehicle_ids'])}")
    ids = [str(v) for v in vehicles_at_step[ids_key]]
    if target_id not in ids:
        raise ValueError(f"unknown target id {target_id!r}: not among the {len(ids)} vehicles")
    target = ids.index(target_id)
    arrays = {k: np.asarray(vehicles_at_step[k], dtype=np.float64) for k in ARRAY_KEYS}
    lists = {k: [str(v) for v in vehicles_at_step[k]] for k in LIST_KEYS}

    graph = read_map(net_path)
    rasteriser = Rasteriser(graph, cfg)
    display = Rasteriser(graph, replace(cfg, anti_alias=True))  # exact (uninset) strips
    frame = rasteriser.render(
        np.array([target]),
        arrays["x_m"],
        arrays["y_m"],
        arrays["heading_rad"],
        arrays["speed_mps"],
        arrays["length_m"],
        arrays["width_m"],
        lists["lane_ids"],
        arrays["lane_pos_m"],
        lists["vclass"],
    )[0]
    panel_h, panel_w = cfg.height_px * scale, cfg.width_px * scale
    lra = cv2.resize(frame[0], (panel_w, panel_h), interpolation=cv2.INTER_NEAREST)
    traffic = cv2.resize(frame[1], (panel_w, panel_h), interpolation=cv2.INTER_NEAREST)
    stacked = np.zeros((panel_h, panel_w, 3), np.uint8)
    stacked[..., 1], stacked[..., 2] = lra, traffic
    panels = [
        (_world_view(display, arrays, lists, target, panel_h, world_half_extent_m), "world"),
        (cv2.cvtColor(lra, cv2.COLOR_GRAY2BGR), "X1 LRA"),
        (cv2.cvtColor(traffic, cv2.COLOR_GRAY2BGR), "X2 traffic"),
        (stacked, "E = stack"),
    ]
    image = np.hstack([_with_header(p, label) for p, label in panels])
    return save_png(Path(out_path), image)  # atomic; a full disk names the file


def _with_header(panel: np.ndarray, label: str) -> np.ndarray:
    """Panel with a dark label band on top and a thin separating border on the right."""
    header = np.full((_HEADER_PX, panel.shape[1], 3), 30, np.uint8)
    cv2.putText(header, label, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, _WHITE, 1, cv2.LINE_AA)
    body = np.vstack([header, panel])
    body[:, -2:] = 80
    return body


def _world_view(
    rasteriser: Rasteriser,
    arrays: dict[str, np.ndarray],
    lists: dict[str, list[str]],
    target: int,
    size_px: int,
    half_extent_m: float,
) -> np.ndarray:
    """North-up BGR view (size_px, size_px, 3) of +-half_extent_m around the target."""
    res = 2.0 * half_extent_m / size_px
    centre = np.array([arrays["x_m"][target], arrays["y_m"][target]])

    def to_px(points_xy_m: np.ndarray) -> np.ndarray:  # north-up, the target in the middle
        uv = to_canvas_px(points_xy_m - centre, res, (size_px / 2.0, size_px / 2.0))
        return np.rint(uv * 16).astype(np.int32)

    view = np.zeros((size_px, size_px, 3), np.uint8)
    for lane in rasteriser.graph.lanes.values():
        strip = rasteriser.lane_strips[lane.lane_id]
        if len(strip) >= 3 and np.abs(strip - centre).min(axis=0).max() < 2 * half_extent_m:
            cv2.fillPoly(view, [to_px(strip)], _GREY, cv2.LINE_AA, 4)
    verts, bounds = rasteriser.lra_polygons(
        lists["lane_ids"][target],
        arrays["lane_pos_m"][target],
        lists["vclass"][target],
        arrays["length_m"][target],
    )
    for start, end in bounds:
        cv2.fillPoly(view, [to_px(verts[start:end])], _GREEN, cv2.LINE_AA, 4)
    corners = box_corners(
        arrays["x_m"], arrays["y_m"], arrays["heading_rad"], arrays["length_m"], arrays["width_m"]
    )
    for i, box in enumerate(corners):
        colour = _RED if i == target else _WHITE
        cv2.fillConvexPoly(view, to_px(box), colour, cv2.LINE_AA, 4)
    cfg = rasteriser.config
    half_w, ahead = cfg.width_px * cfg.metres_per_px / 2, cfg.height_px * cfg.metres_per_px
    fov_ego = np.array([[-half_w, 0.0], [-half_w, ahead], [half_w, ahead], [half_w, 0.0]])
    fov = ego_to_world(fov_ego, centre, float(arrays["heading_rad"][target]))
    cv2.polylines(view, [to_px(fov)], True, _YELLOW, 1, cv2.LINE_AA, 4)
    return view
