"""Observation noise on recorded tracks: what a perception system would have seen.

    cols = observe(columns, Perception(position_sd_m=0.2, heading_sd_deg=2.0), seed=run_seed)

SUMO's states are exact; real tracks (AV2's annotations, any tracker's output) are not. A
behaviour preset's `[perception]` table (sumo/behaviour.py) gives each vehicle's position and
heading an error that drifts slowly, as a tracker's does: per vehicle an AR(1) process in
time, e_k = rho * e_(k-1) + sqrt(1 - rho^2) * sd * xi_k with rho = exp(-dt / correlation_s)
(dt: the time since the vehicle's previous record; xi standard normal), independently for x,
y (metres) and heading (degrees, wrapped to (-pi, pi] after adding; its own time constant
`heading_correlation_s` when given: a tracker's box heading jitters faster than its centre). The noise is drawn once
per run from its seed, in (vehicle, time) order, at the period the run was recorded at, so
every reader of the run (windows, re-renders, the realism report) sees the same tracks.
data/tracks.read_run applies it; the recorded tracks.parquet keeps SUMO's exact states.
"""

from __future__ import annotations

import math

import numpy as np

from sapi_sumo.sumo.behaviour import Perception

_SALT = 0x7E5C  # keeps the noise's stream apart from every other use of the run seed


def observe(
    columns: dict[str, np.ndarray], perception: Perception, seed: int
) -> dict[str, np.ndarray]:
    """The columns with noisy x_m, y_m and heading_rad (the others untouched); unchanged
    arrays when the perception is exact."""
    if not perception.active or not len(columns["time_s"]):
        return columns
    vid = np.asarray(columns["vehicle_id"]).astype(str)
    time_s = np.asarray(columns["time_s"], dtype=np.float64)
    order = np.lexsort((time_s, vid))
    v, t = vid[order], time_s[order]
    n = len(order)
    first = np.ones(n, dtype=bool)
    first[1:] = v[1:] != v[:-1]
    dt = np.zeros(n)
    dt[1:] = t[1:] - t[:-1]
    heading_tau = perception.heading_correlation_s or perception.correlation_s
    taus = np.array([perception.correlation_s, perception.correlation_s, heading_tau])
    rho = np.where(first[:, None], 0.0, np.exp(-np.maximum(dt, 0.0)[:, None] / taus))
    gain = np.sqrt(1.0 - rho**2)
    sd = np.array(
        [
            perception.position_sd_m,
            perception.position_sd_m,
            math.radians(perception.heading_sd_deg),
        ]
    )
    xi = np.random.default_rng([_SALT, int(seed)]).standard_normal((n, 3)) * sd
    noise = _ar1(xi, rho, gain, first)
    out = dict(columns)
    back = np.empty(n, dtype=np.int64)
    back[order] = np.arange(n)
    noise = noise[back]  # in the columns' own row order
    out["x_m"] = np.asarray(columns["x_m"], dtype=np.float64) + noise[:, 0]
    out["y_m"] = np.asarray(columns["y_m"], dtype=np.float64) + noise[:, 1]
    heading = np.asarray(columns["heading_rad"], dtype=np.float64) + noise[:, 2]
    out["heading_rad"] = np.pi - np.mod(np.pi - heading, 2.0 * np.pi)
    return out


def _ar1(xi: np.ndarray, rho: np.ndarray, gain: np.ndarray, first: np.ndarray) -> np.ndarray:
    """e_k = rho_k e_(k-1) + gain_k xi_k over rows sorted by (vehicle, time), per column
    (all (n, 3)); a vehicle's first row starts at e = xi. Vectorised over vehicles: one pass
    per record rank."""
    n = len(xi)
    start = np.flatnonzero(first)
    rank = np.arange(n) - np.repeat(start, np.diff(np.append(start, n)))
    out = xi.copy()
    by_rank = np.argsort(rank, kind="stable")
    bounds = np.searchsorted(rank[by_rank], np.arange(1, rank.max() + 2 if n else 1))
    for r in range(1, len(bounds)):
        rows = by_rank[bounds[r - 1] : bounds[r]]
        out[rows] = rho[rows] * out[rows - 1] + gain[rows] * xi[rows]
    return out


__all__ = ["observe"]
