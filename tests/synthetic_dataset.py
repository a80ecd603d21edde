"""A small schema-valid dataset folder made from simple kinematics, for reader/trainer tests.

Each sample: the target drives straight at speed v through the 12 history steps, then turns
at a constant yaw rate r (right positive) for the 15 future steps. The LRA channel draws the
path the target will take (so the raster tells the model the turn the history cannot), the
traffic channel holds a few random boxes. Frames follow schema.py: +y forward, +x right.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from sapi_sumo.data.schema import (
    FUTURE_STEPS,
    HISTORY_STEPS,
    STEP_S,
    RasterShape,
    sample_schema,
)

DEFAULT_SPLITS = {"train": (3, 96), "val": (1, 64), "test": (1, 32)}  # split -> (runs, rows/run)


def _samples(rng: np.random.Generator, rows: int, hw: tuple[int, int], metres_per_px: float):
    h, w = hw
    speed_mps = rng.uniform(4.0, 12.0, rows)
    yaw_rate = rng.choice([-0.25, 0.0, 0.25], rows) + rng.normal(0.0, 0.02, rows)  # rad/s, right +
    t_hist = (np.arange(HISTORY_STEPS) - (HISTORY_STEPS - 1)) * STEP_S  # (12,) -4.4 .. 0
    t_fut = np.arange(1, FUTURE_STEPS + 1) * STEP_S  # (15,) 0.4 .. 6.0
    history = np.stack([np.zeros((rows, HISTORY_STEPS)), speed_mps[:, None] * t_hist], -1)
    angle = yaw_rate[:, None] * t_fut  # heading turned away from +y, rad
    safe = np.where(np.abs(yaw_rate) < 1e-6, 1e-6, yaw_rate)[:, None]
    future_x = speed_mps[:, None] / safe * (1 - np.cos(angle))
    future_y = speed_mps[:, None] / safe * np.sin(angle)
    future = np.stack([future_x, future_y], -1)

    raster = np.zeros((rows, HISTORY_STEPS, 2, h, w), np.uint8)
    path_t = np.linspace(0.0, 8.0, 80)
    for i in range(rows):
        a = yaw_rate[i] * path_t
        r = yaw_rate[i] if abs(yaw_rate[i]) > 1e-6 else 1e-6
        px = speed_mps[i] / r * (1 - np.cos(a))  # (80,) the future path in the sample frame
        py = speed_mps[i] / r * np.sin(a)
        for k in range(HISTORY_STEPS):
            y_ego = py - history[i, k, 1]  # in the frame at history step k (straight driving)
            rows_px = np.round(h - 1 - y_ego / metres_per_px).astype(int)
            cols_px = np.round(w / 2 + px / metres_per_px).astype(int)
            keep = (rows_px >= 0) & (rows_px < h) & (cols_px >= 0) & (cols_px < w)
            for dc in (-1, 0, 1):
                raster[i, k, 0, rows_px[keep], np.clip(cols_px[keep] + dc, 0, w - 1)] = 255
        for _ in range(2):  # traffic boxes, static in the world (shift with the target)
            r0, c0 = rng.integers(0, h - 3), rng.integers(0, w - 2)
            raster[i, :, 1, r0 : r0 + 3, c0 : c0 + 2] = 120
    return history.astype(np.float32), future.astype(np.float32), raster, speed_mps


def write_synthetic_dataset(
    root: str | Path,
    *,
    splits: dict[str, tuple[int, int]] | None = None,
    raster_hw: tuple[int, int] = (32, 16),
    metres_per_px: float = 2.0,
    rows_per_group: int = 32,
    seed: int = 0,
    name: str = "synthetic",
) -> Path:
    """Write `root/manifest.json` and `root/<split>/<run_id>.parquet`; return root."""
    root = Path(root)
    splits = splits or DEFAULT_SPLITS
    shape = RasterShape(*raster_hw)
    schema = sample_schema(shape, metres_per_px, d_m=100.0)
    rng = np.random.default_rng(seed)
    shards, counts = [], {}
    for split, (runs, rows) in splits.items():
        counts[split] = 0
        for k in range(runs):
            run_id = f"synthetic-{split}-r{k}"
            history, future, raster, speed = _samples(rng, rows, raster_hw, metres_per_px)
            columns = {
                "sample_id": [f"{run_id}/veh{i}/{100 + i}" for i in range(rows)],
                "split": [split] * rows,
                "run_id": [run_id] * rows,
                "scenario": ["synthetic"] * rows,
                "network": ["none"] * rows,
                "junction_kind": ["four_leg"] * rows,
                "control": ["priority"] * rows,
                "density": ["medium"] * rows,
                "seed": np.full(rows, seed + k, np.int64),
                "vehicle_id": [f"veh{i}" for i in range(rows)],
                "vclass": ["passenger"] * rows,
                "time_s": np.arange(rows, dtype=np.float64),
                "speed_mps": speed.astype(np.float32),
                "distance_to_junction_m": np.full(rows, 10.0, np.float32),
                "movement": ["straight"] * rows,
                "lane_change_future": np.zeros(rows, bool),
                "stops_future": np.zeros(rows, bool),
                "origin_x_m": np.zeros(rows),
                "origin_y_m": np.zeros(rows),
                "origin_heading_rad": np.zeros(rows),
            }
            arrays = [pa.array(columns[f.name], type=f.type) for f in schema if f.name in columns]
            arrays.append(pa.FixedSizeListArray.from_arrays(pa.array(history.reshape(-1)), 24))
            arrays.append(pa.FixedSizeListArray.from_arrays(pa.array(future.reshape(-1)), 30))
            arrays.append(
                pa.FixedSizeBinaryArray.from_buffers(
                    pa.binary(shape.nbytes), rows, [None, pa.py_buffer(raster.tobytes())]
                )
            )
            table = pa.Table.from_arrays(arrays, schema=schema)
            rel = f"{split}/{run_id}.parquet"
            (root / split).mkdir(parents=True, exist_ok=True)
            pq.write_table(table, root / rel, row_group_size=rows_per_group, compression="zstd")
            digest = hashlib.sha256((root / rel).read_bytes()).hexdigest()
            shards.append(
                {"path": rel, "split": split, "run_id": run_id, "rows": rows, "sha256": digest}
            )
            counts[split] += rows
    manifest = {
        "schema_version": 1,
        "name": name,
        "raster_shape": list(shape.shape),
        "metres_per_px": metres_per_px,
        "config": {"generator": "tests/synthetic_dataset.py", "seed": seed},
        "shards": shards,
        "counts": {"split": counts},
    }
    (root / "manifest.json").write_text(json.dumps(manifest, indent=2, sort_keys=True))
    return root


def read_back_expected(root: str | Path, split: str) -> dict[str, np.ndarray]:
    """What was written, read with plain pyarrow row lists (the slow, obvious way)."""
    manifest = json.loads((Path(root) / "manifest.json").read_text())
    shape = manifest["raster_shape"]
    history, future, raster = [], [], []
    for shard in manifest["shards"]:
        if shard["split"] != split:
            continue
        table = pq.read_table(Path(root) / shard["path"]).to_pylist()
        for row in table:
            history.append(np.array(row["history_xy_m"], np.float32).reshape(HISTORY_STEPS, 2))
            future.append(np.array(row["future_xy_m"], np.float32).reshape(FUTURE_STEPS, 2))
            raster.append(np.frombuffer(row["raster"], np.uint8).reshape(shape))
    return {"history": np.stack(history), "future": np.stack(future), "raster": np.stack(raster)}
