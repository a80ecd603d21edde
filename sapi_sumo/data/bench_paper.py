"""`bench --only paper`: a dataset of the paper's size (the `paper` profile: 77,876 / 25,962
/ 25,962 samples) built end to end with 2 workers.

Reported: wall time against the goal, CPU time per sample (this process and its workers),
and the digest of the shard hashes (output check: equal digests, equal bytes). The profile
cuts its splits to the paper's sizes, so every run is simulated and counted before any
shard is drawn (builder.py).
"""

from __future__ import annotations

from pathlib import Path

from sapi_sumo.data.bench_data import shards_digest, timed_build

PAPER_GOAL_S = 60.0  # wall seconds on 2 workers (issue 25)


def bench_paper(work: Path) -> dict[str, str]:
    """Wall time, CPU per sample and shards digest of the paper-size build."""
    build = timed_build(work, "paper")
    counts = build.manifest["counts"]
    n = counts["total"]
    return {
        "samples (train / val / test)": (
            f"{counts['split']['train']:,} / {counts['split']['val']:,} / "
            f"{counts['split']['test']:,}"
        ),
        f"paper-size dataset, 2 workers, wall (s, goal <= {PAPER_GOAL_S:.0f})": (
            f"{build.wall_s:.0f}"
        ),
        "CPU time per sample (ms)": f"{1000 * build.cpu_s / n:.2f}",
        "shards digest (output check)": shards_digest(build.manifest),
    }


__all__ = ["PAPER_GOAL_S", "bench_paper"]
