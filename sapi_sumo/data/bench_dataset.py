"""`bench --only dataset`: the default profile end to end, bytes on disk, the reader.

The default profile is built with 2 workers (the dataset later sections reuse); its wall
time, rate and the workers' CPU time per sample are reported with the bytes per sample on
disk, the digest of its shard hashes (output check), and the shuffled reader's rate on one
core (torch and the loader in this process).
"""

from __future__ import annotations

import resource
import time
from pathlib import Path

from sapi_sumo.config import load_profile
from sapi_sumo.data.bench_data import open_bench_dataset, shards_digest
from sapi_sumo.data.builder import build_dataset
from sapi_sumo.data.config import dataset_config
from sapi_sumo.data.stream import make_loader

READER_GOAL = 10_000  # shuffled samples/s on one core (issue 16)
BYTES_GOAL = 16_384  # bytes per sample on disk


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def bench_dataset(work: Path) -> dict[str, str]:
    """Generation of the default profile, its size on disk and the shuffled reader."""
    import torch

    root = work.parent / "default-dataset"  # bench_data.default_dataset reuses it
    config = dataset_config(load_profile("default"))
    cpu0, t0 = _children_cpu_s(), time.perf_counter()
    manifest = build_dataset(config, root, workers=2, profile="default")
    wall_s = time.perf_counter() - t0
    cpu_s = _children_cpu_s() - cpu0
    n = manifest["counts"]["total"]
    shard_bytes = sum(s["bytes"] for s in manifest["shards"])

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        loader = make_loader(
            open_bench_dataset(root), "train", 256, shuffle=True, seed=0, workers=0
        )
        t1 = time.perf_counter()
        seen = sum(len(batch["history"]) for batch in loader)
        read_s = time.perf_counter() - t1
    finally:
        torch.set_num_threads(threads)
    return {
        "samples (default profile)": f"{n}",
        "generation wall time, 2 workers (s)": f"{wall_s:.1f}",
        "generation rate (samples/s)": f"{n / wall_s:,.0f}",
        "CPU time per sample (ms)": f"{1000 * cpu_s / n:.2f}",
        "shards digest (output check)": shards_digest(manifest),
        f"bytes per sample on disk (goal <= {BYTES_GOAL:,})": f"{shard_bytes / n:,.0f}",
        f"reader, shuffled, 1 core (samples/s, goal >= {READER_GOAL:,})": f"{seen / read_s:,.0f}",
    }


__all__ = ["bench_dataset"]
