"""Right of way in the LRA on the shipped signalised network: red, green, protected lefts,
closures, the signal channel, the cache, programmes, the derived starts label, channel counts."""

import numpy as np
import pytest
import torch

from sapi_sumo.config import ConfigError
from sapi_sumo.data.schema import starts_future
from sapi_sumo.models.registry import create_model
from sapi_sumo.scene.frames import world_to_ego
from sapi_sumo.scene.lanegraph import blocked_links, closed_lanes, reachable_segments
from sapi_sumo.scene.lra import SIGNAL_VALUES
from sapi_sumo.scene.raster import RasterConfig, Rasteriser
from sapi_sumo.sumo.build import build_network
from sapi_sumo.sumo.netreader import read_lane_graph
from sapi_sumo.sumo.signals import SignalPlan, controlled_links, plan_phases, programme_xml, stages

# netconvert's programme of four_leg_signalised (links: N 0-3, E 4-7, S 8-11, W 12-15; per
# approach right, straight, straight, left): W-E through green, the W-E lefts yielding.
NS_GREEN = "GGGgrrrrGGGgrrrr"
WE_GREEN = "rrrrGGGgrrrrGGGg"
WE_LEFT_ONLY = "rrrrrrrGrrrrrrrG"
ALL_RED = "r" * 16


@pytest.fixture(scope="module")
def graph():
    return read_lane_graph(build_network("four_leg_signalised"))


def lanes_of(segments):
    return {lane for lane, _, _ in segments}


def lra(graph, lane, pos_m, state=None, closed=()):
    blocked = blocked_links(graph, {"C": state}) if state else frozenset()
    return reachable_segments(
        graph, lane, pos_m, "passenger", blocked=blocked, closed=closed_lanes(graph, closed)
    )


def test_red_phase_ends_the_lra_at_the_stop_line(graph):
    stop_line_m = graph.lanes["W_in_1"].length_m  # SUMO's lane ends at the stop line
    assert lra(graph, "W_in_1", 20.0, NS_GREEN) == [("W_in_1", 15.0, stop_line_m)]
    assert lra(graph, "W_in_1", 20.0, ALL_RED) == [("W_in_1", 15.0, stop_line_m)]
    # amber and red+amber stop it too; the static LRA does not know signals
    assert lanes_of(lra(graph, "W_in_1", 20.0, "rrrryyyy" * 2)) == {"W_in_1"}
    assert lanes_of(lra(graph, "W_in_1", 20.0, "rrrruuuu" * 2)) == {"W_in_1"}
    assert ":C_13_1" in lanes_of(lra(graph, "W_in_1", 20.0))


def test_green_continues_through_the_junction(graph):
    found = lanes_of(lra(graph, "W_in_1", 20.0, WE_GREEN))
    assert found == {"W_in_1", ":C_13_1", "E_out_1"}
    assert lra(graph, "W_in_1", 20.0, WE_GREEN) == lra(graph, "W_in_1", 20.0)  # = static
    # a permissive (yielding) left g, a right arrow s and an off light do not cut it
    assert "N_out_1" in lanes_of(lra(graph, "W_in_2", 20.0, WE_GREEN))  # W left is "g"
    assert "S_out_0" in lanes_of(lra(graph, "W_in_0", 20.0, "rrrrssssrrrrssss"))
    assert lanes_of(lra(graph, "W_in_1", 20.0, "o" * 16)) == found


def test_a_protected_left_red_does_not_cut_the_through_lanes(graph):
    phases = plan_phases(controlled_links(graph, "C"), SignalPlan(left="protected"))
    through = next(p.state for p in phases if p.state[13] == "G")  # W-E through phase
    assert through[15] == "r" and through[12] == "G"  # W left red, W right and through green
    assert lanes_of(lra(graph, "W_in_2", 20.0, through)) == {"W_in_2"}
    assert "E_out_1" in lanes_of(lra(graph, "W_in_1", 20.0, through))
    assert {"E_out_0", "S_out_0"} <= lanes_of(lra(graph, "W_in_0", 20.0, through))
    # and the left phase: the left goes on, the through lanes stop at the line
    assert "N_out_1" in lanes_of(lra(graph, "W_in_2", 20.0, WE_LEFT_ONLY))
    assert lanes_of(lra(graph, "W_in_1", 20.0, WE_LEFT_ONLY)) == {"W_in_1"}


def test_a_closed_lane_is_in_no_part_of_the_lra(graph):
    upstream = lanes_of(lra(graph, "W_in_up_1", 150.0))
    assert {"W_in_up_0", "W_in_up_1", "W_in_up_2", "W_in_1"} <= upstream
    closed = lanes_of(lra(graph, "W_in_up_1", 150.0, closed=["W_in_up_1"]))
    assert "W_in_up_1" not in closed and "W_in_1" not in closed  # c1 and what it leads to
    assert {"W_in_up_0", "W_in_up_2", "W_in_0", "W_in_2"} <= closed  # the neighbours stay
    # closing an exit closes the turn into it (the internal lanes lead only there)
    exit_closed = lra(graph, "W_in_1", 20.0, closed=["E_out_1"])
    assert lanes_of(exit_closed) == {"W_in_1"}
    assert ":C_13_1" in closed_lanes(graph, ["E_out_1"])


def frame(graph, lane, pos_m, config, state=None, closed=()):
    """Channel stack (C, H, W) of a lone car at `pos_m` on `lane`, heading along it."""
    shape = graph.lanes[lane].shape_xy_m
    direction = (shape[-1] - shape[0]) / np.linalg.norm(shape[-1] - shape[0])
    front = shape[0] + direction * pos_m
    centre = front - direction * 2.3
    heading = float(np.arctan2(direction[1], direction[0]))
    signals = {"C": state} if state else None
    return Rasteriser(graph, config).render(
        np.array([0]), centre[:1], centre[1:], np.array([heading]), np.zeros(1),
        np.array([4.6]), np.array([1.8]), [lane], np.array([pos_m]), ["passenger"],
        signals, closed,
    )[0], centre, heading  # fmt: skip


def test_raster_lra_ends_at_the_stop_line_at_red(graph):
    cfg = RasterConfig(lra="signal")
    red, centre, heading = frame(graph, "W_in_1", 20.0, cfg, NS_GREEN)
    green, _, _ = frame(graph, "W_in_1", 20.0, cfg, WE_GREEN)
    line = graph.lanes["W_in_1"].shape_xy_m[-1]
    ahead_m = world_to_ego(line[None], centre, heading)[0, 1]  # stop line, ahead of the centre
    top_row = np.nonzero(red[0].any(axis=1))[0].min()
    far_m = (cfg.height_px - top_row) * cfg.metres_per_px
    assert abs(far_m - ahead_m) <= cfg.metres_per_px
    assert np.nonzero(green[0].any(axis=1))[0].min() < top_row - 20  # on through the junction
    assert (red[0] <= green[0]).all()  # a red only removes


def test_signal_channel_keeps_channel_0_static_and_paints_the_state(graph):
    static, _, _ = frame(graph, "W_in_up_1", 160.0, RasterConfig())
    red, _, _ = frame(graph, "W_in_up_1", 160.0, RasterConfig(lra="signal_channel"), NS_GREEN)
    green, _, _ = frame(graph, "W_in_up_1", 160.0, RasterConfig(lra="signal_channel"), WE_GREEN)
    assert red.shape[0] == 3 and static.shape[0] == 2
    np.testing.assert_array_equal(red[:2], static)
    np.testing.assert_array_equal(green[:2], static)
    assert set(np.unique(red[2])) == {0, SIGNAL_VALUES["r"]}
    assert set(np.unique(green[2])) == {0, SIGNAL_VALUES["g"], SIGNAL_VALUES["G"]}
    assert ((green[2] > 0) <= (green[0] > 0)).all()  # painted on LRA pixels only
    no_signal, _, _ = frame(graph, "W_in_up_1", 160.0, RasterConfig(lra="signal_channel"))
    assert not no_signal[2].any()


def test_closure_removes_the_lane_in_every_mode(graph):
    for mode in ("static", "signal", "signal_channel"):
        cfg = RasterConfig(lra=mode)
        open_, _, _ = frame(graph, "W_in_up_1", 100.0, cfg, WE_GREEN)
        shut, _, _ = frame(graph, "W_in_up_1", 100.0, cfg, WE_GREEN, closed=["W_in_up_1"])
        removed = (open_[0] > 0) & (shut[0] == 0)
        assert removed.sum() > 100 and not ((shut[0] > 0) & (open_[0] == 0)).any(), mode
        np.testing.assert_array_equal(open_[1], shut[1])  # traffic untouched


@pytest.mark.parametrize("mode", ["signal", "signal_channel"])
def test_cache_is_exact_across_phases_and_closures(graph, mode):
    lanes = ["W_in_up_1", "W_in_2", "W_in_0", "N_in_1", "E_in_up_0", ":C_13_1", "S_in_2"]
    pos = [150.0, 20.2, 30.7, 12.0, 180.0, 3.3, 25.0]
    targets = np.arange(len(lanes))
    xy = np.array([graph.lanes[lane].shape_xy_m[0] for lane in lanes], float)
    args = (
        targets, xy[:, 0], xy[:, 1], np.zeros(len(lanes)), np.zeros(len(lanes)),
        np.full(len(lanes), 4.6), np.full(len(lanes), 1.8), lanes, np.asarray(pos),
        ["passenger"] * len(lanes),
    )  # fmt: skip
    cfg = RasterConfig(lra=mode)
    cached = Rasteriser(graph, cfg)
    for state in (NS_GREEN, WE_GREEN, WE_LEFT_ONLY, ALL_RED, NS_GREEN):
        for closed in ((), ("E_out_1",), ("W_in_up_0", "N_out_0")):
            a = cached.render(*args, {"C": state}, closed)
            b = Rasteriser(graph, cfg, cache_lra=False).render(*args, {"C": state}, closed)
            np.testing.assert_array_equal(a, b)


def test_programme_matches_netconvert_and_any_junction(graph):
    links = controlled_links(graph, "C")
    assert stages(links) == [("N_in", "S_in"), ("E_in", "W_in")]
    states = [p.state for p in plan_phases(links, SignalPlan())]
    # netconvert's own static plan for this junction (pocket lefts: permissive, then protected)
    assert states == [
        "GGGgrrrrGGGgrrrr", "yyygrrrryyygrrrr", "rrrGrrrrrrrGrrrr", "rrryrrrrrrryrrrr",
        "rrrrGGGgrrrrGGGg", "rrrryyygrrrryyyg", "rrrrrrrGrrrrrrrG", "rrrrrrryrrrrrrry",
    ]  # fmt: skip
    permissive = plan_phases(links, SignalPlan(left="permissive", cycle_s=60, splits=(0.3, 0.7)))
    assert [p.duration_s for p in permissive] == [16.2, 3.0, 37.8, 3.0]
    assert sum(p.duration_s for p in permissive) == pytest.approx(60.0)
    t_links = controlled_links(read_lane_graph(build_network("t_signalised")), "C")
    assert stages(t_links) == [("E_in", "W_in"), ("S_in",)]
    actuated = programme_xml(graph, SignalPlan(kind="actuated", min_green_s=8, max_green_s=40))
    assert 'type="actuated"' in actuated and 'minDur="8" maxDur="40"' in actuated


@pytest.mark.parametrize(
    "plan, message",
    [
        (SignalPlan(splits=(0.2, 0.3, 0.5)), "signal.splits: 3 shares for 2 stages"),
        (SignalPlan(cycle_s=30), "signal.cycle_s: 30 s leaves"),
    ],
)
def test_programme_errors_name_the_key(graph, plan, message):
    with pytest.raises(ConfigError, match=message):
        plan_phases(controlled_links(graph, "C"), plan, "x.toml")


@pytest.mark.parametrize(
    "speeds, starts",
    [
        pytest.param([0.0] * 15, False, id="waits-throughout"),
        pytest.param([0.0] * 5 + [1.0, 2.5] + [5.0] * 8, True, id="moves-off"),
        pytest.param([8.0] * 15, False, id="drives-on"),
        pytest.param([8.0] * 5 + [0.0] * 10, False, id="stops"),
        pytest.param([8.0] * 3 + [0.2] * 4 + [3.0] * 8, True, id="stops-then-starts"),
        pytest.param([0.4] + [1.5] * 14, False, id="creeps"),
    ],
)
def test_starts_future(speeds, starts):
    future = np.zeros((1, 15, 2))
    future[0, :, 1] = np.cumsum(np.asarray(speeds) * 0.4)
    assert starts_future(np.zeros((1, 12, 2)), future, np.array([0.0 if starts else 8.0]))[0] == (
        starts
    )


def test_models_take_the_channel_count_and_refuse_another():
    for name in ("sapi", "sapi_no_lra", "sapi_no_traffic", "resnet34", "lstm"):
        model = create_model(name, in_channels=3)
        out = model(torch.zeros(2, 12, 3, 96, 48, dtype=torch.uint8), torch.zeros(2, 12, 2))
        assert out.shape == (2, 15, 2)
        assert create_model(**model.config).config == model.config
        with pytest.raises(ValueError, match="3 raster channels"):
            model(torch.zeros(2, 12, 2, 96, 48, dtype=torch.uint8), torch.zeros(2, 12, 2))
    assert create_model("sapi_no_lra", in_channels=3).config["raster_channels"] == ("traffic",)
    assert create_model("sapi_no_traffic", in_channels=3).config["raster_channels"] == (
        "lra",
        "signal",
    )
    with pytest.raises(ValueError, match="2 raster channels"):
        create_model("sapi")(
            torch.zeros(1, 12, 3, 96, 48, dtype=torch.uint8), torch.zeros(1, 12, 2)
        )
