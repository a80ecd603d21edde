"""Lane-graph queries: legally reachable areas (LRA) and lane-strip geometry.

LRA (SAPI paper, Sec. III): C = c1 + c2 + c3 + c4 for a vehicle on lane `lane_id` at lane
position `lane_pos_m` (SUMO's position along the lane, metres, 0..lane length):
- c1: the current lane from `behind_m` behind the position (the rasteriser passes the
  vehicle's length: SUMO's position is the front bumper, so c1 starts at the rear and the
  whole vehicle sits on its LRA; a rear still on the previous lane is cut at this lane's
  start, since which lane the vehicle came from is not the current lane's business) to `d_m`
  ahead of it, or to the lane's end;
- c2: lanes reached forward along successors (connection `via` lanes, then their targets)
  within `d_m` of the position, counting SUMO lane lengths; only lanes that allow the vClass;
  the last lane of each path is cut at exactly `d_m`;
- c3: the left / right neighbours on the same edge when the current lane's changeLeft /
  changeRight permits the vClass and the neighbour allows it; never from an internal (':')
  lane. The neighbour is drawn from the same longitudinal position (mapped proportionally
  between lane lengths), with the same `behind_m` piece;
- c4: lanes within `d_m` forward of c3, as c2.

Right of way (the `lra` dataset option, see README "Right of way in the LRA"):
- `blocked`: (from lane, next lane) steps the search may not take. With signals these are
  the connections whose traffic-light link is red for the vehicle at that step
  (`blocked_links`): the LRA ends at the stop line, which in SUMO is the end of the
  approach lane. Link states (SUMO's letters): `r` red, `y` amber and `u` red+amber block;
  `G` priority green, `g` green that must yield (a permissive left), `s` green right arrow
  (stop, then go) and `o`/`O` (signal off: the junction's own priority rules) do not.
  Amber blocks because it orders a stop where one is still possible; a vehicle too close
  to stop shows it in its speed and distance, which the model sees. Each step's search
  uses only that step's states: when the light turns green, the next step's LRA continues
  through the junction. Nothing is carried over between steps.
- `closed`: lanes closed at that step (road closures); a closed lane is in no part of the
  LRA, not even c1, and nothing is reached through it (a vehicle on a closed lane keeps
  only its neighbours, c3/c4). `closed_lanes` adds the internal lanes that lead only into
  closed lanes, so a closed exit also closes the turn into it.
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from functools import cache

import numpy as np

from sapi_sumo.scene.lane_boundaries import boundary_polygon
from sapi_sumo.sumo.netreader import Lane, LaneGraph

BEHIND_M = 5.0  # c1/c3 start this far behind the position when no vehicle length is given
Segment = tuple[str, float, float]  # (lane_id, s_start_m, s_end_m) in SUMO lane positions
Step = tuple[str, str]  # (from lane, next lane: a connection's via lane, else its target)
BLOCKING_STATES = frozenset("ryu")  # SUMO link states that stop the LRA at the stop line
NO_STEPS: frozenset[Step] = frozenset()
NO_LANES: frozenset[str] = frozenset()


def reachable_segments(
    graph: LaneGraph,
    lane_id: str,
    lane_pos_m: float,
    vclass: str,
    d_m: float = 100.0,
    behind_m: float = BEHIND_M,
    *,
    blocked: frozenset[Step] = NO_STEPS,
    closed: frozenset[str] = NO_LANES,
) -> list[Segment]:
    """Legally reachable lane segments (c1..c4, see module doc), merged per lane.

    blocked: steps (from lane, next lane) not taken (red links); closed: lanes left out.
    Returns (lane_id, s_start_m, s_end_m) tuples, s in SUMO lane positions (metres), the
    current lane first. Raises ValueError for a lane id that is not in the network.
    """
    lane = graph.lanes.get(lane_id)
    if lane is None:
        raise ValueError(f"lane {lane_id!r} not in network {graph.net_path}")
    pos_m = min(max(float(lane_pos_m), 0.0), lane.length_m)
    intervals: dict[str, list[tuple[float, float]]] = {}
    best_remaining: dict[str, float] = {}
    search = (graph, vclass, d_m, behind_m, blocked, closed, intervals, best_remaining)
    if lane_id not in closed:
        _add_run(lane, pos_m, *search)
    if not lane.is_internal:
        for to_left, nb_id in ((True, lane.left_id), (False, lane.right_id)):
            if nb_id is None or not lane.may_change(vclass, to_left):
                continue
            neighbour = graph.lanes[nb_id]
            if not neighbour.allows(vclass) or nb_id in closed:
                continue
            ratio = neighbour.length_m / lane.length_m if lane.length_m > 0 else 0.0
            _add_run(neighbour, pos_m * ratio, *search)
    return [(lid, s0, s1) for lid, spans in intervals.items() for s0, s1 in _merge(spans)]


def _add_run(
    lane: Lane,
    pos_m: float,
    graph: LaneGraph,
    vclass: str,
    d_m: float,
    behind_m: float,
    blocked: frozenset[Step],
    closed: frozenset[str],
    intervals: dict[str, list[tuple[float, float]]],
    best_remaining: dict[str, float],
) -> None:
    """Add the lane from pos - behind to pos + d, then everything within d forward of pos."""
    end_m = min(lane.length_m, pos_m + d_m)
    intervals.setdefault(lane.lane_id, []).append((max(0.0, pos_m - behind_m), end_m))
    stack = [(lane, d_m - (lane.length_m - pos_m))]
    while stack:
        current, remaining_m = stack.pop()
        if remaining_m <= 0.0:
            continue
        for succ_id in current.successors:
            succ = graph.lanes[succ_id]
            if not succ.allows(vclass) or best_remaining.get(succ_id, 0.0) >= remaining_m:
                continue
            if succ_id in closed or (current.lane_id, succ_id) in blocked:
                continue
            best_remaining[succ_id] = remaining_m
            intervals.setdefault(succ_id, []).append((0.0, min(succ.length_m, remaining_m)))
            stack.append((succ, remaining_m - succ.length_m))


@cache
def signal_steps(graph: LaneGraph) -> dict[Step, tuple[str, int]]:
    """Every step into a traffic-light-controlled connection -> (tls id, link index)."""
    out: dict[Step, tuple[str, int]] = {}
    for c in graph.connections:
        if c.tls_id is not None and c.link_index is not None:
            out[(c.from_lane, c.via_lane or c.to_lane)] = (c.tls_id, c.link_index)
    return out


def link_state(states: Mapping[str, str], link: tuple[str, int]) -> str:
    """SUMO's state letter of one link (tls id, index); "O" (off) when it is not known."""
    state = states.get(link[0], "")
    return state[link[1]] if link[1] < len(state) else "O"


def blocked_links(graph: LaneGraph, states: Mapping[str, str]) -> frozenset[Step]:
    """The steps whose link is red (r, y, u) under `states` (tls id -> state string)."""
    if not states:
        return NO_STEPS
    return frozenset(
        step
        for step, link in signal_steps(graph).items()
        if link_state(states, link) in BLOCKING_STATES
    )


def closed_lanes(graph: LaneGraph, lane_ids: Iterable[str]) -> frozenset[str]:
    """`lane_ids` plus every internal lane whose successors are all closed (fixpoint)."""
    closed = set(lane_ids)
    if not closed:
        return NO_LANES
    changed = True
    while changed:
        changed = False
        for lane in graph.lanes.values():
            if (
                lane.is_internal
                and lane.lane_id not in closed
                and lane.successors
                and all(s in closed for s in lane.successors)
            ):
                closed.add(lane.lane_id)
                changed = True
    return frozenset(closed)


def _merge(spans: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Union of closed intervals, sorted."""
    merged: list[tuple[float, float]] = []
    for s0, s1 in sorted(spans):
        if merged and s0 <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(merged[-1][1], s1))
        else:
            merged.append((s0, s1))
    return merged


@dataclass(frozen=True)
class LaneGeometry:
    """Precomputed centre-line geometry of one lane (world metres).

    points: the shape without repeated vertices (P >= 2); cum_m: distance along it (P,);
    normals: unit left normal of each of the P - 1 pieces; mitres: per vertex, the offset of a
    unit half-width (segment normals at the ends, mitred and limited to 2 in between);
    shape_per_lane_m: shape length / SUMO lane length, mapping lane positions onto the shape.
    """

    points: tuple[tuple[float, float], ...]
    cum_m: tuple[float, ...]
    normals: tuple[tuple[float, float], ...]
    mitres: tuple[tuple[float, float], ...]
    shape_per_lane_m: float


@cache
def lane_geometry(lane: Lane) -> LaneGeometry | None:
    """Geometry of `lane` (cached per lane object); None if its shape has no length."""
    points: list[tuple[float, float]] = []
    for x, y in lane.shape_xy_m.tolist():
        if not points or abs(x - points[-1][0]) > 1e-9 or abs(y - points[-1][1]) > 1e-9:
            points.append((x, y))
    if len(points) < 2:
        return None
    cum, normals = [0.0], []
    for (x0, y0), (x1, y1) in zip(points[:-1], points[1:], strict=True):
        length = math.hypot(x1 - x0, y1 - y0)
        cum.append(cum[-1] + length)
        normals.append((-(y1 - y0) / length, (x1 - x0) / length))
    mitres = [normals[0]]
    for (ax, ay), (bx, by) in zip(normals[:-1], normals[1:], strict=True):
        mx, my = ax + bx, ay + by
        norm = math.hypot(mx, my)
        if norm < 1e-9:  # a full reversal: no sensible mitre
            mitres.append((bx, by))
            continue
        factor = 1.0 / (norm * max(norm / 2.0, 0.5))  # unit mitre / cos(half angle), <= 2
        mitres.append((mx * factor, my * factor))
    mitres.append(normals[-1])
    ratio = cum[-1] / lane.length_m if lane.length_m > 0 else 0.0
    return LaneGeometry(tuple(points), tuple(cum), tuple(normals), tuple(mitres), ratio)


def segment_polygon(
    lane: Lane, s_start_m: float, s_end_m: float, inset_m: float = 0.0
) -> np.ndarray:
    """World polygon (P, 2) of the lane's strip (its width) between two lane positions.

    Positions are SUMO lane positions, mapped onto the shape proportionally to its length.
    The strip is the centre line offset by +-width/2 (mitred at bends), left side forward
    then right side back; a lane with painted boundaries (an Argoverse 2 map) follows them
    instead (`boundary_polygon`). inset_m shrinks it on all sides (ends and half-width), which a
    rasteriser that fills every touched pixel uses to undo its half-pixel growth. Returns an
    empty (0, 2) array for a degenerate piece.
    """
    if lane.left_boundary_xy_m is not None:
        return boundary_polygon(lane, s_start_m, s_end_m, inset_m)
    geom = lane_geometry(lane)
    if geom is None or s_end_m <= s_start_m:
        return np.zeros((0, 2))
    cum, pts = geom.cum_m, geom.points
    t0 = max(s_start_m * geom.shape_per_lane_m, 0.0) + inset_m
    t1 = min(s_end_m * geom.shape_per_lane_m, cum[-1]) - inset_m
    if t1 - t0 <= 1e-9:
        return np.zeros((0, 2))
    last = len(cum) - 2  # index of the last piece
    i0 = min(bisect_right(cum, t0) - 1, last)  # piece holding t0
    i1 = max(min(bisect_left(cum, t1) - 1, last), 0)  # piece holding t1
    centre = [_along(geom, i0, t0), *pts[i0 + 1 : i1 + 1], _along(geom, i1, t1)]
    offsets = [geom.normals[i0], *geom.mitres[i0 + 1 : i1 + 1], geom.normals[i1]]
    half = max(lane.width_m / 2.0 - inset_m, 1e-3)
    left = [
        (cx + ox * half, cy + oy * half) for (cx, cy), (ox, oy) in zip(centre, offsets, strict=True)
    ]
    right = [
        (cx - ox * half, cy - oy * half) for (cx, cy), (ox, oy) in zip(centre, offsets, strict=True)
    ]
    return np.array(left + right[::-1], dtype=np.float64)


def reaches_map_edge(graph: LaneGraph, segments: Iterable[Segment]) -> bool:
    """Whether an LRA (`reachable_segments`) runs into the edge of the map: one of its lanes
    is taken to its end and has no successor at all, so the search stopped before d. (On a
    cropped map, Argoverse 2's, that is where the crop cut the road; nothing in the search
    itself changes.)"""
    for lane_id, _, s_end in segments:
        lane = graph.lanes[lane_id]
        if not lane.successors and s_end >= lane.length_m - 1e-6:
            return True
    return False


def _along(geom: LaneGeometry, piece: int, t_m: float) -> tuple[float, float]:
    """Point at shape distance t_m, on piece `piece`."""
    (x0, y0), (x1, y1) = geom.points[piece], geom.points[piece + 1]
    frac = (t_m - geom.cum_m[piece]) / (geom.cum_m[piece + 1] - geom.cum_m[piece])
    return (x0 + (x1 - x0) * frac, y0 + (y1 - y0) * frac)
