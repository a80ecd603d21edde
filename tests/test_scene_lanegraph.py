"""Legally reachable areas on hand-built networks with known answers."""

import pytest
from scene_nets import four_leg_net, straight_net

from sapi_sumo.scene.lanegraph import reachable_segments, segment_polygon
from sapi_sumo.sumo.netreader import read_lane_graph


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    return read_lane_graph(four_leg_net(tmp_path_factory.mktemp("four_leg")))


def lanes_of(segments):
    return {lane_id for lane_id, _, _ in segments}


def test_left_turn_only_lane(graph):
    segs = reachable_segments(graph, "W_in_2", 20.0, "passenger")
    assert lanes_of(segs) == {"W_in_2", ":C_11_0", "N_out_1"}


def test_shared_straight_right_lane(graph):
    segs = reachable_segments(graph, "W_in_0", 20.0, "passenger")
    assert lanes_of(segs) == {"W_in_0", ":C_9_0", "E_out_0", ":C_8_0", "S_out_0"}


def test_no_change_zone_has_no_neighbours(graph):
    segs = reachable_segments(graph, "W_in_1", 10.0, "passenger")
    assert lanes_of(segs) == {"W_in_1", ":C_9_1", "E_out_1"}


def test_upstream_has_neighbours_and_their_forward_lanes(graph):
    segs = reachable_segments(graph, "W_in_up_1", 150.0, "passenger")
    found = lanes_of(segs)
    assert {"W_in_up_0", "W_in_up_2"} <= found  # c3
    assert {"W_in_0", "W_in_2", ":C_11_0", ":C_8_0", ":C_9_0"} <= found  # c4
    assert {"W_in_1", ":C_9_1"} <= found  # c2
    assert "N_out_1" not in found  # 50 + 0.1 + 39.6 + 16.85 > 100 m
    by_lane = {lane_id: (s0, s1) for lane_id, s0, s1 in segs}
    assert by_lane["W_in_up_0"] == pytest.approx((145.0, 200.0))  # same longitudinal position
    assert by_lane[":C_11_0"] == pytest.approx((0.0, 100.0 - 50.0 - 0.1 - 39.6))  # cut at d


def test_vclass_not_allowed_is_not_reached(tmp_path):
    from scene_nets import build_net

    nodes = '<node id="A" x="0" y="0"/><node id="B" x="100" y="0"/><node id="C" x="200" y="0"/>'
    edges = (
        '<edge id="AB" from="A" to="B" numLanes="1"/>'
        '<edge id="BC" from="B" to="C" numLanes="1" disallow="truck"/>'
    )
    graph = read_lane_graph(build_net(tmp_path, "bantruck", nodes, edges))
    assert "BC_0" not in lanes_of(reachable_segments(graph, "AB_0", 50.0, "truck"))
    assert "BC_0" in lanes_of(reachable_segments(graph, "AB_0", 50.0, "passenger"))


def test_straight_road_cut_and_behind(tmp_path):
    graph = read_lane_graph(straight_net(tmp_path, 300.0))
    assert reachable_segments(graph, "A_B_0", 50.0, "passenger") == [("A_B_0", 45.0, 150.0)]


def test_unknown_lane_raises(graph):
    with pytest.raises(ValueError, match="nope"):
        reachable_segments(graph, "nope", 0.0, "passenger")


def test_segment_polygon_width_and_ends(graph):
    poly = segment_polygon(graph.lanes["W_in_up_1"], 10.0, 30.0)  # x -240..-220, y -4.8
    assert poly[:, 0].min() == pytest.approx(-240.0) and poly[:, 0].max() == pytest.approx(-220.0)
    assert poly[:, 1].min() == pytest.approx(-6.4) and poly[:, 1].max() == pytest.approx(-3.2)
    assert len(segment_polygon(graph.lanes[":Ws_0_1"], 0.0, 0.1)) == 0  # zero-size shape


def test_no_sideways_moves_on_internal_lanes(graph):
    assert graph.lanes[":C_9_0"].left_id == ":C_9_1"  # same internal edge
    segs = reachable_segments(graph, ":C_9_0", 2.0, "passenger")
    assert lanes_of(segs) == {":C_9_0", "E_out_0"}


def test_lane_length_differs_from_shape(tmp_path):
    from scene_nets import build_net

    nodes = '<node id="A" x="0" y="0"/><node id="B" x="300" y="0"/>'
    edges = '<edge id="AB" from="A" to="B" numLanes="1" length="150"/>'
    lane = read_lane_graph(build_net(tmp_path, "short", nodes, edges)).lanes["AB_0"]
    assert lane.length_m == pytest.approx(150.0)
    poly = segment_polygon(lane, 25.0, 50.0)  # positions map onto the shape x2
    assert (poly[:, 0].min(), poly[:, 0].max()) == pytest.approx((50.0, 100.0))
