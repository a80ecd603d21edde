"""`bench --only simulate`: what recording costs on top of SUMO itself.

four_leg_signalised at high density, 120 s warm-up and 480 s recorded, run twice bare (no
reads) and twice recorded with the same seed; whole calls are timed (demand, SUMO start,
loop, conversion and Parquet writes) and the best of each compared.
"""

from __future__ import annotations

import time
from pathlib import Path

from sapi_sumo.config import replace
from sapi_sumo.sumo.runner import RunSpec, run_simulation
from sapi_sumo.sumo.scenario import load_scenario

RECORDING_GOAL = 1.15  # recorded / bare wall time (issue 16)


def bench_simulate(work: Path) -> dict[str, str]:
    """Recording throughput and the recorded / bare wall-time ratio (best of 2 each)."""
    s = replace(load_scenario("four_leg_signalised"), warmup_s=120.0, duration_s=480.0)
    bare, recorded, steps = [], [], 0
    for i in range(2):
        t0 = time.perf_counter()
        run_simulation(RunSpec(s, "high", 0, work / f"bare{i}"), record=False)
        bare.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        steps = run_simulation(
            RunSpec(s, "high", 0, work / f"rec{i}"), overwrite=True
        ).vehicle_steps
        recorded.append(time.perf_counter() - t0)
    ratio = min(recorded) / min(bare)
    return {
        "recorded vehicle-steps": f"{steps}",
        "bare run wall (s)": f"{min(bare):.2f}",
        "recorded run wall (s)": f"{min(recorded):.2f}",
        "recording throughput (vehicle-steps/s)": f"{steps / min(recorded):,.0f}",
        f"recorded / bare wall time (goal <= {RECORDING_GOAL})": f"{ratio:.2f}",
    }


__all__ = ["RECORDING_GOAL", "bench_simulate"]
