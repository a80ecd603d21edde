"""Animations of the report's scenario renders: the scene step by step, written as a GIF.

    frames = animation_frames(sample, scenes=scenes, title="turning: SAPI")
    save_gif("render_turning.gif", frames)

One frame per 0.4 s record of the sample, in the sample's frame (the target's frame at the
last history step; the view reaches back to the oldest history point), played in real time: 12 frames of history (the other vehicles where
they were, the target's trail growing, no prediction yet), then 15 frames of future (the
prediction, its modes with their probabilities and the constant-velocity line from the
last history step on, the truth revealed step by step). Without the run's tracks the
background is the sample's own rasters of that history step (the last one after it).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from sapi_sumo.horizon import STEP_S
from sapi_sumo.io import atomic_write
from sapi_sumo.scene.frames import world_to_ego
from sapi_sumo.scene.render_sample import Scene, ViewConfig, render_scenario

FRAME_MS = round(1000 * STEP_S)
"""Display time of one frame: real time."""

BEHIND_MARGIN_M = 8.0
"""The view reaches this far behind the oldest history point (the still render's 20 m at least)."""


def _heading_along(points: np.ndarray, index: int, fallback: float) -> float:
    """Direction of motion (math angle, sample frame) at `index` of (T, 2) points."""
    for a, b in ((index - 1, index), (index, index + 1)):
        if 0 <= a and b < len(points):
            step = points[b] - points[a]
            if np.hypot(*step) > 0.05:
                return math.atan2(step[1], step[0])
    return fallback


def _pose(
    scene: Scene | None, target_id: str, sample: Mapping[str, Any], xy: np.ndarray, fallback: float
) -> tuple[float, float, float]:
    """The target's (x, y, heading) in the sample frame: from the scene when it holds the
    target (its recorded heading), else from its trajectory point and direction of motion."""
    if scene is not None:
        ids = scene.vehicles["vehicle_id"]
        hit = np.flatnonzero(ids == target_id)
        if len(hit):
            i = int(hit[0])
            v = scene.vehicles
            world = np.array([[float(v["x_m"][i]), float(v["y_m"][i])]])
            x, y = world_to_ego(world, sample["origin_xy_m"], sample["heading_rad"])[0]
            heading = float(v["heading_rad"][i]) - sample["heading_rad"] + math.pi / 2
            return float(x), float(y), heading
    return float(xy[0]), float(xy[1]), fallback


def animation_frames(
    sample: Mapping[str, Any],
    *,
    title: str,
    target_id: str = "",
    scenes: Sequence[Scene] | None = None,
    raster: np.ndarray | None = None,
    raster_metres_per_px: float = 1.2,
) -> list[np.ndarray]:
    """BGR frames (m + n of them) of one sample, as described in the module docstring.

    Args:
        sample: origin_xy_m, heading_rad (the sample frame in the world), history_xy_m
            (m, 2), future_xy_m (n, 2), pred_xy_m (n, 2), cv_xy_m (n, 2) or None, and
            optionally modes_xy_m (K, n, 2) and mode_probs (K,): as for `render_scenario`.
        scenes: m + n scenes, one per frame's time (history steps, then future steps), or None.
        raster: (m, 2, H, W) uint8 of the sample, drawn when scenes is None.
    """
    history = np.asarray(sample["history_xy_m"], dtype=np.float64)
    future = np.asarray(sample["future_xy_m"], dtype=np.float64)
    m, n = len(history), len(future)
    if scenes is not None and len(scenes) != m + n:
        raise ValueError(f"need {m + n} scenes (one per frame), got {len(scenes)}")
    track = np.vstack([history, future])  # (m + n, 2), the target's true positions
    base = ViewConfig()
    view = ViewConfig(behind_m=max(base.behind_m, BEHIND_MARGIN_M - float(track[:, 1].min())))
    frames, heading = [], math.pi / 2
    for j in range(m + n):
        scene = scenes[j] if scenes is not None else None
        heading = _heading_along(track, j, heading)
        pose = _pose(scene, target_id, sample, track[j], heading)
        ahead = j >= m  # after the last history step: the prediction has been made
        offset_s = (j - (m - 1)) * STEP_S
        frames.append(
            render_scenario(
                origin_xy_m=sample["origin_xy_m"],
                heading_rad=sample["heading_rad"],
                history_xy_m=history[: min(j, m - 1) + 1],
                future_xy_m=future[: j - m + 1] if ahead else future[:0],
                pred_xy_m=sample["pred_xy_m"] if ahead else None,
                cv_xy_m=sample.get("cv_xy_m") if ahead else None,
                title=title,
                subtitle=f"t = {offset_s:+.1f} s  (the prediction is made at t = 0.0 s, "
                f"from the {m} steps up to it)",
                target_id=target_id,
                scene=scene,
                raster=None if raster is None or scene is not None else raster[: min(j, m - 1) + 1],
                raster_metres_per_px=raster_metres_per_px,
                modes_xy_m=sample.get("modes_xy_m"),
                mode_probs=sample.get("mode_probs"),
                target_pose=pose,
                view=view,
            )
        )
    return frames


def save_gif(path: str | Path, frames: Sequence[np.ndarray], frame_ms: int = FRAME_MS) -> Path:
    """Write BGR frames as a looping GIF (Pillow), atomically; the last frame is held 2 s."""
    from PIL import Image

    if not frames:
        raise ValueError("no frames to write")
    # a palette per frame by fast octree, no dithering: flat colours stay flat, 4x faster
    # than Pillow's default median cut
    images = [
        Image.fromarray(cv2.cvtColor(f, cv2.COLOR_BGR2RGB)).quantize(
            255, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE
        )
        for f in frames
    ]
    durations = [frame_ms] * (len(images) - 1) + [2000]

    def write(tmp: Path) -> None:
        images[0].save(
            tmp, format="GIF", save_all=True, append_images=images[1:], duration=durations, loop=0
        )

    return atomic_write(path, write)


__all__ = ["FRAME_MS", "animation_frames", "save_gif"]
