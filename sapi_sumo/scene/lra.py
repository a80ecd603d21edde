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
  of every signalised connection the static LRA takes (SIGNAL_VALUES; 0 where off).
Closed lanes are left out of channel 0 in every mode (a closure changes the map itself).

Cache: the static LRA of (lane, position quantised to `pos_step_m`, vClass, behind
quantised) is one world-vertex array. With signals or closures the key adds the state
letters of the signalised links out of the static LRA's lanes, and the closed lanes among
them: blocking a link or closing a lane only removes lanes from the static LRA, so no other
link or lane can change the result. `cache=False` computes afresh (identical pixels).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from sapi_sumo.scene.lanegraph import (
    BLOCKING_STATES,
    NO_LANES,
    Segment,
    Step,
    closed_lanes,
    link_state,
    reachable_segments,
    segment_polygon,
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


@dataclass(frozen=True)
class _StaticInfo:
    """What the right-of-way key of one static LRA needs: its lanes, and the signalised
    steps out of them with their (tls id, link index)."""

    lanes: frozenset[str]
    links: tuple[tuple[Step, tuple[str, int]], ...]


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
        self._info_cache: dict[Key, _StaticInfo] = {}
        self._edit_cache: dict[tuple, tuple[LraPolygons, SignalPolygons]] = {}
        self._closed_cache: dict[frozenset[str], frozenset[str]] = {}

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
        uses_signals = self.mode != "static" and bool(signal_states)
        if not uses_signals and not closed:  # no light in force and nothing closed
            return self._static(key), NO_SIGNAL
        states = signal_states if uses_signals and signal_states is not None else {}
        if not self.cache:
            return self._compute(key, states, closed, signal_steps(self.graph))
        info = self._info_cache.get(key)
        if info is None:
            info = self._static_info(key)
            self._store(self._info_cache, key, info)
        letters = "".join(link_state(states, link) for _, link in info.links) if states else ""
        edit_key = (key, letters, closed & info.lanes)
        hit = self._edit_cache.get(edit_key)
        if hit is None:
            hit = self._compute(key, states, edit_key[2], dict(info.links))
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

    def _static(self, key: Key) -> LraPolygons:
        if self.cache:
            hit = self._static_cache.get(key)
            if hit is not None:
                return hit
        result = self._strips(self._segments(key))[:2]
        if self.cache:
            self._store(self._static_cache, key, result)
        return result

    def _static_info(self, key: Key) -> _StaticInfo:
        lanes = frozenset(lane for lane, _, _ in self._segments(key))
        links = tuple(
            (step, link) for step, link in signal_steps(self.graph).items() if step[0] in lanes
        )
        return _StaticInfo(lanes, links)

    def _compute(
        self,
        key: Key,
        states: Mapping[str, str],
        closed: frozenset[str],
        links: Mapping[Step, tuple[str, int]],
    ) -> tuple[LraPolygons, SignalPolygons]:
        """Both channels afresh, looking only at the signalised steps `links`."""
        static = self._segments(key, closed=closed)
        channel0 = static
        if self.mode == "signal" and states:
            blocked = frozenset(
                step for step, link in links.items() if link_state(states, link) in BLOCKING_STATES
            )
            channel0 = self._segments(key, blocked, closed) if blocked else static
        signal = NO_SIGNAL
        if self.mode == "signal_channel" and states:
            pieces = {lane: (s0, s1) for lane, s0, s1 in static}
            painted = sorted(
                (SIGNAL_VALUES[letter], b, *pieces[b])
                for (a, b), link in links.items()
                if a in pieces
                and b in pieces
                and (letter := link_state(states, link)) in SIGNAL_VALUES
            )
            signal = self._strips([(lane, s0, s1) for _, lane, s0, s1 in painted], painted)
        return self._strips(channel0)[:2], signal

    def _strips(self, segments: list[Segment], painted: list | None = None) -> SignalPolygons:
        """World strip polygons of lane segments, stacked, with each one's value (from
        `painted`, else 255). Pieces too small to draw are dropped."""
        polygons, values = [], []
        for i, (seg_lane, s0, s1) in enumerate(segments):
            lane = self.graph.lanes[seg_lane]
            if s0 <= 0.0 and s1 >= lane.length_m:
                poly = self.lane_strips[seg_lane]
            else:
                poly = segment_polygon(lane, s0, s1, self.inset_m)
            if len(poly) >= 3:
                polygons.append(poly)
                values.append(painted[i][0] if painted is not None else 255)
        if not polygons:
            return NO_SIGNAL
        ends = np.cumsum([len(p) for p in polygons]).tolist()
        return np.vstack(polygons), tuple(zip([0] + ends[:-1], ends, strict=True)), tuple(values)


__all__ = ["LRA_MODES", "NO_SIGNAL", "SIGNAL_VALUES", "LraCache", "LraPolygons", "SignalPolygons"]
