"""Reading .net.xml files into a LaneGraph."""

import pytest
from scene_nets import four_leg_net

from sapi_sumo.sumo.intersections import find_intersections
from sapi_sumo.sumo.netreader import read_lane_graph


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    return read_lane_graph(four_leg_net(tmp_path_factory.mktemp("four_leg")))


def test_missing_net_names_file(tmp_path):
    path = tmp_path / "nope.net.xml"
    with pytest.raises(ValueError, match="nope.net.xml"):
        read_lane_graph(path)


def test_malformed_net_names_file(tmp_path):
    path = tmp_path / "broken.net.xml"
    path.write_text("<net><edge id='a'>")
    with pytest.raises(ValueError, match="broken.net.xml") as err:
        read_lane_graph(path)
    assert "\n" not in str(err.value)


def test_change_permissions_parsed(graph):
    banned, upstream = graph.lanes["W_in_1"], graph.lanes["W_in_up_1"]
    assert banned.change_left == frozenset({"custom1"})
    assert not banned.may_change("passenger", to_left=True)
    assert not banned.may_change("passenger", to_left=False)
    assert upstream.change_left is None and upstream.may_change("truck", to_left=False)


def test_lanes_neighbours_and_successors(graph):
    lane = graph.lanes["W_in_1"]
    assert (lane.edge_id, lane.index, lane.is_internal) == ("W_in", 1, False)
    assert (lane.left_id, lane.right_id) == ("W_in_2", "W_in_0")
    assert lane.shape_xy_m.shape == (2, 2) and lane.width_m == pytest.approx(3.2)
    assert graph.lanes["W_in_0"].successors == (":C_8_0", ":C_9_0")
    assert graph.lanes[":C_8_0"].is_internal and graph.lanes[":C_8_0"].successors == ("S_out_0",)
    assert graph.lanes["W_in_up_0"].successors == (":Ws_0_0",)
    assert "passenger" in lane.allowed


def test_directions(graph):
    assert graph.direction("W_in_2", "N_out_1") == "l"
    assert graph.direction("W_in_0", "S_out_0") == "r"
    assert graph.direction("W_in_0", ":C_9_0") == "s"
    assert graph.direction("W_in_2", "S_out_0") is None


def test_junctions(graph):
    centre = graph.junctions["C"]
    assert (centre.x_m, centre.y_m) == (0.0, 0.0)
    assert set(centre.incoming) == {"W_in", "E_in", "N_in", "S_in"}
    assert set(centre.outgoing) == {"E_out", "N_out", "S_out"}
    intersections = find_intersections(graph)
    assert [j.junction_id for j in intersections] == ["C"] and intersections[0].n_legs == 4


def test_read_once_per_process(graph):
    assert read_lane_graph(graph.net_path) is graph


def test_a_divided_road_counts_as_two_legs_not_four(tmp_path):
    from scene_nets import split_carriageway_net

    graph = read_lane_graph(split_carriageway_net(tmp_path))
    centre = graph.junctions["C"]
    neighbours = {graph.edges[e].from_node for e in centre.incoming}
    neighbours |= {graph.edges[e].to_node for e in centre.outgoing}
    assert len(neighbours) == 6  # W, E, N1, N2, S1, S2: counting ends would say 6 legs
    (crossing,) = find_intersections(graph)
    legs = {leg.name: leg for leg in crossing.legs}
    assert crossing.n_legs == 4 and set(legs) == {"N", "E", "S", "W"}
    assert (legs["N"].in_edge, legs["N"].exit_edge) == ("NC", "CN")
    assert (legs["S"].in_edge, legs["S"].exit_edge) == ("SC", "CS")
    assert legs["N"].exits_by_movement["straight"] == "CS"


def test_labels_of_an_imported_intersection():
    from sapi_sumo.sumo.intersections import control_label, junction_kind

    assert [junction_kind(n) for n in (3, 4, 5)] == ["t", "four_leg", "5_leg"]
    assert control_label(["traffic_light", "priority"]) == "signalised"
    assert control_label(["priority", "priority"]) == "priority"
    assert control_label(["priority", "right_before_left"]) == "mixed"
