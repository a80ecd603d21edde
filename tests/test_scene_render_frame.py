"""The explanatory PNG of one target's raster."""

import cv2
import numpy as np
import pytest
from scene_nets import four_leg_net

from sapi_sumo.scene.raster import RasterConfig
from sapi_sumo.scene.render_frame import render_frame_png


@pytest.fixture(scope="module")
def net(tmp_path_factory):
    return four_leg_net(tmp_path_factory.mktemp("four_leg"))


def vehicles():
    return {
        "vehicle_ids": ["a", "b", "c"],
        "x_m": [-100.0, -80.0, -20.0],
        "y_m": [-4.8, -8.0, -1.6],
        "heading_rad": [0.0, 0.0, 0.05],
        "speed_mps": [10.0, 0.0, 5.0],
        "length_m": [5.0, 12.0, 4.5],
        "width_m": [1.8, 2.5, 1.8],
        "lane_ids": ["W_in_up_1", "W_in_up_0", "W_in_2"],
        "lane_pos_m": [150.0, 170.0, 30.0],
        "vclass": ["passenger", "bus", "passenger"],
    }


def test_writes_four_panel_png(net, tmp_path):
    out = render_frame_png(net, vehicles(), "a", tmp_path / "sub" / "frame.png")
    image = cv2.imread(str(out))
    cfg = RasterConfig()
    assert image.shape[0] == cfg.height_px * 4 + 22
    assert image.shape[1] == cfg.height_px * 4 + 3 * cfg.width_px * 4
    assert np.any(image[..., 1] > 150)  # green LRA in the world view / stacked panel


def test_unknown_target_raises(net, tmp_path):
    with pytest.raises(ValueError, match="unknown target id 'zzz'"):
        render_frame_png(net, vehicles(), "zzz", tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


def test_missing_key_raises(net, tmp_path):
    data = vehicles()
    del data["speed_mps"]
    with pytest.raises(ValueError, match="speed_mps"):
        render_frame_png(net, data, "a", tmp_path / "x.png")
