"""One run's samples: windows -> rasters of every history step -> an Arrow table (schema.py).

Every (vehicle, step) that some window's history needs is rasterised exactly once, step by
step, with all targets of a step in one call; windows then gather their 12 frames.
Trajectories are moved into the target's frame at its last history step. Each step's
frames see that step's traffic-light states (used by `lra = "signal"` and "signal_channel")
and the lanes closed then (left out of the LRA in every mode).
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from sapi_sumo.data.plan import Task
from sapi_sumo.data.schema import sample_schema
from sapi_sumo.data.tracks import read_right_of_way, read_run
from sapi_sumo.data.windows import find_windows
from sapi_sumo.horizon import HISTORY_STEPS, STEP_S
from sapi_sumo.scene.frames import world_to_ego_batch
from sapi_sumo.scene.raster import RasterConfig, Rasteriser
from sapi_sumo.sumo.build import network_info, network_names, network_stem, resolve_network
from sapi_sumo.sumo.intersections import (
    centres_xy_m,
    control_label,
    find_intersections,
    internal_directions,
    junction_kind,
)
from sapi_sumo.sumo.netreader import read_lane_graph


def samples_table(task: Task) -> pa.Table:
    cfg = task.config
    spec = task.spec
    run = read_run(spec.out_dir)
    meta, cols = run.meta, run.columns
    graph = read_lane_graph(resolve_network(task.scenario.network))
    intersections = find_intersections(graph, vclass="passenger")  # a driver's legs
    junction_xy = centres_xy_m(intersections)
    internal_direction = internal_directions(graph, intersections)
    windows = find_windows(
        cols,
        junction_xy,
        internal_direction,
        run.taint_times,
        stride_steps=cfg.stride_steps,
        max_distance_m=cfg.max_distance_to_junction_m,
    )
    k = len(windows.rows)
    raster_cfg = RasterConfig(
        height_px=cfg.height_px,
        width_px=cfg.width_px,
        metres_per_px=cfg.metres_per_px,
        d_m=cfg.d_m,
        lra=cfg.lra,
        traffic_encoding=cfg.traffic_encoding,
    )
    shape = cfg.raster_shape
    schema = sample_schema(shape, cfg.metres_per_px, cfg.d_m, cfg.lra)
    if k == 0:
        return schema.empty_table()

    # Rasterise every (vehicle, step) that some window's history needs, once, step by step.
    hist_rows = windows.rows[:, :HISTORY_STEPS]
    needed = np.unique(hist_rows)
    frame_of = np.full(len(cols["time_s"]), -1, dtype=np.int64)
    frame_of[needed] = np.arange(len(needed))
    frames = np.zeros((len(needed), *shape.shape[1:]), dtype=np.uint8)
    rasteriser = Rasteriser(graph, raster_cfg)
    time_s = cols["time_s"]
    step_order = np.argsort(time_s, kind="stable")
    bounds = np.flatnonzero(np.diff(time_s[step_order])) + 1
    lane_ids, vclass = cols["lane_id"].astype(str), cols["vclass"].astype(str)
    step_rows = np.split(step_order, bounds)
    step_times = np.array([time_s[rows[0]] for rows in step_rows])
    signal_states, closed = read_right_of_way(spec.out_dir, step_times)
    for rows, states, closed_now in zip(step_rows, signal_states, closed, strict=True):
        targets_global = rows[frame_of[rows] >= 0]
        if len(targets_global) == 0:
            continue
        local = np.searchsorted(rows, targets_global)  # rows ascend: the sort is stable
        out = rasteriser.render(
            local,
            cols["x_m"][rows],
            cols["y_m"][rows],
            cols["heading_rad"][rows],
            cols["speed_mps"][rows],
            cols["length_m"][rows],
            cols["width_m"][rows],
            list(lane_ids[rows]),
            cols["lane_pos_m"][rows],
            list(vclass[rows]),
            signal_states=states if cfg.lra != "static" else None,
            closed_lane_ids=closed_now,
        )
        frames[frame_of[targets_global]] = out

    # Samples in a fixed order: by time, then vehicle (deterministic, and good for
    # compression). Every per-sample array is built in that order, so the rasters are
    # gathered once, straight into the column's buffer.
    last = windows.rows[:, HISTORY_STEPS - 1]
    vid = cols["vehicle_id"].astype(str)[last]
    order = np.lexsort((vid, time_s[last]))
    rows, last, vid = windows.rows[order], last[order], vid[order]
    raster = frames[frame_of[rows[:, :HISTORY_STEPS]]]  # (K, 12, C, H, W), C-contiguous

    # Trajectories in the target's frame at the last history step.
    xy = np.stack([cols["x_m"], cols["y_m"]], axis=1)
    origin = xy[last]
    heading = cols["heading_rad"][last]
    ego = world_to_ego_batch(xy[rows], origin, heading).astype(np.float32)  # (K, 27, 2)

    step_index = np.round(time_s[last] / STEP_S).astype(np.int64)
    junction_kind, control = _network_labels(task, intersections)
    n = k
    data = {
        "sample_id": [f"{spec.run_id}/{v}/{s}" for v, s in zip(vid, step_index, strict=True)],
        "split": [task.split] * n,
        "run_id": [spec.run_id] * n,
        "scenario": [task.scenario.name] * n,
        "network": [network_stem(task.scenario.network)] * n,
        "junction_kind": [junction_kind] * n,
        "control": [control] * n,
        "density": [meta["density"]] * n,
        "seed": np.full(n, meta["seed"], dtype=np.int64),
        "vehicle_id": list(vid),
        "vclass": list(vclass[last]),
        "time_s": time_s[last],
        "speed_mps": cols["speed_mps"][last].astype(np.float32),
        "distance_to_junction_m": windows.distance_to_junction_m[order],
        "movement": list(windows.movement[order]),
        "lane_change_future": windows.lane_change_future[order],
        "stops_future": windows.stops_future[order],
        "origin_x_m": origin[:, 0],
        "origin_y_m": origin[:, 1],
        "origin_heading_rad": heading,
        "history_xy_m": _fixed_list(ego[:, :HISTORY_STEPS]),
        "future_xy_m": _fixed_list(ego[:, HISTORY_STEPS:]),
        "raster": pa.FixedSizeBinaryArray.from_buffers(
            pa.binary(shape.nbytes),
            n,
            [None, pa.py_buffer(raster)],  # no copy
        ),
    }
    return pa.table(
        {
            f.name: pa.array(data[f.name], type=f.type)
            if not isinstance(data[f.name], pa.Array)
            else data[f.name]
            for f in schema
        },
        schema=schema,
    )


def _fixed_list(values: np.ndarray) -> pa.FixedSizeListArray:
    flat = np.ascontiguousarray(values, dtype=np.float32).reshape(len(values), -1)
    return pa.FixedSizeListArray.from_arrays(pa.array(flat.reshape(-1)), flat.shape[1])


def _network_labels(task: Task, intersections) -> tuple[str, str]:
    """(junction_kind, control): what a shipped network claims; else from its intersections."""
    if task.scenario.network in network_names():
        info = network_info(task.scenario.network)
        return info.junction_kind, info.control
    legs = max((j.n_legs for j in intersections), default=0)
    return junction_kind(legs), control_label([j.sumo_type for j in intersections])


__all__ = ["samples_table"]
