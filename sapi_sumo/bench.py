"""`make bench`: measured figures for every stage, printed as a table.

Each benchmark is a function returning {figure name: value}; `--only` picks some. Speed and
size targets live here as printed figures with their goals, never in timed tests.
"""

from __future__ import annotations

import argparse
import logging
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from sapi_sumo.config import load_scenario, replace
from sapi_sumo.sumo.runner import RunSpec, run_simulation

log = logging.getLogger(__name__)
BENCHES: dict[str, Callable[[Path], dict[str, str]]] = {}


def bench(name: str):
    def deco(fn):
        BENCHES[name] = fn
        return fn

    return deco


@bench("simulate")
def bench_simulate(work: Path) -> dict[str, str]:
    """Recording throughput on four_leg_signalised at high density, against a bare run of the
    same scenario and seed with no reads, measured side by side (best of 2 each)."""
    s = replace(load_scenario("four_leg_signalised"), warmup_s=120.0, duration_s=480.0)
    bare, recorded, steps = [], [], 0
    for i in range(2):  # whole calls: demand, SUMO start, loop, conversion and Parquet writes
        t0 = time.perf_counter()
        run_simulation(RunSpec(s, "high", 0, work / f"bare{i}"), record=False)
        bare.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        steps = run_simulation(RunSpec(s, "high", 0, work / f"rec{i}"), overwrite=True).vehicle_steps
        recorded.append(time.perf_counter() - t0)
    ratio = min(recorded) / min(bare)
    return {
        "recorded vehicle-steps": f"{steps}",
        "bare run wall (s)": f"{min(bare):.2f}",
        "recorded run wall (s)": f"{min(recorded):.2f}",
        "recording throughput (vehicle-steps/s)": f"{steps / min(recorded):,.0f}",
        "recorded / bare wall time (goal <= 1.5)": f"{ratio:.2f}",
    }


def main(args: argparse.Namespace) -> int:
    names = args.only or list(BENCHES)
    unknown = [n for n in names if n not in BENCHES]
    if unknown:
        raise SystemExit(f"unknown benchmark(s) {unknown}; known: {', '.join(BENCHES)}")
    rows = []
    with tempfile.TemporaryDirectory(prefix="sapi-bench-") as tmp:
        for name in names:
            t0 = time.perf_counter()
            log.info("bench %s ...", name)
            figures = BENCHES[name](Path(tmp) / name)
            rows += [(name, k, v) for k, v in figures.items()]
            log.info("bench %s done in %.0f s", name, time.perf_counter() - t0)
    width = max(len(k) for _, k, _ in rows)
    print()
    for name, key, value in rows:
        print(f"{name:<10} {key:<{width}}  {value}")
    return 0
