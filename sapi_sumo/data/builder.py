"""`make dataset`: simulations -> windows -> rasters -> Parquet shards + manifest.json.

One task per simulation run (plan.py), run in worker processes (parallel.py; libsumo: one
simulation per process). A task simulates (or reuses) `DATA/tracks/<run_id>/`, cuts windows,
rasterises (samples.py) and writes `DATA/<split>/<run_id>.parquet` under a temporary name
renamed when complete (shards.py). The manifest is written last, from the shards on disk
(manifest.py), so a killed build restarted with the same config skips finished shards and
ends with the manifest an uninterrupted build writes. `DATA/config.json` pins the config:
another config into the same folder is refused unless `overwrite` is given, and even then
only files this tool wrote there are replaced (io.py).

`backend="ray"` runs the same tasks on Ray (parallel.py), on machines that need not see
DATA: a task builds its run in a scratch folder of its own machine and returns the files
(`shard_files`); this process writes them into DATA atomically (`land_shard`), so the
folder ends byte for byte as the local backend leaves it.
"""

from __future__ import annotations

import json
import logging
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from sapi_sumo.config import ConfigError, Interrupted, Terminated, replace, to_dict
from sapi_sumo.data.config import DatasetConfig
from sapi_sumo.data.manifest import build_manifest
from sapi_sumo.data.plan import NETWORKS, Task, plan, prepare_networks, split_networks
from sapi_sumo.data.policy import apply_policy
from sapi_sumo.data.samples import samples_table
from sapi_sumo.data.schema import SPLITS
from sapi_sumo.data.shards import shard_entry, trim, write_shard
from sapi_sumo.io import (
    FolderKind,
    atomic_write,
    atomic_write_bytes,
    atomic_write_json,
    claim_folder,
    read_json,
)
from sapi_sumo.parallel import check_backend, check_workers, run_tasks
from sapi_sumo.progress import progress
from sapi_sumo.sumo.binaries import sumo_version
from sapi_sumo.sumo.build import resolve_network
from sapi_sumo.sumo.family_net import MEMBER_FILES
from sapi_sumo.sumo.runner import RUN_FILES, check_scenario, run_simulation

log = logging.getLogger(__name__)


def _is_legacy_dataset(path: Path) -> bool:
    """A dataset folder written before the ownership marker existed."""
    config, manifest = read_json(path / "config.json"), read_json(path / "manifest.json")
    return (isinstance(config, dict) and {"dataset", "profile"} <= set(config)) or (
        isinstance(manifest, dict) and {"schema_version", "shards", "counts"} <= set(manifest)
    )


def _dataset_members() -> tuple[str, ...]:
    return (
        "config.json",
        "manifest.json",
        "examples.png",
        *(f"{split}/*.parquet" for split in SPLITS),
        *(f"tracks/*/{name}" for name in RUN_FILES),
        "tracks/*/log_map_archive_*.json",  # an imported run's map (data/av2_runs.py)
        *(f"{NETWORKS}/*/{name}" for name in MEMBER_FILES),
    )


DATASET_FOLDER = FolderKind("dataset", _dataset_members(), _is_legacy_dataset)


def build_shard(task: Task) -> dict:
    """Simulate (or reuse) one run and write its shard; returns the shard's manifest entry."""
    if task.shard_path.is_file():
        return shard_entry(task, task.shard_path)
    run_simulation(task.spec)
    table = samples_table(task)
    if task.config.has_policy:
        table = apply_policy(table, task.config)
    write_shard(task.shard_path, table, task.config.rows_per_group)
    return shard_entry(task, task.shard_path)


def shard_files(task: Task) -> dict[str, bytes]:
    """`build_shard` in a scratch folder of the machine it runs on; returns what it wrote
    there, {path relative to DATA: bytes}: the shard and the run's tracks files."""
    with tempfile.TemporaryDirectory(prefix="sapi-task-") as scratch:
        here = replace(task, root=Path(scratch))
        build_shard(here)
        paths = [here.shard_path, *(here.spec.out_dir / name for name in RUN_FILES)]
        # a run without a [signal] programme writes no signal_programme.add.xml
        return {str(p.relative_to(scratch)): p.read_bytes() for p in paths if p.is_file()}


def land_shard(task: Task, files: dict[str, bytes]) -> dict:
    """Write the files of `shard_files` into DATA, each atomically: the tracks folder
    first (kept if a finished one is there), then the shard; returns its manifest entry."""
    tracks = task.spec.out_dir
    if not (tracks / "run.json").is_file():

        def write_folder(tmp: Path) -> None:
            tmp.mkdir()
            for name in RUN_FILES:
                key = str((tracks / name).relative_to(task.root))
                if key in files:
                    (tmp / name).write_bytes(files[key])

        atomic_write(tracks, write_folder)
    atomic_write_bytes(task.shard_path, files[str(task.shard_path.relative_to(task.root))])
    return shard_entry(task, task.shard_path)


def _finish(
    todo: list[Task], workers: int | None, backend: str, ray_address: str | None
) -> Iterator[dict]:
    """The manifest entry of every task as it finishes, on the chosen backend."""
    if backend == "local":
        for _index, entry in run_tasks(build_shard, todo, check_workers(workers)):
            yield entry
        return
    for index, files in run_tasks(
        shard_files, todo, workers, backend=backend, ray_address=ray_address
    ):
        yield land_shard(todo[index], files)


def build_dataset(
    config: DatasetConfig,
    root: Path,
    *,
    name: str | None = None,
    overwrite: bool = False,
    workers: int | None = None,
    profile: str = "",
    backend: str = "local",
    ray_address: str | None = None,
) -> dict:
    """Build (or finish) the dataset in `root`; returns the manifest.

    Everything is checked before anything is written: the config, every scenario and
    network, the split sizes and the folder (new, empty, or a dataset folder of this tool).
    `overwrite` replaces a dataset made with another config, deleting only the files this
    tool wrote there; it never touches a folder that holds anything else. `backend` is
    "local" (worker processes) or "ray" (`ray_address`, RAY_ADDRESS or a local instance);
    both give the same bytes.
    """
    root = Path(root)
    check_backend(backend, ray_address)
    resolved = {"dataset": to_dict(config), "profile": profile}
    tasks = plan(config, root)
    workers = check_workers(workers if workers is not None else (config.workers or None))
    for network in sorted({t.scenario.network for t in tasks if t.network_job is None}):
        resolve_network(network)  # a broken network fails here, before the folder is touched
    for scenario in {t.scenario.name: t.scenario for t in tasks if t.network_job is None}.values():
        check_scenario(scenario)  # closures and signal programmes against the network
    t0 = time.perf_counter()
    with claim_folder(root, DATASET_FOLDER, scratch=("config.json",)) as claim:
        resolved = _pin_config(claim, resolved, overwrite)
        prepare_networks(tasks, workers)  # members, imports, crops: DATA/networks/
        done = [t for t in tasks if t.shard_path.is_file()]
        todo = [t for t in tasks if not t.shard_path.is_file()]
        entries = [shard_entry(t, t.shard_path) for t in done]
        bar = progress(total=len(tasks), initial=len(done), desc="dataset", unit="run")
        try:
            for entry in _finish(todo, workers, backend, ray_address):
                entries.append(entry)
                bar.update(1)
                bar.set_postfix_str(f"{entry['run_id']}: {entry['rows']} samples")
        except KeyboardInterrupt as exc:
            claim.remove_temp_files()  # the workers are gone; their half-written files too
            stop = Terminated if isinstance(exc, Terminated) else Interrupted
            kept = sum(t.shard_path.is_file() for t in tasks)  # whole files: atomic writes
            raise stop(
                f"{root}: {kept} of {len(tasks)} shards finished and kept; "
                "run the same command again to finish"
            ) from exc
        finally:
            bar.close()
        if config.max_samples:
            entries = trim(entries, config, root, tasks)
        manifest = build_manifest(
            name or root.name, config, resolved, entries, sumo_version(), split_networks(tasks)
        )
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
    # a key the folder's config predates (it was made before the key existed) is its default
    defaults = json.loads(json.dumps(to_dict(DatasetConfig())))
    if isinstance(previous, dict) and isinstance(previous.get("dataset"), dict):
        if {**defaults, **previous["dataset"]} == wanted["dataset"]:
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


__all__ = ["DATASET_FOLDER", "build_dataset", "build_shard", "land_shard", "shard_files"]
