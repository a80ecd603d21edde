"""Procedural families: members are deterministic, and every sampled parameter is in the network
netconvert builds (angles, lanes, pockets, widths, speeds, medians, solid lines, curves, bus
lanes, control and signal timing), read back from the real net.xml."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from sapi_sumo.config import ConfigError
from sapi_sumo.scene.lanegraph import reachable_segments
from sapi_sumo.sumo.family import exit_movements, load_family, member_scenario, sample_member
from sapi_sumo.sumo.family_file import parse_family
from sapi_sumo.sumo.family_net import breakpoints, build_member
from sapi_sumo.sumo.intersections import find_intersections
from sapi_sumo.sumo.netreader import read_lane_graph

FAMILY = load_family("urban")
SEEDS = range(40)


def _first(predicate) -> int:
    """The first seed of the shipped family whose member has the feature."""
    return next(s for s in SEEDS if predicate(sample_member(FAMILY, s)))


def _any_leg(test):
    return lambda m: any(test(leg) for leg in m.legs)


# one member per feature, so that each test below sees it (the choice is deterministic)
FEATURES = {
    "five_legs": _first(lambda m: len(m.legs) == 5),
    "offset_t": _first(lambda m: m.layout == "offset_t"),
    "left_pocket": _first(_any_leg(lambda leg: leg.left_pocket_m > 0)),
    "right_pocket": _first(_any_leg(lambda leg: leg.right_pocket_m > 0)),
    "bus_lane": _first(_any_leg(lambda leg: leg.bus_lane)),
    "median": _first(_any_leg(lambda leg: leg.median_m > 0)),
    "curve": _first(_any_leg(lambda leg: abs(leg.curve_deg) > 10)),
    **{
        kind: _first(lambda m, k=kind: m.control.kind == k)
        for kind in ("fixed", "actuated", "priority", "allway_stop", "right_before_left")
    },
    **{
        f"{mode}_left": _first(
            lambda m, md=mode: (
                m.control.left == md
                and m.layout == "cross"
                and any(leg.left_pocket_m for leg in m.legs)
            )
        )
        for mode in ("protected", "permissive")
    },
}


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> dict[int, tuple]:
    """seed -> (member, net path, lane graph, XML root) for every seed in FEATURES."""
    root = tmp_path_factory.mktemp("family")
    out = {}
    for seed in sorted(set(FEATURES.values())):
        member = sample_member(FAMILY, seed)
        net = build_member(member, root / member.member_id)
        out[seed] = (member, net, read_lane_graph(net), ET.parse(net).getroot())
    return out


def _heading_deg(shape, at_end: bool = False) -> float:
    (x0, y0), (x1, y1) = (shape[-2], shape[-1]) if at_end else (shape[0], shape[1])
    return math.degrees(math.atan2(y1 - y0, x1 - x0))


def _diff_deg(a: float, b: float) -> float:
    return (a - b + 180.0) % 360.0 - 180.0


def test_same_seed_same_member_and_same_bytes(tmp_path):
    seed = FEATURES["median"]
    assert sample_member(FAMILY, seed) == sample_member(load_family("urban"), seed)
    assert sample_member(FAMILY, seed) != sample_member(FAMILY, seed + 1)
    a = build_member(sample_member(FAMILY, seed), tmp_path / "a").read_bytes()
    b = build_member(sample_member(FAMILY, seed), tmp_path / "b").read_bytes()
    assert a == b and b"generated on" not in a


def test_a_rebuild_of_an_unchanged_member_is_skipped(tmp_path):
    member = sample_member(FAMILY, 0)
    net = build_member(member, tmp_path / "m")
    before = net.stat().st_mtime_ns
    assert build_member(member, tmp_path / "m").stat().st_mtime_ns == before


@pytest.mark.parametrize("feature", sorted(FEATURES))
def test_one_intersection_with_the_members_legs_at_its_angles(built, feature):
    member, _net, graph, _root = built[FEATURES[feature]]
    (junction,) = find_intersections(graph)
    assert junction.junction_id == "C" and junction.n_legs == len(member.legs)
    approach_lanes = [
        lane for lane in graph.lanes.values() if "_in" in lane.edge_id and not lane.is_internal
    ]
    assert all(lane.successors for lane in approach_lanes)  # no lane leads nowhere
    for leg in member.legs:
        out_lane = graph.lanes[f"L{leg.index}_out_0"]
        assert abs(_diff_deg(_heading_deg(out_lane.shape_xy_m), leg.angle_deg)) < 3.0
        turn = _diff_deg(_heading_deg(out_lane.shape_xy_m, at_end=True), leg.angle_deg)
        assert abs(turn - leg.curve_deg) < 3.0  # a curved approach bends by its curve_deg


def test_five_legs_and_an_offset_t(built):
    five, *_ = built[FEATURES["five_legs"]]
    assert len(five.legs) == 5
    offset, _net, graph, _root = built[FEATURES["offset_t"]]
    through = [leg for leg in offset.legs if leg.road == 0]
    assert len(offset.legs) == 3 and len(through) == 2
    bend = abs(_diff_deg(through[0].angle_deg, through[1].angle_deg + 180.0))
    assert 12.0 <= bend <= 35.0  # the through road bends at the junction


def _lanes(graph, edge_id: str) -> list:
    return [graph.lanes[lane] for lane in graph.edges[edge_id].lane_ids]


@pytest.mark.parametrize("feature", ["left_pocket", "right_pocket", "bus_lane", "median"])
def test_lanes_pockets_widths_speeds_and_solid_lines(built, feature):
    member, _net, graph, root = built[FEATURES[feature]]
    nodes = {n.get("id"): n for n in root.iter("junction")}
    for leg in member.legs:
        cuts = breakpoints(leg)
        upstream, stop = f"L{leg.index}_in0", f"L{leg.index}_in{len(cuts)}"
        pockets = (leg.left_pocket_m > 0) + (leg.right_pocket_m > 0)
        assert len(_lanes(graph, upstream)) == leg.bus_lane + leg.lanes_in + (
            pockets if not cuts else 0
        )
        assert len(_lanes(graph, stop)) == leg.bus_lane + leg.lanes_in + pockets
        assert len(_lanes(graph, f"L{leg.index}_out")) == leg.lanes_out
        for lane in _lanes(graph, stop) + _lanes(graph, f"L{leg.index}_out"):
            assert lane.width_m == pytest.approx(leg.lane_width_m, abs=0.01)
        speeds = {
            float(ln.get("speed"))
            for ln in root.iter("lane")
            if ln.get("id", "")[:3] == f"L{leg.index}_"
        }
        assert speeds and all(v == pytest.approx(leg.speed_mps, abs=0.01) for v in speeds)
        # nodes where pockets and the solid-line zone begin, at their distance from C
        for k, cut in enumerate(cuts):
            node = nodes[f"L{leg.index}_b{k}"]
            x, y = float(node.get("x")), float(node.get("y"))
            assert math.hypot(x, y) == pytest.approx(math.hypot(cut, leg.median_m / 2), abs=0.05)
        for k in range(len(cuts) + 1):
            lanes = _lanes(graph, f"L{leg.index}_in{k}")
            s_far = ([leg.length_m, *cuts])[k]
            banned = s_far <= leg.solid_m + 1e-6
            for lane in lanes:  # solid lines: no change towards any neighbour there is
                for to_left, neighbour in ((True, lane.left_id), (False, lane.right_id)):
                    if neighbour is not None:
                        assert lane.may_change("passenger", to_left) != banned, (leg, k)
        if leg.median_m:  # the two carriageways meet the fringe median_m apart
            fi, fo = nodes[f"L{leg.index}_fi"], nodes[f"L{leg.index}_fo"]
            gap = math.hypot(
                float(fi.get("x")) - float(fo.get("x")), float(fi.get("y")) - float(fo.get("y"))
            )
            assert gap == pytest.approx(leg.median_m, abs=0.05)


@pytest.mark.parametrize("side", ["left", "right"])
def test_pocket_lanes_serve_only_their_turn(built, side):
    member, _net, graph, _root = built[FEATURES[f"{side}_pocket"]]
    checked = 0
    for leg in member.legs:
        if not getattr(leg, f"{side}_pocket_m"):
            continue
        stop = _lanes(graph, f"L{leg.index}_in{len(breakpoints(leg))}")
        pocket = stop[-1] if side == "left" else stop[leg.bus_lane]
        dirs = {graph.direction(pocket.lane_id, s) for s in pocket.successors}
        assert dirs and dirs <= ({"l", "L"} if side == "left" else {"r", "R"})
        movements = exit_movements(member.legs, leg.index)
        through = [ln for ln in stop if ln is not pocket]
        for lane in through:  # through lanes do not take the pocket's turn
            other = {graph.direction(lane.lane_id, s) for s in lane.successors}
            assert not other & ({"l", "L"} if side == "left" else {"r", "R"}) or (
                "straight" not in movements.values()
            )
        checked += 1
    assert checked


def test_bus_lane_is_for_buses_and_never_in_a_cars_lra(built):
    member, _net, graph, _root = built[FEATURES["bus_lane"]]
    leg = next(leg for leg in member.legs if leg.bus_lane)
    for k in range(len(breakpoints(leg)) + 1):
        bus, car = _lanes(graph, f"L{leg.index}_in{k}")[:2]
        assert bus.allows("bus") and not bus.allows("passenger") and car.allows("passenger")
    upstream = _lanes(graph, f"L{leg.index}_in0")
    car_lane = upstream[1]  # the bus lane is its right neighbour, lane changes allowed here
    assert car_lane.right_id == upstream[0].lane_id and car_lane.may_change("passenger", False)
    car_lra = {
        lane for lane, _s0, _s1 in reachable_segments(graph, car_lane.lane_id, 5.0, "passenger")
    }
    assert car_lra and all(graph.lanes[lane].allows("passenger") for lane in car_lra)
    assert upstream[0].lane_id not in car_lra
    bus_lra = {lane for lane, _s0, _s1 in reachable_segments(graph, car_lane.lane_id, 5.0, "bus")}
    assert upstream[0].lane_id in bus_lra  # the same place, for a bus: the bus lane is legal


@pytest.mark.parametrize(
    "kind", ["fixed", "actuated", "priority", "allway_stop", "right_before_left"]
)
def test_control_reaches_the_network(built, kind):
    member, _net, graph, root = built[FEATURES[kind]]
    junction = root.find("junction[@id='C']")
    logic = root.find("tlLogic")
    if kind in ("fixed", "actuated"):
        assert junction.get("type") == "traffic_light"
        assert logic.get("type") == ("static" if kind == "fixed" else "actuated")
        if kind == "fixed":  # the sampled cycle, greens split by their sampled weights
            durations = [float(p.get("duration")) for p in logic.iter("phase")]
            assert sum(durations) == member.control.cycle_s
    else:
        assert junction.get("type") == kind and logic is None
    priorities = {
        e.get("id"): int(e.get("priority")) for e in root.iter("edge") if e.get("priority")
    }
    for leg in member.legs:  # the major road's edges outrank the minor roads'
        assert priorities[f"L{leg.index}_out"] == (3 if leg.major else 1)
    assert sum(leg.major for leg in member.legs) >= 1


@pytest.mark.parametrize("mode", ["protected", "permissive"])
def test_left_turn_phases(built, mode):
    member, _net, graph, root = built[FEATURES[f"{mode}_left"]]
    states = [p.get("state") for p in root.find("tlLogic").iter("phase")]
    chars = set()
    for leg in member.legs:
        if leg.left_pocket_m:
            pocket = _lanes(graph, f"L{leg.index}_in{len(breakpoints(leg))}")[-1]
            for c in graph.connections:
                if c.from_lane == pocket.lane_id and c.link_index is not None:
                    chars |= {s[c.link_index] for s in states}
    if mode == "protected":  # turning left never yields to oncoming traffic: own phase only
        assert "G" in chars and "g" not in chars
    else:
        assert "g" in chars and "G" not in chars


def test_member_scenario_carries_demand_peak_and_parameters(tmp_path):
    seed = next(s for s in SEEDS if sample_member(FAMILY, s).peak)
    member = sample_member(FAMILY, seed)
    scenario = member_scenario(member, tmp_path / "x.net.xml")
    assert set(scenario.sources) == {f"L{leg.index}_in0" for leg in member.legs}
    assert scenario.peak == member.peak and scenario.member["seed"] == seed
    assert scenario.member["legs"][0]["angle_deg"] == member.legs[0].angle_deg


def test_family_file_errors_name_the_file_and_key(tmp_path):
    with pytest.raises(ConfigError, match=r"f\.toml: geometry\.lanes: unknown key"):
        parse_family({"geometry": {"lanes": 2}}, "f", "f.toml")
    with pytest.raises(ConfigError, match=r"f\.toml: geometry\.skew_deg: .* within \[-35, 35\]"):
        parse_family({"geometry": {"skew_deg": [-50, 10]}}, "f", "f.toml")
    with pytest.raises(ConfigError, match=r"f\.toml: geometry\.speed_kmh: .* not a range"):
        parse_family({"geometry": {"speed_kmh": [50, 30]}}, "f", "f.toml")
    with pytest.raises(ConfigError, match=r"f\.toml: control\.kind: 'stop' is not one of"):
        parse_family({"control": {"kind": {"choices": ["stop"]}}}, "f", "f.toml")
    with pytest.raises(ConfigError, match=r"unknown family 'nope'.*urban"):
        load_family("nope")
    family = parse_family({"geometry": {"legs": 4, "bus_lane_share": 1.0}}, "all4", "f.toml")
    member = sample_member(family, 3)
    assert len(member.legs) == 4 and all(leg.bus_lane for leg in member.legs)
    assert Path(FAMILY.source).name == "urban.toml"


def test_member_demand_and_turning_shares_reach_the_routes(built, tmp_path):
    from sapi_sumo.config import replace
    from sapi_sumo.sumo.demand import generic_flows
    from sapi_sumo.sumo.intersections import movement_of_direction

    member, net, graph, _root = built[FEATURES["fixed"]]
    scenario = replace(member_scenario(member, net), peak={})  # one block per route
    flows = generic_flows(scenario, net, 1.0, seed=1)
    for leg in member.legs:
        own = [f for f in flows if f.from_edge == f"L{leg.index}_in0"]
        assert sum(f.vehicles_per_hour for f in own) == pytest.approx(leg.vehicles_per_hour)
        stop = own[0].route[-2]
        dirs = dict(graph.edges[stop].outgoing)  # exit edge -> SUMO dir at C
        offered = {movement_of_direction(d) for d in dirs.values()}
        by_movement: dict[str, float] = {}
        for f in own:
            movement = movement_of_direction(dirs[f.route[-1]])
            by_movement[movement] = by_movement.get(movement, 0.0) + f.vehicles_per_hour
        total = sum(leg.turns[m] for m in offered)
        for movement in offered:
            share = by_movement.get(movement, 0.0) / leg.vehicles_per_hour
            assert share == pytest.approx(leg.turns[movement] / total, abs=0.02)
