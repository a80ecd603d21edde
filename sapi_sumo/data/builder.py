"""`make dataset`: simulations -> windows -> rasters -> Parquet shards + manifest.json.

One task per simulation run, run in worker processes (libsumo: one simulation per process).
A task simulates (or reuses) `DATA/tracks/<run_id>/`, cuts windows, rasterises every
(vehicle, step) its windows need exactly once, and writes `DATA/<split>/<run_id>.parquet`
under a temporary name renamed when complete. The manifest is written last, from the shards
on disk, so a killed build restarted with the same config skips finished shards and ends with
the manifest an uninterrupted build writes. `DATA/config.json` pins the config: another config
into the same folder is refused unless `overwrite` is given.

Splits are by simulation run: within every (scenario, density) the runs are shuffled with the
dataset seed and cut 60/20/20 (by default), so no vehicle of one run reaches two splits.
"""

from __future__ import annotations

import json
import logging
import math
import random
import subprocess
import time
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

import sapi_sumo
from sapi_sumo.config import (
    ConfigError,
    Interrupted,
    Scenario,
    Terminated,
    dataclass_from_table,
    load_scenario,
    replace,
    require,
    to_dict,
)
from sapi_sumo.config import scenario_names as shipped_scenarios
from sapi_sumo.data.schema import (
    HISTORY_STEPS,
    SCHEMA_VERSION,
    SPLITS,
    RasterShape,
    sample_schema,
)
from sapi_sumo.data.windows import find_windows
from sapi_sumo.io import (
    FolderKind,
    atomic_write,
    atomic_write_json,
    claim_folder,
    read_json,
    sha256_of,
)
from sapi_sumo.parallel import check_workers, run_tasks
from sapi_sumo.sumo.networks import network_stem

log = logging.getLogger(__name__)

DICTIONARY_COLUMNS = (
    "split",
    "run_id",
    "scenario",
    "network",
    "junction_kind",
    "control",
    "density",
    "vclass",
    "movement",
)


def _is_legacy_dataset(path: Path) -> bool:
    """A dataset folder written before the ownership marker existed."""
    config, manifest = read_json(path / "config.json"), read_json(path / "manifest.json")
    return (isinstance(config, dict) and {"dataset", "profile"} <= set(config)) or (
        isinstance(manifest, dict) and {"schema_version", "shards", "counts"} <= set(manifest)
    )


def _dataset_members() -> tuple[str, ...]:
    from sapi_sumo.sumo.runner import RUN_FILES

    return (
        "config.json",
        "manifest.json",
        "examples.png",
        *(f"{split}/*.parquet" for split in SPLITS),
        *(f"tracks/*/{name}" for name in RUN_FILES),
    )


DATASET_FOLDER = FolderKind("dataset", _dataset_members(), _is_legacy_dataset)


@dataclass(frozen=True)
class DatasetConfig:
    """The `[dataset]` table of a profile."""

    scenarios: tuple[str, ...] = ("all",)
    densities: tuple[str, ...] = ("low", "medium", "high")
    runs_per_density: int = 5
    warmup_s: float = 120.0
    duration_s: float = 150.0
    stride_steps: int = 4
    max_distance_to_junction_m: float = 60.0
    split_fractions: tuple[float, ...] = (0.6, 0.2, 0.2)
    height_px: int = 96
    width_px: int = 48
    metres_per_px: float = 1.2
    d_m: float = 100.0
    rows_per_group: int = 256
    seed: int = 1
    workers: int = 0  # 0 = all cores
    net: str = ""  # any .net.xml instead of the shipped scenarios
    max_samples: Mapping[str, int] = field(default_factory=dict)  # per split; {} = all

    def __post_init__(self) -> None:
        for key in ("duration_s", "max_distance_to_junction_m", "metres_per_px", "d_m"):
            require(getattr(self, key) > 0, key, getattr(self, key), "must be > 0")
        require(self.warmup_s >= 0, "warmup_s", self.warmup_s, "must be >= 0")
        for key in ("stride_steps", "runs_per_density", "rows_per_group", "height_px", "width_px"):
            require(getattr(self, key) >= 1, key, getattr(self, key), "must be >= 1")
        require(self.workers >= 0, "workers", self.workers, "must be >= 0 (0 = all cores)")
        fractions = self.split_fractions
        require(
            len(fractions) == 3
            and all(isinstance(f, int | float) and math.isfinite(f) and f >= 0 for f in fractions)
            and abs(sum(fractions) - 1) <= 1e-6,
            "split_fractions",
            list(fractions),
            "must be 3 numbers >= 0 (train, val, test) summing to 1",
        )
        require(
            bool(self.scenarios) and all(isinstance(n, str) and n for n in self.scenarios),
            "scenarios",
            list(self.scenarios),
            'must list scenario names or TOML paths (or ["all"])',
        )
        require(bool(self.densities), "densities", list(self.densities), "must not be empty")
        require(
            isinstance(self.max_samples, Mapping),
            "max_samples",
            self.max_samples,
            "must be a table",
        )
        for split, limit in self.max_samples.items():
            require(split in SPLITS, f"max_samples.{split}", limit, f"names no split of {SPLITS}")
            require(
                isinstance(limit, int) and not isinstance(limit, bool) and limit >= 1,
                f"max_samples.{split}",
                limit,
                "must be a whole number >= 1",
            )

    @property
    def raster_shape(self) -> RasterShape:
        return RasterShape(self.height_px, self.width_px)


def dataset_config(profile: Mapping[str, Any]) -> DatasetConfig:
    table = dict(profile.get("dataset") or {})
    return dataclass_from_table(DatasetConfig, table, profile.get("_source", "profile"), "dataset")


@dataclass(frozen=True)
class Task:
    scenario: Scenario
    density: str
    run_index: int
    split: str
    root: Path
    config: DatasetConfig

    @property
    def spec(self):
        from sapi_sumo.sumo.runner import RunSpec

        spec = RunSpec(self.scenario, self.density, self.run_index, self.root)
        return replace(spec, out_dir=self.root / "tracks" / spec.run_id)

    @property
    def shard_path(self) -> Path:
        return self.root / self.split / f"{self.spec.run_id}.parquet"


def plan(config: DatasetConfig, root: Path) -> list[Task]:
    """Every run of the dataset with its split (deterministic in the config)."""
    if config.net:
        from sapi_sumo.commands.simulate import generic_scenario
        from sapi_sumo.sumo.networks import check_net_file

        check_net_file(Path(config.net))
        scenarios = [generic_scenario(Path(config.net))]
    else:
        names = shipped_scenarios() if list(config.scenarios) == ["all"] else list(config.scenarios)
        scenarios = [load_scenario(n) for n in names]
    tasks = []
    for s in scenarios:
        s = replace(
            s,
            warmup_s=config.warmup_s,
            duration_s=config.duration_s,
            runs_per_density=config.runs_per_density,
            seed=s.seed + config.seed - 1,
        )
        for density in config.densities:
            label, _factor = s.density_factor(density)
            order = list(range(config.runs_per_density))
            random.Random(f"{config.seed}/{s.name}/{label}").shuffle(order)
            for position, run_index in enumerate(order):
                tasks.append(
                    Task(
                        s, density, run_index, _split_of(position, len(order), config), root, config
                    )
                )
    for split, fraction in zip(SPLITS, config.split_fractions, strict=True):
        if fraction > 0 and not any(t.split == split for t in tasks):
            raise ConfigError(
                f"dataset.runs_per_density: {config.runs_per_density} run(s) per (scenario, "
                f"density) leave split {split!r} empty with split_fractions "
                f"{list(config.split_fractions)}; use more runs, or set its fraction to 0"
            )
    return sorted(tasks, key=lambda t: t.spec.run_id)


def split_counts(n_runs: int, fractions: tuple[float, ...]) -> list[int]:
    """Runs per split for `n_runs` runs: cumulative fractions rounded (5 runs at 60/20/20:
    3/1/1); a split with a positive fraction that would get no run takes one from the
    largest split while the runs allow it (3 runs: 1/1/1 instead of 2/0/1)."""
    cuts = [round(c) for c in np.cumsum(fractions) * n_runs]
    counts = [b - a for a, b in zip([0, *cuts[:-1]], cuts, strict=True)]
    counts[-1] += n_runs - sum(counts)
    for i, fraction in enumerate(fractions):
        if fraction > 0 and counts[i] == 0:
            donor = max(range(len(counts)), key=lambda j: counts[j])
            if counts[donor] > 1:
                counts[donor] -= 1
                counts[i] += 1
    return counts


def _split_of(position: int, n_runs: int, config: DatasetConfig) -> str:
    """Position in the shuffled runs of one (scenario, density) -> split."""
    ends = np.cumsum(split_counts(n_runs, config.split_fractions))
    for split, end in zip(SPLITS, ends, strict=True):
        if position < end:
            return split
    return SPLITS[-1]


# --------------------------------------------------------------------------------------------
# One task, in a worker process


def build_shard(task: Task) -> dict:
    """Simulate (or reuse) one run and write its shard; returns the shard's manifest entry."""
    from sapi_sumo.sumo.runner import run_simulation

    if task.shard_path.is_file():
        return shard_entry(task, task.shard_path)
    run_simulation(task.spec)
    table = _samples_table(task)
    _write_shard(task.shard_path, table, task.config.rows_per_group)
    return shard_entry(task, task.shard_path)


def _samples_table(task: Task) -> pa.Table:
    from sapi_sumo.scene.frames import world_to_ego_batch
    from sapi_sumo.scene.raster import RasterConfig, Rasteriser
    from sapi_sumo.sumo.netreader import read_lane_graph
    from sapi_sumo.sumo.networks import resolve_network

    cfg = task.config
    spec = task.spec
    run_dir = spec.out_dir
    tracks = pq.read_table(run_dir / "tracks.parquet")
    events = pq.read_table(run_dir / "events.parquet").to_pydict()
    meta = json.loads((run_dir / "run.json").read_text())
    net_path = resolve_network(task.scenario.network)
    graph = read_lane_graph(net_path)

    cols = {name: tracks[name].to_numpy(zero_copy_only=False) for name in tracks.schema.names}
    intersections = graph.intersections()
    junction_xy = np.array([[j.x_m, j.y_m] for j in intersections]).reshape(-1, 2)
    prefixes = tuple(f":{j.junction_id}_" for j in intersections)
    internal_direction = {
        c.via_lane: c.direction
        for c in graph.connections
        if c.via_lane and c.via_lane.startswith(prefixes)
    }
    internal_direction.update(
        {
            c.from_lane: c.direction
            for c in graph.connections
            if c.from_lane.startswith(prefixes) and c.from_lane not in internal_direction
        }
    )
    taint: dict[str, list[float]] = {}
    for t, v in zip(events["time_s"], events["vehicle_id"], strict=True):
        taint.setdefault(v, []).append(t)
    windows = find_windows(
        cols,
        junction_xy,
        internal_direction,
        {k: np.asarray(v) for k, v in taint.items()},
        stride_steps=cfg.stride_steps,
        max_distance_m=cfg.max_distance_to_junction_m,
    )
    k = len(windows.rows)
    raster_cfg = RasterConfig(
        height_px=cfg.height_px, width_px=cfg.width_px, metres_per_px=cfg.metres_per_px, d_m=cfg.d_m
    )
    shape = cfg.raster_shape
    schema = sample_schema(shape, cfg.metres_per_px, cfg.d_m)
    if k == 0:
        return schema.empty_table()

    # Rasterise every (vehicle, step) that some window's history needs, once, step by step.
    hist_rows = windows.rows[:, :HISTORY_STEPS]
    needed = np.unique(hist_rows)
    frame_of = np.full(len(cols["time_s"]), -1, dtype=np.int64)
    frame_of[needed] = np.arange(len(needed))
    frames = np.zeros((len(needed), 2, cfg.height_px, cfg.width_px), dtype=np.uint8)
    rasteriser = Rasteriser(graph, raster_cfg)
    time_s = cols["time_s"]
    step_order = np.argsort(time_s, kind="stable")
    bounds = np.flatnonzero(np.diff(time_s[step_order])) + 1
    lane_ids, vclass = cols["lane_id"].astype(str), cols["vclass"].astype(str)
    for rows in np.split(step_order, bounds):
        targets_global = rows[frame_of[rows] >= 0]
        if len(targets_global) == 0:
            continue
        local = np.searchsorted(rows, targets_global)  # rows ascend: the sort is stable
        out = rasteriser.render(
            local,
            cols["x_m"][rows],
            cols["y_m"][rows],
            cols["heading_rad"][rows],
            cols["speed_mps"][rows],
            cols["length_m"][rows],
            cols["width_m"][rows],
            list(lane_ids[rows]),
            cols["lane_pos_m"][rows],
            list(vclass[rows]),
        )
        frames[frame_of[targets_global]] = out
    raster = frames[frame_of[hist_rows]]  # (K, 12, 2, H, W)

    # Trajectories in the target's frame at the last history step.
    xy = np.stack([cols["x_m"], cols["y_m"]], axis=1)
    last = windows.rows[:, HISTORY_STEPS - 1]
    origin = xy[last]
    heading = cols["heading_rad"][last]
    ego = world_to_ego_batch(xy[windows.rows], origin, heading).astype(np.float32)  # (K, 27, 2)

    vid = cols["vehicle_id"].astype(str)[last]
    step_index = np.round(time_s[last] / 0.4).astype(np.int64)
    junction_kind, control = _network_labels(task, intersections)
    n = k
    data = {
        "sample_id": [f"{spec.run_id}/{v}/{s}" for v, s in zip(vid, step_index, strict=True)],
        "split": [task.split] * n,
        "run_id": [spec.run_id] * n,
        "scenario": [task.scenario.name] * n,
        "network": [network_stem(task.scenario.network)] * n,
        "junction_kind": [junction_kind] * n,
        "control": [control] * n,
        "density": [meta["density"]] * n,
        "seed": np.full(n, meta["seed"], dtype=np.int64),
        "vehicle_id": list(vid),
        "vclass": list(vclass[last]),
        "time_s": time_s[last],
        "speed_mps": cols["speed_mps"][last].astype(np.float32),
        "distance_to_junction_m": windows.distance_to_junction_m,
        "movement": list(windows.movement),
        "lane_change_future": windows.lane_change_future,
        "stops_future": windows.stops_future,
        "origin_x_m": origin[:, 0],
        "origin_y_m": origin[:, 1],
        "origin_heading_rad": heading,
        "history_xy_m": _fixed_list(ego[:, :HISTORY_STEPS]),
        "future_xy_m": _fixed_list(ego[:, HISTORY_STEPS:]),
        "raster": pa.FixedSizeBinaryArray.from_buffers(
            pa.binary(shape.nbytes), n, [None, pa.py_buffer(np.ascontiguousarray(raster).tobytes())]
        ),
    }
    # Rows in a fixed order: by time, then vehicle (deterministic, and good for compression).
    table = pa.table(
        {
            f.name: pa.array(data[f.name], type=f.type)
            if not isinstance(data[f.name], pa.Array)
            else data[f.name]
            for f in schema
        },
        schema=schema,
    )
    order = np.lexsort((np.asarray(data["vehicle_id"]), data["time_s"]))
    return table.take(pa.array(order))


def _fixed_list(values: np.ndarray) -> pa.FixedSizeListArray:
    flat = np.ascontiguousarray(values, dtype=np.float32).reshape(len(values), -1)
    return pa.FixedSizeListArray.from_arrays(pa.array(flat.reshape(-1)), flat.shape[1])


def _network_labels(task: Task, intersections) -> tuple[str, str]:
    from sapi_sumo.sumo.networks import network_info, network_names

    if task.scenario.network in network_names():
        info = network_info(task.scenario.network)
        return info.junction_kind, info.control
    legs = max((j.n_legs for j in intersections), default=0)
    kind = {3: "t", 4: "four_leg"}.get(legs, f"{legs}_leg")
    controls = {j.type for j in intersections}
    control = (
        "signalised"
        if "traffic_light" in controls
        else (sorted(controls)[0] if len(controls) == 1 else "mixed")
    )
    return kind, control


def _write_shard(path: Path, table: pa.Table, rows_per_group: int) -> None:
    atomic_write(
        path,
        lambda tmp: pq.write_table(
            table,
            tmp,
            compression="zstd",
            row_group_size=rows_per_group,
            use_dictionary=list(DICTIONARY_COLUMNS),
        ),
    )


def shard_entry(task: Task, path: Path) -> dict:
    try:
        meta = pq.read_metadata(path)
        labels = pq.read_table(
            path,
            columns=["movement", "lane_change_future", "stops_future", "junction_kind", "control"],
        )
    except Exception as exc:
        raise ConfigError(f"{path}: corrupt or truncated shard ({exc})") from None
    info = task.spec
    return {
        "path": str(path.relative_to(task.root)),
        "split": task.split,
        "run_id": info.run_id,
        "scenario": task.scenario.name,
        "density": info.density_label,
        "seed": info.seed,
        "rows": meta.num_rows,
        "bytes": path.stat().st_size,
        "sha256": sha256_of(path),
        "junction_kind": (labels["junction_kind"].to_pylist() or [""])[0],
        "control": (labels["control"].to_pylist() or [""])[0],
        "movement": dict(sorted(Counter(labels["movement"].to_pylist()).items())),
        "lane_change_future": int(sum(labels["lane_change_future"].to_pylist())),
        "stops_future": int(sum(labels["stops_future"].to_pylist())),
    }


# --------------------------------------------------------------------------------------------
# The whole dataset


def build_dataset(
    config: DatasetConfig,
    root: Path,
    *,
    name: str | None = None,
    overwrite: bool = False,
    workers: int | None = None,
    profile: str = "",
) -> dict:
    """Build (or finish) the dataset in `root`; returns the manifest.

    Everything is checked before anything is written: the config, every scenario and
    network, the split sizes and the folder (new, empty, or a dataset folder of this tool).
    `overwrite` replaces a dataset made with another config, deleting only the files this
    tool wrote there; it never touches a folder that holds anything else.
    """
    root = Path(root)
    resolved = {"dataset": to_dict(config), "profile": profile}
    tasks = plan(config, root)
    workers = check_workers(workers if workers is not None else (config.workers or None))
    from sapi_sumo.sumo.networks import resolve_network

    for network in sorted({t.scenario.network for t in tasks}):
        resolve_network(network)  # a broken network fails here, before the folder is touched
    t0 = time.perf_counter()
    with claim_folder(root, DATASET_FOLDER, scratch=("config.json",)) as claim:
        resolved = _pin_config(claim, resolved, overwrite)
        done = [t for t in tasks if t.shard_path.is_file()]
        todo = [t for t in tasks if not t.shard_path.is_file()]
        entries = [shard_entry(t, t.shard_path) for t in done]
        bar = tqdm(total=len(tasks), initial=len(done), desc="dataset", unit="run")
        try:
            for _index, entry in run_tasks(build_shard, todo, workers):
                entries.append(entry)
                bar.update(1)
                bar.set_postfix_str(f"{entry['run_id']}: {entry['rows']} samples")
        except KeyboardInterrupt as exc:
            claim.remove_temp_files()  # the workers are gone; their half-written files too
            stop = Terminated if isinstance(exc, Terminated) else Interrupted
            raise stop(
                f"{root}: {len(entries)} of {len(tasks)} shards finished and kept; "
                "run the same command again to finish"
            ) from exc
        finally:
            bar.close()
        if config.max_samples:
            entries = _trim(entries, config, root, tasks)
        manifest = _manifest(root, name or root.name, config, resolved, entries)
        atomic_write_json(root / "manifest.json", manifest)
    log.info(
        "dataset %s: %s samples in %.0f s",
        root,
        manifest["counts"]["split"],
        time.perf_counter() - t0,
    )
    return manifest


def _pin_config(claim, resolved: dict, overwrite: bool) -> dict:
    """`config.json` pins the config of a dataset folder; returns the config in force.

    The same `[dataset]` settings (from whichever profile file) continue the build. Another
    config into a folder that holds results (shards or tracks) is refused unless
    `overwrite`, which first deletes what this tool wrote there. A folder without results
    (a start killed before its first shard) simply takes the new config.
    """
    root, path = claim.path, claim.path / "config.json"
    previous = read_json(path)
    wanted = json.loads(json.dumps(resolved))
    if isinstance(previous, dict) and previous.get("dataset") == wanted["dataset"]:
        return previous
    has_results = any(root.glob("*/*.parquet")) or any((root / "tracks").glob("*/run.json"))
    if has_results or (root / "manifest.json").exists():
        if not overwrite:
            raise ConfigError(
                f"{path}: {root} holds a dataset made with another config; use another "
                "--data folder, or --overwrite to replace it"
            )
        claim.clear()
    atomic_write_json(path, resolved)
    return wanted


def _trim(entries: list[dict], config: DatasetConfig, root: Path, tasks: list[Task]) -> list[dict]:
    """Cut splits down to `max_samples` (deterministic: evenly spaced rows of every shard).

    Each shard keeps a share proportional to the rows it was generated with (recorded in its
    metadata as `rows_generated`), so re-running a trim, or a killed one, gives the same result.
    """
    by_task = {str(t.shard_path.relative_to(root)): t for t in tasks}
    out = []
    for split in SPLITS:
        group = sorted((e for e in entries if e["split"] == split), key=lambda e: e["run_id"])
        limit = config.max_samples.get(split)
        generated = [_rows_generated(root / e["path"]) for e in group]
        total = sum(generated)
        if not limit or total <= limit:
            out += group
            continue
        keep = [g * limit // total for g in generated]
        for i in sorted(range(len(group)), key=lambda i: -(generated[i] * limit % total))[
            : limit - sum(keep)
        ]:
            keep[i] += 1
        for entry, gen, n_keep in zip(group, generated, keep, strict=True):
            path = root / entry["path"]
            if entry["rows"] != n_keep:
                table = pq.read_table(path)
                if table.num_rows != gen:
                    raise ConfigError(
                        f"{path}: trimmed shard does not match its metadata; rebuild it"
                    )
                rows = np.unique(
                    np.floor(np.arange(n_keep) * gen / max(n_keep, 1)).astype(np.int64)
                )
                meta = dict(table.schema.metadata or {})
                meta[b"rows_generated"] = str(gen).encode()
                _write_shard(
                    path,
                    table.take(pa.array(rows)).replace_schema_metadata(meta),
                    config.rows_per_group,
                )
                entry = shard_entry(by_task[entry["path"]], path)
            out.append(entry)
    return out


def _rows_generated(path: Path) -> int:
    meta = pq.read_schema(path).metadata or {}
    return int(meta.get(b"rows_generated", pq.read_metadata(path).num_rows))


def _manifest(
    root: Path, name: str, config: DatasetConfig, resolved: dict, entries: list[dict]
) -> dict:
    from sapi_sumo.sumo.binaries import sumo_version

    entries = sorted(entries, key=lambda e: (SPLITS.index(e["split"]), e["run_id"]))
    counts: dict[str, Counter] = {
        k: Counter()
        for k in ("split", "scenario", "density", "junction_kind", "control", "movement")
    }
    for e in entries:
        for key in ("split", "scenario", "density", "junction_kind", "control"):
            counts[key][e[key]] += e["rows"]
        counts["movement"].update(e["movement"])
    counts_out: dict[str, Any] = {k: dict(sorted(v.items())) for k, v in counts.items()}
    counts_out["lane_change_future"] = sum(e["lane_change_future"] for e in entries)
    counts_out["stops_future"] = sum(e["stops_future"] for e in entries)
    counts_out["total"] = sum(e["rows"] for e in entries)
    return {
        "schema_version": SCHEMA_VERSION,
        "name": name,
        "raster_shape": list(config.raster_shape.shape),
        "metres_per_px": config.metres_per_px,
        "d_m": config.d_m,
        "config": resolved,
        "versions": {
            "sapi_sumo": sapi_sumo.__version__,
            "sumo": sumo_version(),
            "pyarrow": pa.__version__,
            "numpy": np.__version__,
        },
        "git_commit": _git_commit(),
        "seeds": {e["run_id"]: e["seed"] for e in entries},
        "counts": counts_out,
        "shards": entries,
    }


def _git_commit() -> str:
    """The package checkout's commit (or "unknown"); the same for every build of one commit."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=Path(__file__).parent,
            capture_output=True,
            text=True,
            timeout=5,
        )
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


__all__ = ["DATASET_FOLDER", "DatasetConfig", "build_dataset", "dataset_config", "plan"]
