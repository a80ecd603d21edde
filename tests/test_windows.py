"""Window cutting and simulator labels on hand-made tracks."""

import numpy as np
import pytest

from sapi_sumo.data.windows import find_windows


def track(vid, t0, n, *, x0=-100.0, speed=10.0, lanes=None, edge="W_in_up", lane_index=None):
    t = t0 + 0.4 * np.arange(n)
    return {
        "time_s": t,
        "vehicle_id": np.array([vid] * n),
        "x_m": x0 + speed * 0.4 * np.arange(n),
        "y_m": np.zeros(n),
        "speed_mps": np.full(n, speed),
        "lane_id": np.array(lanes if lanes is not None else [f"{edge}_0"] * n),
        "lane_index": np.array(lane_index if lane_index is not None else [0] * n),
        "edge_id": np.array([edge] * n),
    }


def concat(*tracks):
    return {k: np.concatenate([t[k] for t in tracks]) for k in tracks[0]}


JUNCTION = np.array([[0.0, 0.0]])


@pytest.mark.parametrize(
    "n, stride, expected",
    [
        pytest.param(27, 1, 1, id="exactly-one"),
        pytest.param(26, 1, 0, id="too-short"),
        pytest.param(40, 4, 4, id="stride-4"),
        pytest.param(40, 1, 14, id="stride-1"),
    ],
)
def test_window_count(n, stride, expected):
    w = find_windows(
        track("a", 0.0, n, x0=-20.0, speed=0.5),
        JUNCTION,
        {},
        {},
        stride_steps=stride,
        max_distance_m=1e9,
    )
    assert w.rows.shape == (expected, 27)


def test_gap_splits_a_vehicle_that_left_and_came_back():
    tracks = concat(track("a", 0.0, 20), track("a", 20.0, 20))
    w = find_windows(tracks, JUNCTION, {}, {}, stride_steps=1, max_distance_m=1e9)
    assert len(w.rows) == 0


def test_distance_filter_uses_last_history_position():
    # moving east at 10 m/s from x=-300: last history x = -300 + 4*11 = -256
    w = find_windows(
        track("a", 0.0, 27, x0=-300.0), JUNCTION, {}, {}, stride_steps=1, max_distance_m=250.0
    )
    assert len(w.rows) == 0
    w = find_windows(
        track("a", 0.0, 27, x0=-300.0), JUNCTION, {}, {}, stride_steps=1, max_distance_m=260.0
    )
    assert len(w.rows) == 1 and w.distance_to_junction_m[0] == pytest.approx(256.0)


def test_teleport_inside_window_drops_it():
    tracks = track("a", 0.0, 27)
    kept = find_windows(
        tracks, JUNCTION, {}, {"a": np.array([50.0])}, stride_steps=1, max_distance_m=1e9
    )
    dropped = find_windows(
        tracks, JUNCTION, {}, {"a": np.array([5.0])}, stride_steps=1, max_distance_m=1e9
    )
    assert len(kept.rows) == 1 and len(dropped.rows) == 0


def test_movement_from_internal_lane_and_future_labels():
    lanes = ["W_in_0"] * 15 + [":C_12_0"] * 5 + ["S_out_0"] * 7
    tracks = track("a", 0.0, 27, lanes=lanes)
    tracks["speed_mps"][20] = 0.1
    tracks["lane_index"][14] = 1  # an index change ... on the same edge
    w = find_windows(tracks, JUNCTION, {":C_12_0": "r"}, {}, stride_steps=1, max_distance_m=1e9)
    assert w.movement.tolist() == ["right"]
    assert w.stops_future.tolist() == [True]
    assert w.lane_change_future.tolist() == [True]
    plain = find_windows(track("b", 0.0, 27), JUNCTION, {}, {}, stride_steps=1, max_distance_m=1e9)
    assert plain.movement.tolist() == ["none"]
    assert plain.lane_change_future.tolist() == [False] and plain.stops_future.tolist() == [False]
