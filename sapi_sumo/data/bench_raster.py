"""`bench --only raster`: the rasteriser's frames per second on one core, per LRA mode.

A recorded run of four_leg_signalised at high density (120 s warm-up, 120 s recorded) is
rasterised step by step, every vehicle a target, with OpenCV and numpy on one thread and a
cold LRA cache per mode; CPU time of this process, per-step input slicing included. The
sha256 of all frames of each mode is printed as the output check: a change that keeps the
pixels keeps these digests (compare two checkouts' `bench --only raster`).
"""

from __future__ import annotations

import hashlib
import time
from pathlib import Path

import numpy as np

from sapi_sumo.config import replace
from sapi_sumo.data.tracks import read_right_of_way, read_run
from sapi_sumo.scene.raster import RasterConfig, Rasteriser
from sapi_sumo.sumo.build import build_network
from sapi_sumo.sumo.netreader import read_lane_graph
from sapi_sumo.sumo.runner import RunSpec, run_simulation
from sapi_sumo.sumo.scenario import load_scenario

GOALS = {"static": 25_000, "signal": 20_000}  # frames/s per core (issue 25)
# Rasteriser.render's per-vehicle arguments, in order
_RENDER_COLUMNS = "x_m y_m heading_rad speed_mps length_m width_m lane_id lane_pos_m vclass".split()


def bench_raster(work: Path) -> dict[str, str]:
    """Frames/s per core and the frames' sha256 for lra = static, signal, signal_channel."""
    import cv2

    s = replace(load_scenario("four_leg_signalised"), warmup_s=120.0, duration_s=120.0)
    run_simulation(RunSpec(s, "high", 0, work / "run"))
    arrays = read_run(work / "run").columns
    cv2.setNumThreads(1)
    graph = read_lane_graph(build_network("four_leg_signalised"))
    states, _ = read_right_of_way(work / "run", np.unique(arrays["time_s"]))
    time_s = arrays["time_s"]
    steps = np.split(np.arange(len(time_s)), np.flatnonzero(np.diff(time_s)) + 1)
    out: dict[str, str] = {}
    for lra in ("static", "signal", "signal_channel"):  # right of way: issue 12
        rasteriser = Rasteriser(graph, RasterConfig(lra=lra))
        frames, cpu_s, digest = 0, 0.0, hashlib.sha256()
        for rows, state in zip(steps, states, strict=True):
            t0 = time.process_time()
            each: dict = {k: arrays[k][rows] for k in _RENDER_COLUMNS}
            each["lane_ids"], each["vclass"] = list(each.pop("lane_id")), list(each["vclass"])
            signals = state if lra != "static" else None
            image = rasteriser.render(np.arange(len(rows)), signal_states=signals, **each)
            cpu_s += time.process_time() - t0
            frames += len(image)
            digest.update(image.tobytes())
        goal = f", goal >= {GOALS[lra]:,}" if lra in GOALS else ""
        if lra == "static":
            out["frames (every vehicle, every step)"] = f"{frames}"
            out["vehicles per step"] = f"{frames / len(steps):.0f}"
        out[f"frames/s per core, 96x48, lra = {lra}{goal}"] = f"{frames / cpu_s:,.0f}"
        out[f"frames sha256, lra = {lra} (output check)"] = digest.hexdigest()[:16]
    return out


__all__ = ["GOALS", "bench_raster"]
