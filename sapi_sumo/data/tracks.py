"""The one reader of a run folder's recorded tracks (what sumo/runner.py writes).

    run = read_run("DATA/tracks/four_leg_signalised-high-r0")
    run.columns["x_m"], run.taint_times["veh12"], run.meta["seed"]
    step = vehicles_at(run_dir, time_s=150.0)           # one recorded step, as arrays

Columns (see runner.TRACK_SCHEMA): time_s, vehicle_id, centre x_m/y_m, heading_rad (math
angle), speed_mps, accel_mps2, length_m, width_m, vclass, vtype, lane_id, lane_index,
lane_pos_m (SUMO's, from the lane start to the front bumper), edge_id.

Right of way: `read_right_of_way(run_dir, times_s)` gives, per recorded time, every traffic
light's state string (signals.parquet) and the lanes closed then (closures.parquet; a run
folder from before closures existed has none).

Records are kept at the sample step (horizon.STEP_S): a run recorded more often (for the
Argoverse 2 export at 0.1 s, `record_period_s = 0.1` in its scenario) is subsampled here, so
the windows always see 0.4 s steps; `read_run(..., step_s=0.1)` gives the export its steps.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from sapi_sumo.config import ConfigError
from sapi_sumo.data.perception import observe
from sapi_sumo.horizon import STEP_S
from sapi_sumo.scene.maps import run_network_file
from sapi_sumo.sumo.behaviour import Perception
from sapi_sumo.sumo.closures import closed_at

STRING_COLUMNS = ("vehicle_id", "vclass", "vtype", "lane_id", "edge_id")


@dataclass(frozen=True)
class RecordedRun:
    """One run folder: its tracks as numpy columns, teleport/collision times, run.json."""

    run_dir: Path
    columns: dict[str, np.ndarray]  # column -> (N,) array, strings as numpy str arrays
    taint_times: dict[str, np.ndarray]  # vehicle id -> times (s) of its teleports/collisions
    meta: dict[str, Any]

    @property
    def network_file(self) -> Path:
        return run_network_file(self.run_dir, self.meta)


def read_run_meta(run_dir: Path) -> dict[str, Any]:
    path = Path(run_dir) / "run.json"
    if not path.is_file():
        raise ConfigError(f"{run_dir}: not a run folder (no run.json)")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path}: malformed JSON ({exc})") from None


def _read_table(path: Path, **kwargs: Any) -> pa.Table:
    try:
        return pq.read_table(path, **kwargs)
    except (pa.ArrowException, OSError) as exc:
        raise ConfigError(f"{path}: unreadable tracks ({str(exc).splitlines()[0]})") from None


def at_sample_step(table: pa.Table, period_s: float, step_s: float = STEP_S) -> pa.Table:
    """Rows whose time is a multiple of `step_s`, when records were taken every `period_s`."""
    if abs(period_s - step_s) < 1e-9:
        return table
    every = step_s / period_s
    if abs(every - round(every)) > 1e-6:
        raise ConfigError(f"record_period_s {period_s} does not divide the step {step_s} s")
    time_s = table["time_s"].to_numpy()
    ratio = time_s / step_s
    return table.filter(pa.array(np.abs(ratio - np.round(ratio)) < 1e-6))


def record_period_s(meta: dict[str, Any]) -> float:
    """Seconds between two records of a run (its scenario's record_period_s), from run.json."""
    return float(meta.get("scenario", {}).get("record_period_s", STEP_S))


def run_perception(meta: dict[str, Any]) -> Perception:
    """The observation noise of a run (its behaviour's [perception]; exact if it has none)."""
    table = meta.get("scenario", {}).get("behaviour", {}).get("perception") or {}
    return Perception(**table)


def read_run(run_dir: str | Path, step_s: float = STEP_S, *, observed: bool = True) -> RecordedRun:
    """Tracks, events and run.json of one run folder, every `step_s` (the sample step; the
    AV2 export asks for 0.1 s, which needs a run recorded at least that often).

    `observed`: positions and headings as the run's perception saw them (data/perception.py;
    drawn at the recorded period, then subsampled); False: SUMO's exact states.
    """
    folder = Path(run_dir)
    meta = read_run_meta(folder)
    table = _read_table(folder / "tracks.parquet")
    perception = run_perception(meta)
    if observed and perception.active:
        exact = _columns(table.select(["time_s", "vehicle_id", "x_m", "y_m", "heading_rad"]))
        noisy = observe(exact, perception, int(meta.get("seed", 0)))
        for name in ("x_m", "y_m", "heading_rad"):
            table = table.set_column(
                table.schema.get_field_index(name), name, pa.array(noisy[name])
            )
    columns = _columns(at_sample_step(table, record_period_s(meta), step_s))
    events = _read_table(folder / "events.parquet").to_pydict()
    taint: dict[str, list[float]] = {}
    for t, v in zip(events["time_s"], events["vehicle_id"], strict=True):
        taint.setdefault(v, []).append(t)
    return RecordedRun(folder, columns, {k: np.asarray(v) for k, v in taint.items()}, meta)


def _columns(table: pa.Table) -> dict[str, np.ndarray]:
    columns = {}
    for name in table.schema.names:
        values = table[name].to_numpy(zero_copy_only=False)
        columns[name] = values.astype(str) if name in STRING_COLUMNS else values
    return columns


def read_right_of_way(
    run_dir: str | Path, times_s: np.ndarray
) -> tuple[list[dict[str, str]], list[frozenset[str]]]:
    """Per time of `times_s`: ({tls id: SUMO state string}, closed lane ids).

    A time with no signal record gets {} (the LRA then ignores signals there).
    """
    folder = Path(run_dir)
    times = np.asarray(times_s, dtype=np.float64)
    keys = np.round(times / STEP_S).astype(np.int64)
    states: dict[int, dict[str, str]] = {}
    if (folder / "signals.parquet").is_file():
        sig = _read_table(folder / "signals.parquet").to_pydict()
        for t, tls, state in zip(sig["time_s"], sig["tls_id"], sig["state"], strict=True):
            step = t / STEP_S
            if abs(step - round(step)) < 1e-6:  # records at the sample step only
                states.setdefault(int(round(step)), {})[tls] = state
    closures: dict[str, list] = {"lane_id": [], "begin_s": [], "end_s": []}
    if (folder / "closures.parquet").is_file():
        closures = _read_table(folder / "closures.parquet").to_pydict()
    return [states.get(int(k), {}) for k in keys], closed_at(closures, times)


def vehicles_at(
    run_dir: str | Path, time_s: float | None = None, columns: tuple[str, ...] | None = None
) -> tuple[float, dict[str, np.ndarray]]:
    """Every vehicle at one recorded step: (the step's time, column -> (N,) array).

    time_s: the wanted time; the nearest recorded step is taken (None: the middle one).
    """
    path = Path(run_dir) / "tracks.parquet"
    times = np.unique(_read_table(path, columns=["time_s"])["time_s"].to_numpy())
    if not len(times):
        raise ConfigError(f"{path}: no vehicle was recorded")
    t = times[len(times) // 2] if time_s is None else times[np.argmin(np.abs(times - time_s))]
    table = _read_table(path, columns=list(columns) if columns else None)
    table = table.filter(pc.equal(table["time_s"], pa.scalar(float(t))))
    out = {}
    for name in table.schema.names:
        values = table[name].to_numpy(zero_copy_only=False)
        out[name] = values.astype(str) if name in STRING_COLUMNS else values
    return float(t), out


def vehicles_at_times(
    run_dir: str | Path, times_s: list[float], columns: tuple[str, ...]
) -> list[dict[str, np.ndarray] | None]:
    """Every vehicle at each of `times_s` (within 0.05 s of a record), reading the file once.

    Returns one column -> (N,) array dict per wanted time (None where nothing was recorded
    then); `columns` must include time_s.
    """
    path = Path(run_dir) / "tracks.parquet"
    lo, hi = min(times_s) - 0.05, max(times_s) + 0.05
    table = _read_table(
        path, columns=list(columns), filters=[("time_s", ">=", lo), ("time_s", "<=", hi)]
    )
    arrays = {}
    for name in table.schema.names:
        values = table[name].to_numpy(zero_copy_only=False)
        arrays[name] = values.astype(str) if name in STRING_COLUMNS else values
    out: list[dict[str, np.ndarray] | None] = []
    for t in times_s:
        rows = np.abs(arrays["time_s"] - t) < 0.05
        out.append({k: v[rows] for k, v in arrays.items()} if rows.any() else None)
    return out


__all__ = [
    "RecordedRun",
    "at_sample_step",
    "read_right_of_way",
    "read_run",
    "read_run_meta",
    "record_period_s",
    "run_perception",
    "vehicles_at",
    "vehicles_at_times",
]
