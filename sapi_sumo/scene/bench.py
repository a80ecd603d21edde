"""Rasteriser throughput on real vehicle states (frames per second on one core).

`benchmark_rasteriser` renders every vehicle of every given step as a target, the way the
dataset builder does. Without recorded states it makes its own by a short libsumo run
(`simulate_states`, random fringe-to-fringe routes; bench only, not the data pipeline).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from sapi_sumo.scene.frames import world_to_ego_batch
from sapi_sumo.scene.raster import RasterConfig, Rasteriser
from sapi_sumo.sumo.netreader import read_lane_graph

StepState = dict[str, object]  # render() keyword arguments of one step: (N,) arrays / lists

# (vClass, length m, width m, share) of the simulated mix
_MIX = (
    ("passenger", 4.8, 1.8, 0.7),
    ("delivery", 6.5, 2.16, 0.1),
    ("truck", 7.1, 2.4, 0.08),
    ("bus", 12.0, 2.5, 0.04),
    ("motorcycle", 2.2, 0.9, 0.08),
)


def benchmark_rasteriser(
    net_path: str | Path,
    n_frames: int = 5000,
    states: Sequence[StepState] | None = None,
    config: RasterConfig | None = None,
    seed: int = 1,
) -> dict[str, float]:
    """Frames/s of `Rasteriser.render` over `states` (else a short libsumo run), one core.

    Renders steps in order, all vehicles of a step as targets, until n_frames frames; runs
    twice: `cold` starts with an empty LRA cache, `warm` repeats the same frames.
    Returns fps_cold, fps_warm, frames, steps, vehicles_per_step, others_in_view_per_frame.
    """
    import cv2

    cv2.setNumThreads(1)
    graph = read_lane_graph(net_path)
    if states is None:
        states = simulate_states(net_path, n_steps=max(30, n_frames // 60), seed=seed)
    rasteriser = Rasteriser(graph, config or RasterConfig())
    chosen, total = [], 0
    for state in states:
        n = len(state["x_m"])
        if n and total < n_frames:
            chosen.append(state)
            total += n
    if not chosen:
        raise ValueError(f"no vehicles to render on {net_path}")
    result: dict[str, float] = {"frames": float(total), "steps": float(len(chosen))}
    for name in ("cold", "warm"):
        start = time.perf_counter()
        for state in chosen:
            rasteriser.render(np.arange(len(state["x_m"])), **state)
        result[f"fps_{name}"] = total / (time.perf_counter() - start)
    result["vehicles_per_step"] = total / len(chosen)
    result["others_in_view_per_frame"] = _mean_in_view(chosen, rasteriser.config)
    return result


def _mean_in_view(states: Sequence[StepState], config: RasterConfig) -> float:
    """Mean number of other vehicles whose centre lies inside a target's raster."""
    half_w_m = config.width_px * config.metres_per_px / 2.0
    ahead_m = config.height_px * config.metres_per_px
    count, frames = 0, 0
    for state in states:
        xy = np.stack([state["x_m"], state["y_m"]], axis=1)
        n = len(xy)
        ego = world_to_ego_batch(np.broadcast_to(xy, (n, n, 2)), xy, state["heading_rad"])
        inside = (np.abs(ego[..., 0]) < half_w_m) & (ego[..., 1] >= 0) & (ego[..., 1] < ahead_m)
        count += int(inside.sum()) - int(inside.diagonal().sum())
        frames += n
    return count / frames


def simulate_states(
    net_path: str | Path,
    n_steps: int = 100,
    seed: int = 1,
    warmup_s: float = 240.0,
    step_s: float = 0.4,
    insert_prob: float = 0.25,
) -> list[StepState]:
    """Vehicle states of `n_steps` steps after a warm-up, from a short libsumo run.

    Each state holds render() arguments: centre x_m/y_m (world m), math heading_rad,
    speed_mps, length_m, width_m, lane_ids, lane_pos_m (SUMO's, front bumper), vclass.
    """
    import libsumo

    from sapi_sumo.sumo.binaries import binary

    graph = read_lane_graph(net_path)
    sources, sinks = _fringe_edges(graph)
    rng = np.random.default_rng(seed)
    libsumo.start(
        [
            binary("sumo"),
            "-n",
            str(net_path),
            "--step-length",
            str(step_s),
            "--seed",
            str(seed),
            "--no-step-log",
            "--no-warnings",
            "--lanechange.duration",
            "2",
        ]
    )
    try:
        for vclass, length_m, width_m, _ in _MIX:
            libsumo.vehicletype.copy("DEFAULT_VEHTYPE", vclass)
            libsumo.vehicletype.setVehicleClass(vclass, vclass)
            libsumo.vehicletype.setLength(vclass, length_m)
            libsumo.vehicletype.setWidth(vclass, width_m)
        shares = np.array([m[3] for m in _MIX])
        states: list[StepState] = []
        n_warm = int(warmup_s / step_s)
        for step in range(n_warm + n_steps):
            for src in sources:
                if rng.random() < insert_prob:
                    vclass = _MIX[rng.choice(len(_MIX), p=shares / shares.sum())][0]
                    _insert(libsumo, f"v{step}_{src}", src, sinks[rng.integers(len(sinks))], vclass)
            libsumo.simulationStep()
            if step >= n_warm:
                states.append(_read_state(libsumo))
        return states
    finally:
        libsumo.close()


def _fringe_edges(graph) -> tuple[list[str], list[str]]:
    """Edges leaving / entering dead-end junctions (all normal edges if there are none)."""
    dead = [j for j in graph.junctions.values() if j.type == "dead_end"]
    sources = sorted({e for j in dead for e in j.outgoing})
    sinks = sorted({e for j in dead for e in j.incoming})
    if not sources or not sinks:
        edges = sorted({lane.edge_id for lane in graph.lanes.values() if not lane.is_internal})
        return edges, edges
    return sources, sinks


def _insert(libsumo, vid: str, src: str, dst: str, vclass: str) -> None:
    route = libsumo.simulation.findRoute(src, dst, vType=vclass)
    if not route.edges:
        return
    libsumo.route.add(vid, list(route.edges))
    libsumo.vehicle.add(vid, vid, typeID=vclass, departLane="best", departSpeed="max")


def _read_state(libsumo) -> StepState:
    ids = [v for v in libsumo.vehicle.getIDList() if libsumo.vehicle.getLaneID(v)]
    get = libsumo.vehicle
    front = np.array([get.getPosition(v) for v in ids], dtype=np.float64).reshape(-1, 2)
    heading = np.array([math.radians(90.0 - get.getAngle(v)) for v in ids])
    length = np.array([get.getLength(v) for v in ids])
    centre = front - 0.5 * length[:, None] * np.stack([np.cos(heading), np.sin(heading)], 1)
    return {
        "x_m": centre[:, 0],
        "y_m": centre[:, 1],
        "heading_rad": heading,
        "speed_mps": np.array([get.getSpeed(v) for v in ids]),
        "length_m": length,
        "width_m": np.array([get.getWidth(v) for v in ids]),
        "lane_ids": [get.getLaneID(v) for v in ids],
        "lane_pos_m": np.array([get.getLanePosition(v) for v in ids]),
        "vclass": [get.getVehicleClass(v) for v in ids],
    }
