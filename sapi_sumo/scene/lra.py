"""The LRA of one target as world polygons, with right of way (signals, closures), cached.

`LraCache.polygons(lane, position, vClass, length, signal_states, closed)` returns the
polygons of channel 0 (the legally reachable areas) and, with `mode = "signal_channel"`, of
channel 2 (the signal state on the connections the LRA crosses), in world metres; the
rasteriser maps them to pixels. The search itself is `lanegraph.reachable_segments`.

Modes (the dataset's `lra` option):
- "static": the paper's LRA from the map alone; signal states are ignored.
- "signal": a connection whose link is red (`r`), amber (`y`) or red+amber (`u`) at this
  step is not entered: the LRA ends at its stop line (see lanegraph's docstring).
- "signal_channel": channel 0 static; channel 2 paints, over the same lane pieces, the state
  of every signalised connection the static LRA takes (SIGNAL_VALUES; 0 where off). What is
  painted is the step a light governs, from the approach lane into the connection's FIRST
  internal lane (`signal_steps`): the stretch from the stop line into the junction. So
  (1) the internal lanes after it are 0 in channel 2 while channel 0 has them: a left turn
  past its mid-junction waiting point (SUMO's internal junction, where it yields to
  oncoming traffic rather than to the light) is not painted; and (2) a vehicle already on
  an internal lane, past the stop line, gets no channel 2 at all, even on its own amber
  connection: the light no longer orders it, exactly as "signal" never cuts its LRA.
  Settled as implemented (issue 26): the independent check matched these bytes, and the
  rule says "where the light applies"; painting the whole turn would change every
  signal_channel dataset for no stated gain. tests/test_raster_rules.py pins both points.
Closed lanes are left out of channel 0 in every mode (a closure changes the map itself).

Cache: the static LRA of (lane, position quantised to `pos_step_m`, vClass, behind
quantised) is one world-vertex array (and its segments, kept for the signal modes). With
signals or closures the key adds what of the step's right of way the polygons depend on:
the blocked steps ("signal") or every state letter ("signal_channel"), and the closed lanes.
Blocking a link or closing a lane only removes lanes from the static LRA, so steps and
lanes it never reaches change nothing: the whole step's sets give the same polygons as the
target's own, and cost one summary per step instead of one per target. `cache=False`
computes afresh (identical pixels).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from itertools import chain

import numpy as np

from sapi_sumo.scene.lanegraph import (
    NO_LANES,
    Segment,
    Step,
    blocked_links,
    closed_lanes,
    link_state,
    reachable_segments,
    segment_points,
    signal_steps,
)
from sapi_sumo.sumo.netreader import LaneGraph

LRA_MODES = ("static", "signal", "signal_channel")
SIGNAL_VALUES = {"r": 64, "u": 96, "y": 128, "s": 160, "g": 192, "G": 255}
"""Channel 2's value per SUMO link state; `o`/`O` (off) and unknown letters are not drawn."""
# One target's polygons in world metres: vertices (M, 2), each polygon's (start, end) rows
LraPolygons = tuple[np.ndarray, tuple[tuple[int, int], ...]]
# Channel 2: polygons as LraPolygons plus each polygon's value (ascending: max wins)
SignalPolygons = tuple[np.ndarray, tuple[tuple[int, int], ...], tuple[int, ...]]
NO_SIGNAL: SignalPolygons = (np.zeros((0, 2)), (), ())
NO_LRA: LraPolygons = (np.zeros((0, 2)), ())
Key = tuple[str, int, str, int]  # lane, quantised position, vClass, quantised behind


class LraCache:
    """Channel 0 (and 2) polygons per target; see the module docstring."""

    def __init__(
        self,
        graph: LaneGraph,
        lane_strips: Mapping[str, np.ndarray],
        *,
        mode: str = "static",
        d_m: float = 100.0,
        pos_step_m: float = 0.5,
        behind_m: float | None = None,
        inset_m: float = 0.0,
        cache: bool = True,
        max_entries: int = 200_000,
    ) -> None:
        if mode not in LRA_MODES:
            raise ValueError(f"lra must be one of {LRA_MODES}, got {mode!r}")
        self.graph, self.lane_strips, self.mode = graph, lane_strips, mode
        self.d_m, self.pos_step_m, self.behind_m = d_m, pos_step_m, behind_m
        self.inset_m, self.cache, self.max_entries = inset_m, cache, max_entries
        self._static_cache: dict[Key, LraPolygons] = {}
        self._segments_cache: dict[Key, list[Segment]] = {}  # the static LRA's segments
        self._edit_cache: dict[tuple, tuple[LraPolygons, SignalPolygons]] = {}
        self._closed_cache: dict[frozenset[str], frozenset[str]] = {}
        # whole-lane strips as vertex pairs, the form `_strips` gathers
        self._full_points = {k: list(map(tuple, v.tolist())) for k, v in lane_strips.items()}

    def closed(self, lane_ids: Iterable[str]) -> frozenset[str]:
        """Closed lane ids plus the internal lanes that lead only into them (cached)."""
        raw = frozenset(lane_ids)
        if not raw:
            return NO_LANES
        hit = self._closed_cache.get(raw)
        if hit is None:
            hit = self._closed_cache[raw] = closed_lanes(self.graph, raw)
        return hit

    def key(self, lane_id: str, lane_pos_m: float, vclass: str, length_m: float) -> Key:
        """The cache key of one target (positions quantised to `pos_step_m`)."""
        step = self.pos_step_m
        behind = self.behind_m if self.behind_m is not None else float(length_m)
        return (lane_id, int(round(float(lane_pos_m) / step)), vclass, int(round(behind / step)))

    def polygons(
        self,
        lane_id: str,
        lane_pos_m: float,
        vclass: str,
        length_m: float,
        signal_states: Mapping[str, str] | None = None,
        closed: frozenset[str] = NO_LANES,
    ) -> tuple[LraPolygons, SignalPolygons]:
        """(channel 0, channel 2) polygons of one target.

        lane_pos_m: SUMO's lane position of the front bumper; length_m: the target's length
        (c1 starts that far behind, unless `behind_m` is fixed); signal_states: tls id ->
        SUMO state string at this step, or None (no signal information); closed: closed
        lanes as `closed()` returns them. An empty lane id (a target on no mapped lane of an
        imported map) has no LRA.
        """
        if not lane_id:  # a target on no mapped lane (imported real data): no LRA
            return NO_LRA, NO_SIGNAL
        key = self.key(lane_id, lane_pos_m, vclass, length_m)
        return self._lookup(key, *self._right_of_way(signal_states, closed))

    def polygons_many(
        self,
        lane_ids: Sequence[str],
        lane_pos_m: np.ndarray,
        vclass: Sequence[str],
        length_m: np.ndarray,
        signal_states: Mapping[str, str] | None = None,
        closed: frozenset[str] = NO_LANES,
    ) -> list[tuple[LraPolygons, SignalPolygons]]:
        """`polygons` of several targets of one step (inputs (K,)): their keys quantised in
        one pass, the step's right of way summarised once."""
        step = self.pos_step_m
        pos_q = np.round(np.asarray(lane_pos_m, dtype=np.float64) / step).astype(np.int64)
        if self.behind_m is not None:
            behind_q = [int(round(self.behind_m / step))] * len(lane_ids)
        else:
            behind = np.round(np.asarray(length_m, dtype=np.float64) / step)
            behind_q = behind.astype(np.int64).tolist()
        keys = zip(lane_ids, pos_q.tolist(), vclass, behind_q, strict=True)
        states, closed, token = self._right_of_way(signal_states, closed)
        if self.cache and not states and not closed:  # the common case, inlined
            cache, out = self._static_cache, []
            for key in keys:
                hit = cache.get(key) if key[0] else NO_LRA  # no lane (imported data): no LRA
                out.append((hit if hit is not None else self._static(key), NO_SIGNAL))
            return out
        return [
            self._lookup(key, states, closed, token) if key[0] else (NO_LRA, NO_SIGNAL)
            for key in keys
        ]

    def _right_of_way(
        self, signal_states: Mapping[str, str] | None, closed: frozenset[str]
    ) -> tuple[Mapping[str, str], frozenset[str], tuple]:
        """(the states in force, closed lanes, what of them the polygons depend on).

        States are in force in the signal modes only. The token keys the cache: for
        "signal" the blocked steps and the closed lanes (a light turning from G to g
        changes nothing), for "signal_channel" every state letter (they paint channel 2).
        Steps and lanes the static LRA never reaches change nothing either, so the whole
        step's sets may stand in for the target's own: the polygons are the same.
        """
        states = signal_states if self.mode != "static" and signal_states else {}
        if self.mode == "signal":
            return states, closed, (blocked_links(self.graph, states), closed)
        return states, closed, (tuple(sorted(states.items())), closed)

    def _lookup(
        self, key: Key, states: Mapping[str, str], closed: frozenset[str], token: tuple
    ) -> tuple[LraPolygons, SignalPolygons]:
        if not states and not closed:  # no light in force and nothing closed
            return self._static(key), NO_SIGNAL
        if not self.cache:
            return self._compute(key, states, closed)
        edit_key = (key, token)
        hit = self._edit_cache.get(edit_key)
        if hit is None:
            hit = self._compute(key, states, closed)
            self._store(self._edit_cache, edit_key, hit)
        return hit

    def crossed_links(
        self, lane_id: str, lane_pos_m: float, vclass: str, length_m: float
    ) -> list[tuple[str, int]]:
        """The signalised links (tls id, index) whose connection the static LRA enters."""
        key = self.key(lane_id, lane_pos_m, vclass, length_m)
        lanes = {lane for lane, _, _ in self._segments(key)}
        return [
            link for (a, b), link in signal_steps(self.graph).items() if a in lanes and b in lanes
        ]

    def _store(self, cache: dict, key, value) -> None:
        if len(cache) >= self.max_entries:
            cache.clear()
        cache[key] = value

    def _segments(
        self,
        key: Key,
        blocked: frozenset[Step] = frozenset(),
        closed: frozenset[str] = NO_LANES,
    ) -> list[Segment]:
        lane_id, pos_q, vclass, behind_q = key
        step = self.pos_step_m
        return reachable_segments(
            self.graph, lane_id, pos_q * step, vclass, self.d_m, behind_q * step,
            blocked=blocked, closed=closed,
        )  # fmt: skip

    def _static_segments(self, key: Key) -> list[Segment]:
        """The static LRA's segments (cached when the cache is on)."""
        hit = self._segments_cache.get(key) if self.cache else None
        if hit is None:
            hit = self._segments(key)
            if self.cache:
                self._store(self._segments_cache, key, hit)
        return hit

    def _static(self, key: Key) -> LraPolygons:
        if self.cache:
            hit = self._static_cache.get(key)
            if hit is not None:
                return hit
        result = self._strips(self._static_segments(key))[:2]
        if self.cache:
            self._store(self._static_cache, key, result)
        return result

    def _compute(
        self, key: Key, states: Mapping[str, str], closed: frozenset[str]
    ) -> tuple[LraPolygons, SignalPolygons]:
        """Both channels under this step's states and closures."""
        static = self._segments(key, closed=closed) if closed else self._static_segments(key)
        channel0 = static
        if self.mode == "signal" and states:
            blocked = blocked_links(self.graph, states)
            channel0 = self._segments(key, blocked, closed) if blocked else static
        signal = NO_SIGNAL
        if self.mode == "signal_channel" and states:
            pieces = {lane: (s0, s1) for lane, s0, s1 in static}
            painted = sorted(
                (SIGNAL_VALUES[letter], b, *pieces[b])
                for (a, b), link in signal_steps(self.graph).items()
                if a in pieces
                and b in pieces
                and (letter := link_state(states, link)) in SIGNAL_VALUES
            )
            signal = self._strips([(lane, s0, s1) for _, lane, s0, s1 in painted], painted)
        if channel0 is static and not closed:  # the static LRA's own polygons (cached)
            return self._static(key), signal
        return self._strips(channel0)[:2], signal

    def _strips(self, segments: list[Segment], painted: list | None = None) -> SignalPolygons:
        """World strip polygons of lane segments, stacked, with each one's value (from
        `painted`, else 255). Pieces too small to draw are dropped. The vertices are
        gathered as Python pairs and become one array at the end (one conversion per LRA)."""
        lanes, full = self.graph.lanes, self._full_points
        points: list[tuple[float, float]] = []
        bounds: list[tuple[int, int]] = []
        values: list[int] = []
        for i, (seg_lane, s0, s1) in enumerate(segments):
            lane = lanes[seg_lane]
            if s0 <= 0.0 and s1 >= lane.length_m:
                piece = full[seg_lane]
            else:
                piece = segment_points(lane, s0, s1, self.inset_m)
            if len(piece) >= 3:
                start = len(points)
                points += piece
                bounds.append((start, len(points)))
                values.append(painted[i][0] if painted is not None else 255)
        if not points:
            return NO_SIGNAL
        verts = np.fromiter(chain.from_iterable(points), np.float64, 2 * len(points))
        return verts.reshape(-1, 2), tuple(bounds), tuple(values)


__all__ = ["LRA_MODES", "NO_SIGNAL", "SIGNAL_VALUES", "LraCache", "LraPolygons", "SignalPolygons"]
