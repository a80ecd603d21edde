"""Traffic demand as SUMO route files: one flow per (approach, movement).

randomTrips would pick destinations uniformly (about a third of each turn); instead every
movement of every approach is its own flow whose rate is the approach's demand times the
scenario's turn share, so turning proportions are what the scenario says. Arrivals are
Poisson (`period="exp(rate)"`), the vehicle type is drawn from the scenario's mix, and SUMO
routes each flow from its source edge to its sink edge itself. Vehicles enter on a random
lane of the approach and change lanes (over `lanechange_duration_s`) to reach a lane that
serves their movement before the solid-line zone, which gives the dataset lane changes.

Networks that are not shipped (any `.net.xml`) get generic demand: every fringe edge that
leads into the network is a source, and each source sends its flow to up to three sinks
reachable from it, chosen with the run's seed.
"""

from __future__ import annotations

import random
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

from sapi_sumo.config import ConfigError
from sapi_sumo.sumo.intersections import Intersection, find_intersections
from sapi_sumo.sumo.netreader import LaneGraph, read_lane_graph
from sapi_sumo.sumo.scenario import Scenario


@dataclass(frozen=True)
class Flow:
    flow_id: str
    from_edge: str
    to_edge: str
    vehicles_per_hour: float
    approach: str
    movement: str


def shipped_flows(
    scenario: Scenario, net_path: Path, factor: float, junction_id: str | None = None
) -> list[Flow]:
    """Flows for a scenario whose approaches name legs (W, E, ...) of one intersection."""
    intersections = find_intersections(read_lane_graph(net_path))
    if junction_id is not None:
        intersections = [i for i in intersections if i.junction_id == junction_id]
    if len(intersections) != 1:
        raise ConfigError(
            f"{net_path}: expected one intersection for scenario approaches, found {len(intersections)}"
        )
    legs = {leg.name: leg for leg in intersections[0].legs}
    flows = []
    for approach in scenario.approaches:
        leg = legs.get(approach.name)
        if leg is None or leg.source_edge is None or leg.in_edge is None:
            raise ConfigError(
                f"{scenario.source}: approach.{approach.name}: no such leg into the junction "
                f"(legs: {', '.join(sorted(legs))})"
            )
        for movement, share in approach.turns.items():
            if share <= 0:
                continue
            exit_edge = leg.exits_by_movement.get(movement)
            if exit_edge is None:
                raise ConfigError(
                    f"{scenario.source}: approach.{approach.name}.turns.{movement}: "
                    f"the network has no {movement} movement from leg {approach.name}"
                )
            sink = (
                next((lg.sink_edge for lg in legs.values() if lg.exit_edge == exit_edge), None)
                or exit_edge
            )
            flows.append(
                Flow(
                    f"{approach.name}_{movement}",
                    leg.source_edge,
                    sink,
                    approach.vehicles_per_hour * share * factor,
                    approach.name,
                    movement,
                )
            )
    return flows


def generic_flows(
    net_path: Path, vehicles_per_hour: float, seed: int, sinks_per_source: int = 3
) -> list[Flow]:
    """Flows for any network: fringe sources to reachable fringe sinks through intersections."""
    graph = read_lane_graph(net_path)
    intersections: list[Intersection] = find_intersections(graph)
    if not intersections:
        raise ConfigError(f"{net_path}: no junction with three or more legs found")
    edges = [
        e for e in graph.edges.values() if not e.is_special and graph.allows(e.edge_id, "passenger")
    ]
    sources = sorted(
        (e for e in edges if not _has_real_incoming(graph, e)), key=lambda e: e.edge_id
    )
    sinks = sorted((e for e in edges if not _has_real_outgoing(graph, e)), key=lambda e: e.edge_id)
    if not sources or not sinks:
        raise ConfigError(f"{net_path}: no fringe edges to place demand on")
    rng = random.Random(seed)
    flows = []
    for source in sources:
        candidates = [s for s in sinks if s is not source]
        rng.shuffle(candidates)
        reachable = _reachable(graph, source.edge_id, "passenger")
        chosen = [s for s in candidates if s.edge_id in reachable][:sinks_per_source]
        for sink in chosen:
            flows.append(
                Flow(
                    f"{source.edge_id}__{sink.edge_id}",
                    source.edge_id,
                    sink.edge_id,
                    vehicles_per_hour / len(chosen),
                    source.edge_id,
                    "any",
                )
            )
    if not flows:
        raise ConfigError(f"{net_path}: no source edge reaches a sink edge")
    return flows


def _reachable(graph: LaneGraph, start: str, vclass: str) -> set[str]:
    """Edges a `vclass` vehicle can reach from edge `start` (not counting `start` itself)."""
    seen: set[str] = set()
    stack = [start]
    while stack:
        for to_edge, _direction in graph.edges[stack.pop()].outgoing:
            if to_edge not in seen and graph.allows(to_edge, vclass):
                seen.add(to_edge)
                stack.append(to_edge)
    seen.discard(start)
    return seen


def _has_real_incoming(graph: LaneGraph, edge) -> bool:
    """Some edge leads into `edge` other than a U-turn from its own far end."""
    return any(graph.edges[e].from_node != edge.to_node for e in edge.incoming)


def _has_real_outgoing(graph: LaneGraph, edge) -> bool:
    """`edge` leads on to some edge other than a U-turn back to its own start."""
    return any(graph.edges[e].to_node != edge.from_node for e, _ in edge.outgoing)


def write_routes(path: Path, scenario: Scenario, flows: list[Flow], end_s: float) -> None:
    """Write the vehicle-type mix and the flows as a SUMO route file."""
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        "<routes>",
        '    <vTypeDistribution id="mix">',
    ]
    for v in scenario.vehicles:
        lines.append(
            f'        <vType id={quoteattr(v.name)} vClass="{v.vclass}" probability="{v.share:g}" '
            f'length="{v.length_m:g}" width="{v.width_m:g}" maxSpeed="{v.max_speed_mps:g}" '
            f'accel="{v.accel_mps2:g}" decel="{v.decel_mps2:g}" sigma="{v.sigma:g}" '
            f'minGap="{v.min_gap_m:g}" speedDev="0.1"/>'
        )
    lines.append("    </vTypeDistribution>")
    for f in flows:
        if f.vehicles_per_hour <= 0:
            continue
        rate = f.vehicles_per_hour / 3600.0
        lines.append(
            f'    <flow id={quoteattr(f.flow_id)} type="mix" begin="0" end="{end_s:g}" '
            f'from={quoteattr(f.from_edge)} to={quoteattr(f.to_edge)} period="exp({rate:.6f})" '
            'departLane="random" departSpeed="desired" departPos="base"/>'
        )
    lines.append("</routes>")
    path.write_text("\n".join(lines) + "\n")
