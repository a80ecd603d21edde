"""Cut recorded tracks into sample windows of 12 history + 15 future steps, with labels.

Pure numpy over one run's tracks table: no SUMO, no rasters. A window is kept when
- its 27 steps are consecutive records of one vehicle (a vehicle that left and re-entered, or
  any gap, starts a new segment),
- no teleport or collision of that vehicle happens between its first and last step,
- its last history position lies within `max_distance_m` of an intersection centre,
- its vehicle may be a target at every history step (`target`: cyclists are traffic only,
  and a target needs a lane for its LRA) and has left its parking space before the window
  starts (`parked_until`: a parked car is traffic until it pulls out, then a target),
and windows of one vehicle start every `stride_steps` records.

Labels come from the simulator, not from the trajectory's shape:
- movement: direction (`dir` of the SUMO connection) of the junction-internal lane the vehicle
  drives through at the first intersection it reaches from the window's last history step on
  (or, if it reaches none, the last one it went through before); "none" if it never crossed one;
- lane_change_future: its lane index changes between two future records on the same normal edge;
- stops_future: its speed is below `stop_speed_mps` at some future record.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from sapi_sumo.horizon import FUTURE_STEPS, HISTORY_STEPS, STEP_S, WINDOW_STEPS
from sapi_sumo.sumo.intersections import DIRECTION_TO_MOVEMENT


@dataclass(frozen=True)
class Windows:
    """K windows of one run: `rows` (K, 27) index the tracks table (time-sorted per vehicle)."""

    rows: np.ndarray  # (K, 27) int64 row indices into the tracks arrays
    movement: np.ndarray  # (K,) str
    lane_change_future: np.ndarray  # (K,) bool
    stops_future: np.ndarray  # (K,) bool
    distance_to_junction_m: np.ndarray  # (K,) float32


def find_windows(
    tracks: Mapping[str, np.ndarray],
    junction_xy_m: np.ndarray,
    internal_direction: Mapping[str, str],
    taint_times: Mapping[str, np.ndarray],
    *,
    stride_steps: int,
    max_distance_m: float,
    stop_speed_mps: float = 0.5,
    target: np.ndarray | None = None,
    parked_until: Mapping[str, float | None] | None = None,
) -> Windows:
    """Windows of a run.

    tracks: columns of the tracks table as arrays (N,): time_s, vehicle_id, x_m, y_m,
        speed_mps, lane_id, lane_index, edge_id.
    junction_xy_m: (J, 2) centres of the network's intersections.
    internal_direction: internal lane id of an intersection -> SUMO connection dir (s, l, r, t).
    taint_times: vehicle id -> times (s) of its teleports and collisions.
    target: (N,) bool, records that may be a target's history step (None: every one).
    parked_until: vehicle id -> the time it pulls out of its parking space (None: never).
    """
    vid = np.asarray(tracks["vehicle_id"]).astype(str)
    time_s = np.asarray(tracks["time_s"], dtype=np.float64)
    order = np.lexsort((time_s, vid))  # by vehicle, then time
    vid_sorted, t_sorted = vid[order], time_s[order]
    xy = np.stack([np.asarray(tracks["x_m"]), np.asarray(tracks["y_m"])], axis=1)[order]
    speed = np.asarray(tracks["speed_mps"])[order]
    lane = np.asarray(tracks["lane_id"]).astype(str)[order]
    lane_index = np.asarray(tracks["lane_index"])[order]
    edge = np.asarray(tracks["edge_id"]).astype(str)[order]
    junction_xy_m = np.asarray(junction_xy_m, dtype=np.float64).reshape(-1, 2)

    # segments: runs of consecutive 0.4 s records of one vehicle
    n = len(order)
    same_vehicle = np.zeros(n, dtype=bool)
    same_vehicle[1:] = vid_sorted[1:] == vid_sorted[:-1]
    contiguous = np.zeros(n, dtype=bool)
    contiguous[1:] = same_vehicle[1:] & (np.abs(np.diff(t_sorted) - STEP_S) < 1e-6)
    seg_start = np.flatnonzero(~contiguous)
    seg_end = np.append(seg_start[1:], n) if n else seg_start

    # movement per record: direction of the next intersection-internal lane (backward fill),
    # falling back to the previous one; "none" when the vehicle never crosses a junction
    record_dir = _per_run_of_equal(
        lane, lambda ln: DIRECTION_TO_MOVEMENT.get(internal_direction.get(ln, ""), "")
    )
    next_dir = _fill(record_dir, vid_sorted, reverse=True)
    prev_dir = _fill(record_dir, vid_sorted, reverse=False)
    movement_at = np.where(next_dir != "", next_dir, np.where(prev_dir != "", prev_dir, "none"))

    if len(junction_xy_m):
        dist = np.min(np.linalg.norm(xy[:, None, :] - junction_xy_m[None], axis=2), axis=1)
    else:
        dist = np.full(n, np.inf)

    starts = []
    for a, b in zip(seg_start, seg_end, strict=True):
        if b - a < WINDOW_STEPS:
            continue
        first = np.arange(a, b - WINDOW_STEPS + 1, stride_steps)
        starts.append(first)
    first = np.concatenate(starts) if starts else np.zeros(0, dtype=np.int64)
    last_hist = first + HISTORY_STEPS - 1
    keep = dist[last_hist] <= max_distance_m
    if target is not None:  # every history step of the target must be eligible
        bad = np.concatenate([[0], np.cumsum(~np.asarray(target, dtype=bool)[order])])
        keep &= bad[first + HISTORY_STEPS] - bad[first] == 0
    parked = parked_until or {}
    for k in np.flatnonzero(keep) if parked else ():
        if vid_sorted[first[k]] in parked:
            leaves = parked[vid_sorted[first[k]]]
            if leaves is None or leaves >= t_sorted[first[k]] - 1e-9:
                keep[k] = False  # still parked when the window starts
    # drop windows touching a teleport or collision of the target
    for k in np.flatnonzero(keep):
        times = taint_times.get(vid_sorted[first[k]])
        if times is not None and len(times):
            t0, t1 = t_sorted[first[k]] - STEP_S, t_sorted[first[k] + WINDOW_STEPS - 1]
            if np.any((times >= t0 - 1e-9) & (times <= t1 + 1e-9)):
                keep[k] = False
    first, last_hist = first[keep], last_hist[keep]

    window_rows = first[:, None] + np.arange(WINDOW_STEPS)[None, :]  # (K, 27) sorted positions
    fut = window_rows[:, HISTORY_STEPS - 1 :]  # last history step + 15 future steps
    a, b = fut[:, :-1], fut[:, 1:]
    changed = (lane_index[a] != lane_index[b]) & (edge[a] == edge[b]) & ~_is_internal(edge[a])
    stops = (speed[window_rows[:, HISTORY_STEPS:]] < stop_speed_mps).any(axis=1)
    return Windows(
        rows=order[window_rows].astype(np.int64),
        movement=movement_at[last_hist],
        lane_change_future=changed.any(axis=1),
        stops_future=stops,
        distance_to_junction_m=dist[last_hist].astype(np.float32),
    )


def _is_internal(edge_ids: np.ndarray) -> np.ndarray:
    return np.char.startswith(edge_ids.astype(str), ":")


def _per_run_of_equal(values: np.ndarray, fn) -> np.ndarray:
    """np.array([fn(v) for v in values]), with fn called once per run of equal neighbours
    (a vehicle's records repeat its lane for many steps)."""
    if not len(values):
        return np.array([fn(v) for v in values])
    starts = np.flatnonzero(np.r_[True, values[1:] != values[:-1]])
    mapped = np.array([fn(v) for v in values[starts]])
    return mapped[np.repeat(np.arange(len(starts)), np.diff(np.r_[starts, len(values)]))]


def _fill(values: np.ndarray, group: np.ndarray, reverse: bool) -> np.ndarray:
    """Carry the last non-empty string forward (or backward) within each run of equal
    `group` values (vectorised: the last non-empty index so far, unless it lies before
    the run's start)."""
    if reverse:
        return _fill(values[::-1], group[::-1], reverse=False)[::-1]
    n = len(values)
    if not n:
        return values.copy()
    index = np.arange(n)
    run_start = np.maximum.accumulate(np.where(np.r_[True, group[1:] != group[:-1]], index, 0))
    last = np.maximum.accumulate(np.where(values != "", index, -1))
    return np.where(last >= run_start, values[np.maximum(last, 0)], "").astype(values.dtype)


assert FUTURE_STEPS == WINDOW_STEPS - HISTORY_STEPS
