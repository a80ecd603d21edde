"""`bench --only ray`: the paper profile on a local Ray instance against the process pool.

Both with 2 workers; the Ray build includes starting and shutting down its instance, and
Ray's cost alone (start, one trivial task, shut down) is timed too. The pool's build is the
`paper` section's when that ran in this bench run. Both must give the same shards.
"""

from __future__ import annotations

import time
from pathlib import Path

from sapi_sumo.data.bench_data import shards_digest, timed_build
from sapi_sumo.parallel import check_workers, run_tasks

RAY_GOAL = 1.15  # Ray / process pool wall time on the paper profile (issue 25)


def bench_ray(work: Path) -> dict[str, str]:
    """Pool and Ray wall times on the paper profile, their ratio, Ray's start cost."""
    t0 = time.perf_counter()
    list(run_tasks(check_workers, [1], 2, backend="ray"))  # Ray's own cost
    start_s = time.perf_counter() - t0
    local = timed_build(work, "paper", "local")
    ray = timed_build(work, "paper", "ray")
    same = shards_digest(ray.manifest) == shards_digest(local.manifest)
    return {
        "process pool wall time, paper profile (s)": f"{local.wall_s:.1f}",
        "Ray wall time, paper profile (s)": f"{ray.wall_s:.1f}",
        "Ray start + one trivial task + shutdown (s)": f"{start_s:.1f}",
        f"Ray / process pool wall time (goal <= {RAY_GOAL})": f"{ray.wall_s / local.wall_s:.2f}",
        "same shards, byte for byte": "yes" if same else "NO",
    }


__all__ = ["RAY_GOAL", "bench_ray"]
