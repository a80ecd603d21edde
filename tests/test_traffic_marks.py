"""Traffic encoding `heading_mark`: a 255 nose at the front of every box; the paper's encoding
draws none (its bytes are pinned by the tiny build's shard hashes in test_dataset.py)."""

import numpy as np
import pytest
from scene_nets import straight_net

from sapi_sumo.config import ConfigError, load_profile
from sapi_sumo.data.config import dataset_config
from sapi_sumo.scene.raster import RasterConfig, Rasteriser
from sapi_sumo.scene.traffic_marks import MARK_VALUE
from sapi_sumo.sumo.netreader import read_lane_graph


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    return read_lane_graph(straight_net(tmp_path_factory.mktemp("straight"), 300.0))


def _frames(graph, encoding: str, heading_other: float) -> np.ndarray:
    """The target at x = 50 m heading +x (east), another car 20 m ahead facing `heading_other`."""
    y = float(graph.lanes["A_B_0"].shape_xy_m[0, 1])
    rasteriser = Rasteriser(graph, RasterConfig(traffic_encoding=encoding))
    return rasteriser.render(
        np.array([0]), np.array([50.0, 70.0]), np.array([y, y]), np.array([0.0, heading_other]),
        np.array([10.0, 8.0]), np.array([4.8, 4.8]), np.array([1.8, 1.8]), ["A_B_0"] * 2,
        np.array([50.0, 70.0]), ["passenger"] * 2,
    )[0]  # fmt: skip


def test_the_nose_is_drawn_at_the_front_and_shows_which_way_a_car_faces(straight):
    paper = _frames(straight, "paper", 0.0)[1]
    same = _frames(straight, "heading_mark", 0.0)[1]
    oncoming = _frames(straight, "heading_mark", np.pi)[1]
    assert paper.max() < MARK_VALUE and not (paper == MARK_VALUE).any()
    box = paper > 0
    for marked in (same, oncoming):
        assert np.array_equal(marked > 0, box)  # the same box, a part of it brighter
        assert (marked == MARK_VALUE).any() and (marked[box] != MARK_VALUE).any()
    rows_same = np.nonzero((same == MARK_VALUE).any(axis=1))[0]
    rows_on = np.nonzero((oncoming == MARK_VALUE).any(axis=1))[0]
    box_rows = np.nonzero(box.any(axis=1))[0]
    assert rows_same.min() == box_rows.min()  # facing away: the nose is the far end (row 0 up)
    assert rows_on.max() == box_rows.max()  # oncoming: the nose is the near end


def test_the_dataset_option_is_checked():
    assert dataset_config(load_profile("tiny", [])).traffic_encoding == "paper"
    marked = load_profile("tiny", ["--dataset.traffic_encoding=heading_mark"])
    assert dataset_config(marked).traffic_encoding == "heading_mark"
    with pytest.raises(ConfigError, match="traffic_encoding"):
        dataset_config(load_profile("tiny", ["--dataset.traffic_encoding=arrows"]))
