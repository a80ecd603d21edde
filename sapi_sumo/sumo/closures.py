"""Road closures: a scenario's `[[closure]]` tables, checked against the network and applied
through libsumo while a run simulates.

    [[closure]]
    lane = "W_in_1"          # or edge = "W_in" (every lane of it)
    begin_s = 150.0          # simulation time (the warm-up counts)
    end_s = 300.0            # optional: open until the run ends

At `begin_s` the lanes are closed to every vehicle class (`lane.setDisallowed` with all
classes), and every vehicle in the network is rerouted by travel time, as SUMO reroutes;
vehicles inserted later are routed at insertion around what is closed. At `end_s` the lanes
reopen (`setDisallowed(lane, [])`, never `setAllowed(lane, [])`, which would close it to
everyone) and vehicles are rerouted again. A vehicle whose route has no way around the
closure keeps it (it waits, and a teleport taints it); one inserted with no valid route is
dropped by SUMO (`--ignore-route-errors`, set for runs with closures only). A lane is
closed from the record at `begin_s` up to, not including, the one at `end_s`
(`closed_at`); `closures.parquet` of the run folder holds one row per closed lane.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from sapi_sumo.config import ConfigError, require
from sapi_sumo.sumo.netreader import LaneGraph

CLOSURE_SCHEMA = pa.schema(
    [
        ("closure", pa.int32()),  # index of the [[closure]] table
        ("kind", pa.string()),  # lane | edge
        ("target", pa.string()),  # the lane or edge id the scenario names
        ("lane_id", pa.string()),  # one closed lane
        ("begin_s", pa.float64()),
        ("end_s", pa.float64()),  # +inf: until the run ends
    ]
)
# Classes a closure shuts out: every class SUMO knows that vehicles of ours may have.
CLOSED_CLASSES = (
    "passenger",
    "delivery",
    "truck",
    "trailer",
    "bus",
    "coach",
    "motorcycle",
    "moped",
    "taxi",
    "emergency",
    "evehicle",
)


@dataclass(frozen=True)
class Closure:
    """One `[[closure]]` table: a lane or an edge closed from begin_s to end_s (None: the
    end of the run)."""

    lane: str = ""
    edge: str = ""
    begin_s: float = 0.0
    end_s: float | None = None

    def __post_init__(self) -> None:
        require(bool(self.lane) != bool(self.edge), "lane", self.lane, "or edge: give exactly one")
        require(self.begin_s >= 0, "begin_s", self.begin_s, "must be >= 0")
        if self.end_s is not None:
            require(
                isinstance(self.end_s, int | float)
                and not isinstance(self.end_s, bool)
                and math.isfinite(self.end_s)
                and self.end_s > self.begin_s,
                "end_s",
                self.end_s,
                f"must be a number > begin_s ({self.begin_s})",
            )

    @property
    def kind(self) -> str:
        return "lane" if self.lane else "edge"

    @property
    def target(self) -> str:
        return self.lane or self.edge

    @property
    def until_s(self) -> float:
        return math.inf if self.end_s is None else float(self.end_s)


def closure_lanes(graph: LaneGraph, closure: Closure, where: str = "") -> tuple[str, ...]:
    """The lanes a closure shuts; ConfigError naming `where` for an unknown or internal id."""
    if closure.lane:
        lane = graph.lanes.get(closure.lane)
        if lane is None or lane.is_internal:
            raise ConfigError(
                f"{where}: closure.lane: {closure.lane!r} is no lane of {graph.net_path}"
            )
        return (closure.lane,)
    edge = graph.edges.get(closure.edge)
    if edge is None or edge.is_special:
        raise ConfigError(f"{where}: closure.edge: {closure.edge!r} is no edge of {graph.net_path}")
    return edge.lane_ids


def closures_table(graph: LaneGraph, closures: Sequence[Closure], where: str = "") -> pa.Table:
    """CLOSURE_SCHEMA rows, one per closed lane (validates every closure)."""
    rows = [
        (i, c.kind, c.target, lane, float(c.begin_s), c.until_s)
        for i, c in enumerate(closures)
        for lane in closure_lanes(graph, c, where)
    ]
    columns = {name: [row[i] for row in rows] for i, name in enumerate(CLOSURE_SCHEMA.names)}
    return pa.table(columns, schema=CLOSURE_SCHEMA)


def closed_at(table: Mapping[str, Sequence], times_s: np.ndarray) -> list[frozenset[str]]:
    """The closed lanes at each time: begin_s <= t < end_s, for a closures table as a dict
    of columns (`closures.parquet`.to_pydict())."""
    times = np.asarray(times_s, dtype=np.float64)
    out: list[set[str]] = [set() for _ in times]
    for lane, begin, end in zip(table["lane_id"], table["begin_s"], table["end_s"], strict=True):
        for i in np.flatnonzero((times >= begin - 1e-6) & (times < end - 1e-6)).tolist():
            out[i].add(lane)
    return [frozenset(s) for s in out]


class ClosureSchedule:
    """Applies closures during a libsumo run: call `update(now_s)` after every step.

    `unrouted` records, at every change, how many vehicles are still routed over an edge
    with no open lane after rerouting (they have no way around the closure).
    """

    def __init__(self, graph: LaneGraph, closures: Iterable[Closure]) -> None:
        self.events: list[tuple[float, int, tuple[str, ...]]] = []  # (time, +1/-1, lanes)
        for c in closures:
            lanes = closure_lanes(graph, c)
            self.events.append((float(c.begin_s), 1, lanes))
            if c.end_s is not None:
                self.events.append((float(c.end_s), -1, lanes))
        self.events.sort(key=lambda e: (e[0], -e[1]))
        self.edge_lanes = {e.edge_id: e.lane_ids for e in graph.edges.values()}
        self.closed_count: dict[str, int] = {}  # lane -> closures holding it shut
        self.original: dict[str, list[str]] = {}  # lane -> its own disallowed classes
        self.unrouted: list[tuple[float, int]] = []  # (time, vehicles routed over a closure)

    def update(self, now_s: float) -> None:
        import libsumo

        changed = False
        while self.events and self.events[0][0] <= now_s + 1e-6:
            _, sign, lanes = self.events.pop(0)
            for lane in lanes:
                before = self.closed_count.get(lane, 0)
                self.closed_count[lane] = before + sign
                if before == 0 and sign > 0:
                    self.original[lane] = list(libsumo.lane.getDisallowed(lane))
                    shut = sorted(set(self.original[lane]) | set(CLOSED_CLASSES))
                    libsumo.lane.setDisallowed(lane, shut)
                    changed = True
                elif before == 1 and sign < 0:
                    libsumo.lane.setDisallowed(lane, self.original.pop(lane))
                    changed = True
        if not changed:
            return
        shut_edges = {
            edge
            for edge, lanes in self.edge_lanes.items()
            if lanes and all(self.closed_count.get(lane, 0) > 0 for lane in lanes)
        }
        stuck = 0
        for vid in libsumo.vehicle.getIDList():
            libsumo.vehicle.rerouteTraveltime(vid)
            ahead = libsumo.vehicle.getRoute(vid)[libsumo.vehicle.getRouteIndex(vid) + 1 :]
            stuck += any(edge in shut_edges for edge in ahead)
        self.unrouted.append((round(now_s, 6), stuck))


__all__ = [
    "CLOSED_CLASSES",
    "CLOSURE_SCHEMA",
    "Closure",
    "ClosureSchedule",
    "closed_at",
    "closure_lanes",
    "closures_table",
]
