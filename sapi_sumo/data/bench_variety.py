"""`bench --only variety`: generation cost per sample of the `diverse` profile against the
default one.

Both are built here one after the other with 2 workers (the diverse profile at 12 members:
network builds, route demand, split by intersection, the sample policy); the workers' CPU
time per sample written, and its ratio, are reported.
"""

from __future__ import annotations

import resource
import time
from pathlib import Path

from sapi_sumo.config import load_profile
from sapi_sumo.data.builder import build_dataset
from sapi_sumo.data.config import dataset_config

VARIETY_GOAL = 1.3  # diverse / default CPU per sample (issue 11)


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def bench_variety(work: Path) -> dict[str, str]:
    """CPU ms per sample of the default and the diverse (12 members) profiles."""
    figures: dict[str, float] = {}
    for name, overrides in (("default", []), ("diverse", ["dataset.members=12"])):
        config = dataset_config(load_profile(name, overrides))
        before, t0 = _children_cpu_s(), time.perf_counter()
        manifest = build_dataset(config, work / name, workers=2, profile=name)
        n = manifest["counts"]["total"]
        figures[f"{name} wall"] = time.perf_counter() - t0
        figures[f"{name} ms"] = 1000 * (_children_cpu_s() - before) / n
        figures[f"{name} n"] = n
    return {
        "default profile: samples, CPU ms per sample": (
            f"{figures['default n']:,}, {figures['default ms']:.2f}"
        ),
        "diverse profile, 12 members: samples, CPU ms per sample": (
            f"{figures['diverse n']:,}, {figures['diverse ms']:.2f}"
        ),
        f"diverse / default CPU per sample (goal <= {VARIETY_GOAL})": (
            f"{figures['diverse ms'] / figures['default ms']:.2f}"
        ),
        "wall time default / diverse (s)": (
            f"{figures['default wall']:.0f} / {figures['diverse wall']:.0f}"
        ),
    }


__all__ = ["bench_variety"]
