"""Signal programmes: fixed-time or actuated plans for any traffic light, as SUMO tlLogic XML.

A scenario's `[signal]` table (`SignalPlan`) replaces netconvert's programme of every traffic
light of the network; `programme_xml(graph, plan)` writes the additional file the runner
loads with `-a` (the last programme loaded is the one in force). It works for any junction
from its controlled links alone (`controlled_links`: per link index the approach, its
heading and the movement), so generated networks can use it too:

    links = controlled_links(graph, "C")
    phases = plan_phases(links, SignalPlan(kind="fixed", cycle_s=80, left="protected"))

Stages. Approaches (incoming edges) are ordered clockwise from north by where they come
from, and each is paired with the approach whose heading is opposite (within 45 degrees):
a stage is such a pair, or one approach alone. Stage order follows the first approach in
that order: a four-leg junction runs N-S then E-W, a T (W, E, S) E-W then S. `splits` gives
each stage's share of the green time, in that order (default: equal shares).

Within a stage (SUMO link states: G priority green, g green that yields, y amber, r red):
- through and right turns are `G`;
- a left turn (or U-turn) facing an opposite approach is `g` (yields to it) with
  left = "permissive" or "protected_permissive", `r` with "protected"; a left without an
  opposite approach is `G`;
- with "protected" and "protected_permissive" a left phase of `left_green_s` follows where
  the opposed lefts are `G`; an approach whose opposite has no left keeps its through
  green (as netconvert does at a T), the others stop.
Every change from green to red goes through `yellow_s` of amber (and `all_red_s` of red for
the links that stop). Fixed time: the green phases share `cycle_s` minus the amber, all-red
and left phases by `splits`. Actuated (`kind = "actuated"`, SUMO's detectors placed
automatically): the same phases with `min_green_s`..`max_green_s` on through greens and
min(min_green_s, left_green_s)..2 * left_green_s on left greens; the fixed-time durations
are the starting values.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from xml.sax.saxutils import quoteattr

from sapi_sumo.config import ConfigError, require
from sapi_sumo.sumo.netreader import LaneGraph

PROGRAMME_ID = "sapi"
KINDS = ("fixed", "actuated")
LEFT_MODES = ("permissive", "protected", "protected_permissive")
_TURNS = {"l": "left", "L": "left", "t": "left", "r": "right", "R": "right"}
_OPPOSITE_RAD = math.radians(45.0)


@dataclass(frozen=True)
class SignalPlan:
    """The `[signal]` table of a scenario (see the module docstring)."""

    kind: str = "fixed"
    cycle_s: float = 90.0
    splits: tuple[float, ...] = ()  # share of green per stage, stage order; () = equal
    left: str = "protected_permissive"
    left_green_s: float = 6.0
    yellow_s: float = 3.0
    all_red_s: float = 0.0
    min_green_s: float = 5.0
    max_green_s: float = 60.0
    offset_s: float = 0.0

    def __post_init__(self) -> None:
        require(self.kind in KINDS, "kind", self.kind, f"must be one of {KINDS}")
        require(self.left in LEFT_MODES, "left", self.left, f"must be one of {LEFT_MODES}")
        for key in ("cycle_s", "yellow_s", "min_green_s", "max_green_s", "left_green_s"):
            require(getattr(self, key) > 0, key, getattr(self, key), "must be > 0")
        for key in ("all_red_s", "offset_s"):
            require(getattr(self, key) >= 0, key, getattr(self, key), "must be >= 0")
        require(
            self.max_green_s >= self.min_green_s,
            "max_green_s",
            self.max_green_s,
            f"must be >= min_green_s ({self.min_green_s})",
        )
        require(
            all(
                isinstance(v, int | float) and not isinstance(v, bool) and v > 0
                for v in self.splits
            )
            and (not self.splits or abs(sum(self.splits) - 1.0) <= 1e-6),
            "splits",
            list(self.splits),
            "must be shares > 0 summing to 1 (one per stage)",
        )


@dataclass(frozen=True)
class ControlledLink:
    """One link of a traffic light: its index in the state string, its approach (incoming
    edge), the approach's heading into the junction (math angle, rad) and the movement
    (left, straight or right; U-turns count as left)."""

    link_index: int
    approach: str
    heading_rad: float
    movement: str


@dataclass(frozen=True)
class Phase:
    state: str
    duration_s: float
    min_s: float | None = None  # actuated phases only
    max_s: float | None = None


def traffic_lights(graph: LaneGraph) -> list[str]:
    """Ids of the traffic lights that control some connection, in file order."""
    return list(dict.fromkeys(c.tls_id for c in graph.connections if c.tls_id is not None))


def controlled_links(graph: LaneGraph, tls_id: str) -> list[ControlledLink]:
    """The links of `tls_id` by index (a link shared by several connections counts once)."""
    links: dict[int, ControlledLink] = {}
    for c in graph.connections:
        if c.tls_id != tls_id or c.link_index is None or c.link_index in links:
            continue
        lane = graph.lanes[c.from_lane]
        (x0, y0), (x1, y1) = lane.shape_xy_m[-2], lane.shape_xy_m[-1]
        links[c.link_index] = ControlledLink(
            c.link_index,
            lane.edge_id,
            math.atan2(y1 - y0, x1 - x0),
            _TURNS.get(c.direction, "straight"),
        )
    return [links[i] for i in sorted(links)]


def _clockwise_from_north(heading_rad: float) -> float:
    """Compass bearing (rad, clockwise from north) of where an approach comes from."""
    come_from = heading_rad + math.pi
    return (math.pi / 2 - come_from) % (2 * math.pi)


def _angle_diff(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def stages(links: Sequence[ControlledLink]) -> list[tuple[str, ...]]:
    """Approaches grouped into stages (opposite pairs or single approaches), in order."""
    heading = {link.approach: link.heading_rad for link in links}
    order = sorted(heading, key=lambda a: (_clockwise_from_north(heading[a]), a))
    out: list[tuple[str, ...]] = []
    taken: set[str] = set()
    for approach in order:
        if approach in taken:
            continue
        taken.add(approach)
        rivals = [
            (abs(_angle_diff(heading[approach], heading[b]) - math.pi), b)
            for b in order
            if b not in taken
            and abs(_angle_diff(heading[approach], heading[b]) - math.pi) < _OPPOSITE_RAD
        ]
        if rivals:
            partner = min(rivals)[1]
            taken.add(partner)
            out.append((approach, partner))
        else:
            out.append((approach,))
    return out


def _green_phases(links: Sequence[ControlledLink], plan: SignalPlan) -> list[tuple[str, int, bool]]:
    """(state, stage index, is a left phase) of every green phase, in cycle order."""
    n = max(link.link_index for link in links) + 1
    out = []
    for k, stage in enumerate(stages(links)):
        members = [link for link in links if link.approach in stage]
        opposite = {a: next((b for b in stage if b != a), None) for a in stage}
        lefts = {link.approach for link in members if link.movement == "left"}
        opposed = {a for a in lefts if opposite[a] is not None}
        through = ["r"] * n
        for link in members:
            if link.movement != "left":
                through[link.link_index] = "G"
            elif link.approach not in opposed:
                through[link.link_index] = "G"
            else:
                through[link.link_index] = "r" if plan.left == "protected" else "g"
        out.append(("".join(through), k, False))
        if plan.left == "permissive" or not opposed:
            continue
        left = ["r"] * n
        for link in members:
            if link.movement == "left" or opposite[link.approach] not in lefts:
                left[link.link_index] = "G"
        out.append(("".join(left), k, True))
    return out


def _transitions(current: str, following: str, plan: SignalPlan) -> list[Phase]:
    """Amber (and all-red) between two green phases: links that stop go y (then r)."""
    stopping = [a in "Gg" and b not in "Gg" for a, b in zip(current, following, strict=True)]
    if not any(stopping):
        return []
    amber = "".join("y" if s else a for a, s in zip(current, stopping, strict=True))
    out = [Phase(amber, plan.yellow_s)]
    if plan.all_red_s > 0:
        red = "".join("r" if s else a for a, s in zip(current, stopping, strict=True))
        out.append(Phase(red, plan.all_red_s))
    return out


def plan_phases(links: Sequence[ControlledLink], plan: SignalPlan, where: str = "") -> list[Phase]:
    """The phases of one traffic light under `plan`; ConfigError (naming `where` and the
    `[signal]` key) when the splits do not match the stages or a green gets too short."""
    if not links:
        raise ConfigError(f"{where}: signal: the traffic light controls no links")
    greens = _green_phases(links, plan)
    n_stages = len(stages(links))
    if plan.splits and len(plan.splits) != n_stages:
        names = ", ".join("-".join(s) for s in stages(links))
        raise ConfigError(
            f"{where}: signal.splits: {len(plan.splits)} shares for {n_stages} stages ({names})"
        )
    shares = plan.splits or (1.0 / n_stages,) * n_stages
    between = [
        _transitions(state, greens[(i + 1) % len(greens)][0], plan)
        for i, (state, _, _) in enumerate(greens)
    ]
    fixed_s = sum(p.duration_s for t in between for p in t)
    fixed_s += plan.left_green_s * sum(1 for _, _, is_left in greens if is_left)
    green_s = plan.cycle_s - fixed_s
    phases: list[Phase] = []
    for (state, stage, is_left), after in zip(greens, between, strict=True):
        if is_left:
            duration = plan.left_green_s
            bounds = (min(plan.min_green_s, plan.left_green_s), 2 * plan.left_green_s)
        else:
            duration = round(green_s * shares[stage], 1)
            if duration < plan.min_green_s:
                raise ConfigError(
                    f"{where}: signal.cycle_s: {plan.cycle_s:g} s leaves {duration:g} s of green "
                    f"for stage {stage + 1}; at least min_green_s = {plan.min_green_s:g} s needed"
                )
            bounds = (plan.min_green_s, max(plan.max_green_s, duration))
        if plan.kind == "actuated":
            phases.append(Phase(state, duration, *bounds))
        else:
            phases.append(Phase(state, duration))
        phases.extend(after)
    return phases


def programme_xml(graph: LaneGraph, plan: SignalPlan, where: str = "") -> str:
    """An additional file with `plan` as programme PROGRAMME_ID of every traffic light."""
    tls_ids = traffic_lights(graph)
    if not tls_ids:
        raise ConfigError(f"{where}: signal: the network {graph.net_path} has no traffic light")
    kind = "actuated" if plan.kind == "actuated" else "static"
    lines = ["<additional>"]
    for tls in tls_ids:
        lines.append(
            f'    <tlLogic id={quoteattr(tls)} type="{kind}" programID="{PROGRAMME_ID}" '
            f'offset="{plan.offset_s:g}">'
        )
        for phase in plan_phases(controlled_links(graph, tls), plan, where):
            extra = ""
            if phase.min_s is not None and phase.max_s is not None:
                extra = f' minDur="{phase.min_s:g}" maxDur="{phase.max_s:g}"'
            lines.append(
                f'        <phase duration="{phase.duration_s:g}" state="{phase.state}"{extra}/>'
            )
        lines.append("    </tlLogic>")
    lines.append("</additional>")
    return "\n".join(lines) + "\n"


__all__ = [
    "KINDS",
    "LEFT_MODES",
    "PROGRAMME_ID",
    "ControlledLink",
    "Phase",
    "SignalPlan",
    "controlled_links",
    "plan_phases",
    "programme_xml",
    "stages",
    "traffic_lights",
]
