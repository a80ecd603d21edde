"""`sapi-sumo dataset`, `dataset-stats` and `render-frame`."""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq

from sapi_sumo.config import ConfigError, load_profile, replace
from sapi_sumo.io import FolderKind, check_new_file, claim_folder, is_owned
from sapi_sumo.parallel import check_workers

log = logging.getLogger(__name__)


def main(args: argparse.Namespace) -> int:
    from sapi_sumo.data.builder import build_dataset, dataset_config

    profile = load_profile(args.profile, args.overrides)
    config = dataset_config(profile)
    if args.density:
        config = replace(config, densities=tuple(args.density))
    if args.net:
        config = replace(config, net=str(args.net))
    data = args.data or Path("data") / Path(args.profile).stem
    if args.workers is not None:
        check_workers(args.workers)
    manifest = build_dataset(
        config, data, overwrite=args.overwrite, workers=args.workers, profile=str(args.profile)
    )
    print_counts(manifest)
    print(f"dataset: {data}")
    return 0


def print_counts(manifest: dict) -> None:
    counts = manifest["counts"]
    print(f"{manifest['name']}: {counts['total']} samples, raster {manifest['raster_shape']}")
    for key in ("split", "junction_kind", "control", "density", "movement"):
        print(f"  {key:<14} " + ", ".join(f"{k} {v}" for k, v in counts[key].items()))
    print(f"  {'lane change':<14} {counts['lane_change_future']}   stops {counts['stops_future']}")


def stats(args: argparse.Namespace) -> int:
    from sapi_sumo.data.builder import DATASET_FOLDER
    from sapi_sumo.data.reader import open_dataset
    from sapi_sumo.plots import image_grid, save_png

    info = open_dataset(args.data)
    if args.samples < 1:
        raise ConfigError(f"--samples: {args.samples} must be >= 1")
    out = args.out or info.root / "examples.png"
    if out.suffix.lower() != ".png":
        raise ConfigError(f"{out}: --out must be a .png path")
    check_new_file(out, overwrite=args.overwrite or args.out is None, owned_parent=DATASET_FOLDER)
    print_counts(info.manifest)
    shards = [s for s in info.manifest["shards"] if s["rows"] > 0]
    if not shards:
        raise ConfigError(f"{args.data}: the dataset has no samples")
    rng = np.random.default_rng(0)
    images, labels = [], []
    for shard in rng.choice(len(shards), size=min(args.samples, len(shards)), replace=False):
        path = info.root / shards[shard]["path"]
        table = pq.read_table(path)
        row = int(rng.integers(table.num_rows))
        sample = table.slice(row, 1).to_pylist()[0]
        h, w = info.raster_shape[2:]
        raster = np.frombuffer(sample["raster"], np.uint8).reshape(12, 2, h, w)
        for step in (0, 6, 11):
            images += [raster[step, 0], raster[step, 1]]
            labels += [f"LRA t{step - 11}", f"traffic t{step - 11}"]
        images.append(
            trajectory_panel(
                raster[11],
                np.reshape(sample["history_xy_m"], (12, 2)),
                np.reshape(sample["future_xy_m"], (15, 2)),
                info.metres_per_px,
            )
        )
        labels.append(f"{sample['movement']} {sample['vclass']} {sample['speed_mps']:.0f} m/s")
    grid = image_grid(
        images, 7, labels, cell_size=(3 * info.raster_shape[2], 3 * info.raster_shape[3])
    )
    if is_owned(out.parent, DATASET_FOLDER):
        with claim_folder(out.parent, DATASET_FOLDER):  # no build may be writing it meanwhile
            save_png(out, grid)
    else:
        save_png(out, grid)
    print(f"examples: {out}")
    return 0


def trajectory_panel(
    frame: np.ndarray, history: np.ndarray, future: np.ndarray, metres_per_px: float, scale: int = 3
) -> np.ndarray:
    """Last history frame (LRA grey, traffic red) with history (blue) and future (green)."""
    _, h, w = frame.shape
    img = np.zeros((h, w, 3), np.uint8)
    img[..., 0] = img[..., 1] = img[..., 2] = frame[0] // 3
    img[..., 2] = np.maximum(img[..., 2], frame[1])
    img = cv2.resize(img, (w * scale, h * scale), interpolation=cv2.INTER_NEAREST)

    def px(xy):
        u = (w / 2 + xy[:, 0] / metres_per_px) * scale
        v = (h - xy[:, 1] / metres_per_px) * scale
        return np.round(np.stack([u, v], 1)).astype(np.int32)

    cv2.polylines(img, [px(history)], False, (255, 160, 60), 2, cv2.LINE_AA)
    cv2.polylines(
        img, [px(np.vstack([history[-1:], future]))], False, (80, 220, 80), 2, cv2.LINE_AA
    )
    return img


def render_frame(args: argparse.Namespace) -> int:
    from sapi_sumo.scene.render_frame import render_frame_png

    run_json = args.tracks / "run.json"
    if not run_json.is_file():
        raise ConfigError(f"{args.tracks}: not a run folder (no run.json)")
    meta = json.loads(run_json.read_text())
    table = pq.read_table(args.tracks / "tracks.parquet")
    time_s = table["time_s"].to_numpy()
    times = np.unique(time_s)
    t = (
        times[len(times) // 2]
        if args.time_s is None
        else times[np.argmin(np.abs(times - args.time_s))]
    )
    step = table.filter(np.isclose(time_s, t)).to_pydict()
    ids = step["vehicle_id"]
    if args.vehicle:
        targets = args.vehicle
    else:  # a vehicle near the junction, preferring one that turns
        xy = np.stack([step["x_m"], step["y_m"]], 1)
        near = np.argsort(np.linalg.norm(xy, axis=1))
        turning = [i for i in near if "_left" in ids[i] or "_right" in ids[i]]
        targets = [ids[(turning or list(near))[0]]]
    vehicles = {
        "vehicle_ids": ids,
        "x_m": np.asarray(step["x_m"]),
        "y_m": np.asarray(step["y_m"]),
        "heading_rad": np.asarray(step["heading_rad"]),
        "speed_mps": np.asarray(step["speed_mps"]),
        "length_m": np.asarray(step["length_m"]),
        "width_m": np.asarray(step["width_m"]),
        "lane_ids": step["lane_id"],
        "lane_pos_m": np.asarray(step["lane_pos_m"]),
        "vclass": step["vclass"],
    }
    net_path = Path(meta["network_file"])
    outs = [args.out / f"{meta['run_id']}-{target}-{t:.1f}s.png" for target in targets]
    with claim_folder(args.out, FRAMES_FOLDER):
        for out in outs:
            check_new_file(out, overwrite=args.overwrite, owned_parent=FRAMES_FOLDER)
        for target, out in zip(targets, outs, strict=True):
            render_frame_png(net_path, vehicles, target, out)
            print(f"frame: {out}")
    return 0


# `render-frame --out`: a folder of frame PNGs written by this tool
FRAMES_FOLDER = FolderKind("frames", ("*.png",))


def verify(args: argparse.Namespace) -> int:
    """Every shard of the manifest: present, of the recorded size and sha256."""
    from sapi_sumo.data.reader import open_dataset

    info = open_dataset(args.data, verify_hashes=True)
    shards = [s for split in info.shards.values() for s in split]
    size = sum(s.path.stat().st_size for s in shards)
    print(f"{info.root}: {len(shards)} shards, {size:,} bytes: sizes and sha256 match the manifest")
    return 0
