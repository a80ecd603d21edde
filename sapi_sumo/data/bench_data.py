"""The datasets several `bench` sections share: built once per bench run, then reused.

`default_dataset(work)` is the default profile built with 2 workers next to the section's
scratch folder (the `dataset` section times that build; later sections reuse it).
`timed_build(work, profile, backend)` builds a profile with 2 workers once per bench run and
backend and keeps its wall time, CPU time (this process and its workers) and manifest (`paper` and `ray` share the
paper profile's local build).
`open_bench_dataset(root)` opens one with the sha256 check, unless `bench --no-verify` said
not to (`set_verify`).
`shards_digest` condenses a manifest's shard hashes into one line: the output check that
two builds (two checkouts, two backends) wrote the same bytes.
"""

from __future__ import annotations

import hashlib
import resource
import time
from dataclasses import dataclass
from pathlib import Path

from sapi_sumo.config import load_profile
from sapi_sumo.data.builder import build_dataset
from sapi_sumo.data.config import dataset_config
from sapi_sumo.data.manifest import DatasetInfo, open_dataset

_VERIFY = {"on": True}  # bench --no-verify: the sections read their datasets unchecked


def set_verify(on: bool) -> None:
    """Whether the sections check their datasets' shard hashes (`bench --no-verify`)."""
    _VERIFY["on"] = on


def open_bench_dataset(root: Path) -> DatasetInfo:
    """A dataset of this bench run, opened as `bench` was told (sha256 checked or not)."""
    return open_dataset(root, verify=_VERIFY["on"])


def default_dataset(work: Path) -> Path:
    """The default-profile dataset of this bench run (built here unless a section did)."""
    root = work.parent / "default-dataset"
    if not (root / "manifest.json").is_file():
        build_dataset(dataset_config(load_profile("default")), root, workers=2, profile="default")
    return root


@dataclass(frozen=True)
class TimedBuild:
    """One dataset build of a bench run: folder, manifest, wall and CPU seconds."""

    root: Path
    manifest: dict
    wall_s: float
    cpu_s: float


_BUILDS: dict[tuple[Path, str, str], TimedBuild] = {}


def timed_build(work: Path, profile: str, backend: str = "local") -> TimedBuild:
    """`profile` built with 2 workers on `backend` (once per bench run: later calls reuse it)."""
    key = (work.parent, profile, backend)
    if key not in _BUILDS:
        root = work.parent / f"{profile}-{backend}-dataset"
        config = dataset_config(load_profile(profile))
        cpu0, t0 = _children_cpu_s(), time.perf_counter()
        manifest = build_dataset(config, root, workers=2, backend=backend, profile=profile)
        wall_s = time.perf_counter() - t0
        _BUILDS[key] = TimedBuild(root, manifest, wall_s, _children_cpu_s() - cpu0)
    return _BUILDS[key]


def _children_cpu_s() -> float:
    """CPU seconds of this process and its finished worker processes (Ray's are not ours)."""
    return sum(
        usage.ru_utime + usage.ru_stime
        for usage in map(resource.getrusage, (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))
    )


def shards_digest(manifest: dict) -> str:
    """sha256 (16 hex digits) of the sorted list of the shards' sha256: equal for equal bytes."""
    listing = "\n".join(sorted(s["sha256"] for s in manifest["shards"]))
    return hashlib.sha256(listing.encode()).hexdigest()[:16]


__all__ = [
    "TimedBuild",
    "default_dataset",
    "open_bench_dataset",
    "set_verify",
    "shards_digest",
    "timed_build",
]
