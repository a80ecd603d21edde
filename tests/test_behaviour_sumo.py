"""Behaviour presets through real SUMO runs: sumo_default keeps main's bytes, every lever of a
preset reaches the run (drivers, turn speeds, sublane, sizes, cyclists, observation noise),
and kerb parking on family members gives parked traffic that is never a target."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pyarrow.parquet as pq
import pytest
import tomllib
from conftest import TINY
from test_rightofway_sumo import MAIN_TINY_SHA256

from sapi_sumo.config import ConfigError, replace
from sapi_sumo.data.builder import build_dataset
from sapi_sumo.data.tracks import read_run
from sapi_sumo.sumo.behaviour_file import parse_behaviour
from sapi_sumo.sumo.build import build_network
from sapi_sumo.sumo.runner import RunSpec, run_simulation
from sapi_sumo.sumo.scenario import load_scenario

LEVERS = """
[drivers]
model = "EIDM"
count = 4
tau_s = { mean = 1.4, sd = 0.3, min = 0.9, max = 2.0 }
speed_factor = { mean = 0.9, sd = 0.1, min = 0.7, max = 1.1 }
[junction]
limit_turn_speed_mps2 = 2.0
[lateral]
resolution_m = 1.75
lc_sigma = 0.3
[scene]
cyclists_share = 0.15
[scene.sizes.passenger]
length_m = { mean = 4.4, sd = 0.4, min = 3.6, max = 5.4 }
width_m = { mean = 1.85, sd = 0.1, min = 1.6, max = 2.1 }
[perception]
position_sd_m = 0.2
heading_sd_deg = 2.0
"""


def test_sumo_default_keeps_mains_tiny_bytes(tmp_path):
    root = tmp_path / "tiny"
    manifest = build_dataset(replace(TINY, behaviour="sumo_default"), root, workers=1)
    assert {s["path"]: s["sha256"] for s in manifest["shards"]} == MAIN_TINY_SHA256
    assert list(manifest["behaviour"]["presets"]) == ["sumo_default"]
    assert set(manifest["behaviour"]["scenarios"].values()) == {"sumo_default"}
    run = json.loads(next((root / "tracks").glob("*/run.json")).read_text())
    assert run["behaviour"] == "sumo_default" and "--lateral-resolution" not in run["sumo_options"]


def _internal_speeds(net) -> list[float]:
    root = ET.parse(net).getroot()
    return [
        float(lane.get("speed"))
        for edge in root.iter("edge")
        if edge.get("function") == "internal"
        for lane in edge.iter("lane")
    ]


@pytest.fixture(scope="module")
def levers_run(tmp_path_factory):
    preset = parse_behaviour(tomllib.loads(LEVERS), "levers", "levers.toml")
    s = replace(load_scenario("four_leg_signalised"), warmup_s=40.0, duration_s=30.0)
    out = tmp_path_factory.mktemp("levers") / "run"
    run_simulation(RunSpec(replace(s, behaviour=preset), "high", 0, out))
    return out, preset


def test_every_lever_reaches_the_run(levers_run):
    out, preset = levers_run
    meta = json.loads((out / "run.json").read_text())
    assert meta["behaviour"] == "levers"
    assert meta["scenario"]["behaviour"]["lateral"]["resolution_m"] == 1.75
    options = meta["sumo_options"]
    assert options[options.index("--lateral-resolution") + 1] == "1.75"
    assert "--lanechange.duration" not in options  # the sublane model moves sideways itself
    # turns: the network built with the limit has slower internal lanes than the shipped one
    net = meta["network_file"]
    assert net.endswith("four_leg_signalised.limit-turn-speed-2.net.xml")
    slow, plain = _internal_speeds(net), _internal_speeds(build_network("four_leg_signalised"))
    assert len(slow) == len(plain) and all(a <= b for a, b in zip(slow, plain, strict=True))
    assert sum(slow) < sum(plain) and min(slow) < 5.0 < min(plain)  # the turns, not straight on
    routes = (out / "routes.rou.xml").read_text()
    assert routes.count('carFollowModel="EIDM"') == 4 * 6  # 5 types + cyclists, 4 drivers each
    exact = read_run(out, observed=False).columns
    cars = exact["vclass"] == "passenger"
    assert len(np.unique(exact["length_m"][cars])) > 1  # not one car size
    assert np.all((exact["length_m"][cars] >= 3.6) & (exact["length_m"][cars] <= 5.4))
    assert "bicycle" in set(exact["vclass"])
    assert float(np.ptp(exact["speed_mps"][exact["vclass"] == "bicycle"])) > 0


def test_observation_noise_is_in_what_readers_see_not_in_the_recording(levers_run):
    out, _preset = levers_run
    exact, seen = read_run(out, observed=False).columns, read_run(out).columns
    table = pq.read_table(out / "tracks.parquet")
    assert np.array_equal(exact["x_m"], table["x_m"].to_numpy())
    dx = seen["x_m"] - exact["x_m"]
    assert 0.1 < np.std(dx) < 0.3 and np.array_equal(seen["speed_mps"], exact["speed_mps"])
    assert np.array_equal(read_run(out).columns["x_m"], seen["x_m"])  # the same every time


def test_kerb_parking_is_traffic_and_never_a_target(tmp_path):
    family = tmp_path / "parked.toml"
    family.write_text(
        "[geometry]\nlegs = 3\nparking_share = 1.0\nbus_lane_share = 0.0\n"
        "[traffic]\nparking_occupancy = 0.8\nparking_mean_stay_s = 60.0\n"
    )
    config = replace(
        TINY,
        scenarios=("all",),
        family=str(family),
        members=1,
        runs_per_density=1,
        split_fractions=(1.0, 0.0, 0.0),
        behaviour="human",
    )
    root = tmp_path / "data"
    manifest = build_dataset(config, root, workers=1)
    assert list(manifest["behaviour"]["presets"]) == ["human"]
    member = json.loads(next((root / "networks").glob("*/member.json")).read_text())
    assert member["netconvert_options"][-2:] == ["--junctions.limit-turn-speed", "2.5"]
    run_dir = next((root / "tracks").glob("*"))
    meta = json.loads((run_dir / "run.json").read_text())
    parked = meta["parked"]
    assert len(parked) >= 3 and "parking.add.xml" in meta["sumo_options"][-1]
    recorded = (TINY.warmup_s, TINY.warmup_s + TINY.duration_s - 5.0)
    leaving = [v for v, t in parked.items() if t is not None and recorded[0] < t < recorded[1]]
    cols = read_run(run_dir, observed=False).columns
    ids = cols["vehicle_id"]
    stay = [v for v, t in parked.items() if t is None]
    for vid in stay:  # in place at the kerb, on no lane, throughout
        rows = ids == vid
        assert (
            rows.any() and np.ptp(cols["x_m"][rows]) < 1e-6 and set(cols["lane_id"][rows]) == {""}
        )
    targets = set(pq.read_table(next(root.glob("train/*.parquet")))["vehicle_id"].to_pylist())
    assert not targets & set(stay)
    assert leaving, "with a 60 s mean stay some car pulls out while the run is recorded"
    moved = [v for v in leaving if np.ptp(cols["x_m"][ids == v]) > 5.0]
    assert moved  # it leaves its space and drives on


def test_an_edited_preset_is_another_config(tmp_path):
    preset = tmp_path / "mine.toml"
    preset.write_text("[drivers]\ntau_s = 1.2\n")
    config = replace(TINY, scenarios=("t_priority",), duration_s=12.0, behaviour=str(preset))
    build_dataset(config, tmp_path / "data", workers=1)
    pinned = json.loads((tmp_path / "data" / "config.json").read_text())
    assert pinned["behaviour"]["mine"]["drivers"]["tau_s"]["mean"] == 1.2
    build_dataset(config, tmp_path / "data", workers=1)  # the same: continued
    preset.write_text("[drivers]\ntau_s = 1.5\n")
    with pytest.raises(ConfigError, match="made with another config"):
        build_dataset(config, tmp_path / "data", workers=1)
