"""Every shipped network is what its network.toml claims, built by real netconvert."""

import xml.etree.ElementTree as ET

import pytest

from sapi_sumo.config import ConfigError
from sapi_sumo.sumo.build import build_network, network_info, network_names
from sapi_sumo.sumo.intersections import find_intersections
from sapi_sumo.sumo.netreader import read_lane_graph

NAMES = network_names()


def test_six_networks_are_shipped():
    assert len(NAMES) == 6
    kinds = {(network_info(n).junction_kind, network_info(n).control) for n in NAMES}
    assert {k for k, _ in kinds} == {"four_leg", "t"}
    assert ("four_leg", "signalised") in kinds and ("t", "signalised") in kinds
    assert ("four_leg", "priority") in kinds and ("t", "priority") in kinds


@pytest.mark.parametrize("name", NAMES)
def test_network_matches_its_claims(name):
    info = network_info(name)
    net_path = build_network(name)
    root = ET.parse(net_path).getroot()
    junction = root.find(f"junction[@id='{info.junction_id}']")
    assert junction is not None and junction.get("type") == info.sumo_junction_type

    intersections = find_intersections(read_lane_graph(net_path))
    assert [i.junction_id for i in intersections] == [info.junction_id]
    legs = {leg.name: leg for leg in intersections[0].legs}
    assert len(legs) == info.legs
    assert set(legs) == set(info.approaches)
    for approach, movements in info.movements.items():
        assert set(legs[approach].exits_by_movement) == set(movements), approach

    lanes = {lane.get("id"): lane for lane in root.iter("lane")}
    for approach in info.approaches:
        stop_edge, upstream = legs[approach].in_edge, legs[approach].source_edge
        assert upstream != stop_edge, "approach must be split into upstream and solid-line parts"
        stop_lanes = [lane for lid, lane in lanes.items() if lid.rsplit("_", 1)[0] == stop_edge]
        up_lanes = [lane for lid, lane in lanes.items() if lid.rsplit("_", 1)[0] == upstream]
        assert 2 <= len(stop_lanes) <= 3
        # solid lines: nobody simulated may change lanes on the last stretch ...
        assert all(lane.get("changeLeft") == "custom1" for lane in stop_lanes)
        assert 30.0 <= float(stop_lanes[0].get("length")) <= 50.0
        # ... but upstream they may, and the approach is long enough to do so
        assert all(lane.get("changeLeft") is None for lane in up_lanes)
        assert float(up_lanes[0].get("length")) + float(stop_lanes[0].get("length")) >= 200.0


def test_build_is_reproducible():
    path = build_network("t_priority")
    first = path.read_bytes()
    assert build_network("t_priority", force=True).read_bytes() == first
    assert b"generated on" not in first


def test_unknown_network_names_the_known_ones():
    with pytest.raises(ConfigError, match="unknown network 'nope'.*four_leg_signalised"):
        network_info("nope")
