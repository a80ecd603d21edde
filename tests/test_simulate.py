"""Short real SUMO runs on every shipped network: columns, values, determinism, bad input."""

import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from sapi_sumo.cli import main as cli
from sapi_sumo.config import ConfigError, replace
from sapi_sumo.sumo.runner import TRACK_SCHEMA, RunSpec, run_simulation
from sapi_sumo.sumo.scenario import load_scenario, scenario_names


def short(name: str, **changes):
    return replace(load_scenario(name), **{"warmup_s": 30.0, "duration_s": 20.0, **changes})


def test_libsumo_and_pyarrow_load_in_one_process():
    import libsumo
    import pyarrow

    assert pyarrow.__version__.startswith("23.")
    assert hasattr(libsumo, "start")


@pytest.mark.parametrize("name", scenario_names())
def test_short_run_records_tracks(name, tmp_path):
    spec = RunSpec(short(name), "high", 0, tmp_path / "run")
    result = run_simulation(spec)
    table = pq.read_table(tmp_path / "run" / "tracks.parquet")
    assert table.schema.names == TRACK_SCHEMA.names
    assert table.num_rows == result.vehicle_steps > 100
    for column in ("x_m", "y_m", "heading_rad", "speed_mps", "length_m", "width_m", "lane_pos_m"):
        values = table[column].to_numpy()
        assert np.isfinite(values).all(), column
    times = np.unique(table["time_s"].to_numpy())
    assert times.min() >= 30.0 and np.allclose(np.diff(times), 0.4)
    heading = table["heading_rad"].to_numpy()
    assert (heading > -math.pi - 1e-9).all() and (heading <= math.pi + 1e-9).all()
    assert set(table["vclass"].to_pylist()) <= {
        "passenger",
        "delivery",
        "truck",
        "bus",
        "motorcycle",
    }
    meta = pq.read_schema(tmp_path / "run" / "tracks.parquet").metadata
    assert b"sapi_sumo.run" in meta and str(spec.seed).encode() in meta[b"sapi_sumo.run"]
    for extra in ("signals.parquet", "events.parquet", "run.json", "routes.rou.xml"):
        assert (tmp_path / "run" / extra).is_file()


def test_vehicle_centres_lie_on_lanes(tmp_path):
    """Centres (not bumpers) of vehicles going east sit mid-lane, half a length back."""
    run_simulation(
        RunSpec(short("four_leg_signalised", duration_s=60.0), "high", 0, tmp_path / "run")
    )
    table = pq.read_table(tmp_path / "run" / "tracks.parquet")
    lane = table["lane_id"].to_numpy(zero_copy_only=False)
    heading = table["heading_rad"].to_numpy()
    # eastbound, upstream of the split, not in the middle of a (3 s long) lane change
    east = np.char.startswith(lane.astype(str), "W_in_up_") & (np.abs(heading) < 1e-9)
    assert east.sum() > 50
    index = table["lane_index"].to_numpy()[east]
    y = table["y_m"].to_numpy()[east]
    # 3 lanes 3.5 m wide right of the centre line; lane 0 is the outermost
    assert np.allclose(y, -(3 - index - 0.5) * 3.5, atol=1e-6)
    x = table["x_m"].to_numpy()[east]
    pos = table["lane_pos_m"].to_numpy()[east]
    length = table["length_m"].to_numpy()[east]
    # the lane starts at x = -250; lane position is the front bumper's; the centre is L/2 behind
    assert np.allclose(x + 250.0, pos - length / 2, atol=0.05)


def test_same_seed_same_tracks_other_seed_other_tracks(tmp_path):
    s = short("t_priority")
    a = run_simulation(RunSpec(s, "medium", 0, tmp_path / "a"))
    b = run_simulation(RunSpec(s, "medium", 0, tmp_path / "b"))
    run_simulation(RunSpec(replace(s, seed=s.seed + 1), "medium", 0, tmp_path / "c"))
    assert a.vehicle_steps == b.vehicle_steps
    files = [
        (p / "tracks.parquet").read_bytes()
        for p in (tmp_path / "a", tmp_path / "b", tmp_path / "c")
    ]
    assert files[0] == files[1]
    assert files[0] != files[2]


def test_numeric_density_changes_demand(tmp_path):
    s = short("t_priority")
    low = run_simulation(RunSpec(s, "100", 0, tmp_path / "low"))
    high = run_simulation(RunSpec(s, "900", 0, tmp_path / "high"))
    assert high.vehicle_steps > 2 * low.vehicle_steps


def test_finished_run_is_kept(tmp_path):
    spec = RunSpec(short("t_priority"), "low", 0, tmp_path / "run")
    run_simulation(spec)
    again = run_simulation(spec)
    assert again.skipped


def test_turn_shares_follow_the_scenario(tmp_path):
    s = replace(load_scenario("four_leg_signalised"), warmup_s=0.0, duration_s=600.0)
    run_simulation(RunSpec(s, "medium", 0, tmp_path / "run"))
    ids = set(
        pq.read_table(tmp_path / "run" / "tracks.parquet", columns=["vehicle_id"])[
            "vehicle_id"
        ].to_pylist()
    )
    flows = [vid.rsplit(".", 1)[0] for vid in ids]
    straight = sum(f.endswith("_straight") for f in flows) / len(flows)
    assert 0.5 < straight < 0.7  # the scenario says 0.6; uniform destinations would give 1/3


@pytest.mark.parametrize(
    "argv, message",
    [
        pytest.param(
            ["--scenario", "no_such"], "unknown scenario 'no_such'", id="unknown-scenario"
        ),
        pytest.param(
            ["--scenario", "t_priority", "--density", "-5"],
            "density: '-5' must be a positive",
            id="negative-density",
        ),
        pytest.param(
            ["--scenario", "t_priority", "--density", "lots"],
            "'lots' is neither a level",
            id="non-numeric-density",
        ),
        pytest.param(
            ["--net", "missing.net.xml"],
            "missing.net.xml: network file not found",
            id="missing-net",
        ),
    ],
)
def test_bad_input_is_one_line_error(argv, message, tmp_path, capsys):
    out = tmp_path / "tracks"
    assert cli(["simulate", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_malformed_net_is_one_line_error(tmp_path, capsys):
    bad = tmp_path / "broken.net.xml"
    bad.write_text("<net><edge id='a'>")
    assert cli(["simulate", "--net", str(bad), "--out", str(tmp_path / "tracks")]) == 2
    err = capsys.readouterr().err.strip()
    assert "broken.net.xml: not a valid SUMO network" in err and len(err.splitlines()) == 1


def test_unknown_toml_key_names_file_and_key(tmp_path):
    text = "bogus_key = 3\n" + Path(load_scenario("t_priority").source).read_text()
    path = tmp_path / "mine.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=r"mine.toml: bogus_key: unknown key"):
        load_scenario(path)
    path.write_text(
        text.replace("bogus_key = 3", "").replace("[approach.W]\n", "[approach.W]\nspeed = 3\n")
    )
    with pytest.raises(ConfigError, match=r"mine.toml: approach.W.speed: unknown key"):
        load_scenario(path)
