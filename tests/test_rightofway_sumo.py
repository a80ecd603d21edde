"""Right of way through real SUMO runs: signal programmes, closures and reroutes, datasets with
each `lra` option (default bytes unchanged), a 3-channel dataset end to end, and what-ifs."""

import json
import subprocess
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import TINY

from sapi_sumo.cli import main as cli
from sapi_sumo.config import ConfigError, replace
from sapi_sumo.data.builder import build_dataset
from sapi_sumo.data.config import DatasetConfig
from sapi_sumo.data.manifest import open_dataset
from sapi_sumo.data.schema import METADATA_KEY
from sapi_sumo.data.shards import read_split_arrays, read_split_table
from sapi_sumo.data.tracks import read_right_of_way, read_run
from sapi_sumo.data.whatif import Edit, edited_stacks, find_sample
from sapi_sumo.learn.evaluate import evaluate_runs
from sapi_sumo.learn.train import train
from sapi_sumo.learn.train_config import TrainConfig
from sapi_sumo.scene.lanegraph import closed_lanes, reachable_segments
from sapi_sumo.scene.raster import RasterConfig, Rasteriser
from sapi_sumo.sumo.binaries import binary
from sapi_sumo.sumo.build import build_network
from sapi_sumo.sumo.closures import Closure
from sapi_sumo.sumo.netreader import read_lane_graph
from sapi_sumo.sumo.runner import RunSpec, run_simulation
from sapi_sumo.sumo.scenario import generic_scenario, load_scenario
from sapi_sumo.sumo.signals import SignalPlan, controlled_links, plan_phases

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
# main's shard bytes of the conftest TINY build (lra did not exist yet), to the byte
MAIN_TINY_SHA256 = {
    "train/four_leg_signalised-medium-r0.parquet": "0dbc211938ed3223788e6846b7936527f21a4764ece2c38b9bf01e2ebb29046e",
    "train/four_leg_signalised-medium-r1.parquet": "a35c08ab4f2ee4ddd3aa730f0af1e64fcd02ed02b4b3aff3d282f6417d6e3959",
    "train/four_leg_signalised-medium-r4.parquet": "49a3dfde4f5b5001e648e544b39b7413b8bce11184c43bb645206e8e55fa6def",
    "train/t_priority-medium-r0.parquet": "f8c16cd0aff270da4ebb2d220de64c1329f0bb98f2ffebbcc35acadcb77f615b",
    "train/t_priority-medium-r3.parquet": "135fd8c8b66961696cf78a7feb0e64d04eb20be60f7e3aea76999600d47c2cb4",
    "train/t_priority-medium-r4.parquet": "a25b6b1b636cc9533ca66303b1e7e3fbc7a0f76aec5bec8637607d4f3995cf7c",
    "val/four_leg_signalised-medium-r2.parquet": "4699b4f361d53084f31868e91079e71d312851e4be75dc39c44cd2e6ecb2142b",
    "val/t_priority-medium-r1.parquet": "269a38dfb393903c0a870aa233b6f4689377b135865ad0137079edd9750897c0",
    "test/four_leg_signalised-medium-r3.parquet": "a132bc6842a6d5ef099d216d1a69732ac2b3e01618ba11a3f461f603022454e7",
    "test/t_priority-medium-r2.parquet": "9f2263818f289d5343d2c3bc90f79c1db3582e70d445d0dd5ddd686978dbcc09",
}
ONE_STEP = TrainConfig(
    epochs=1, batch_size=16, max_train_batches_per_epoch=1, early_stopping_patience=0,
    device="cpu", num_threads=2,
)  # fmt: skip


def scenario_file(folder: Path, extra: str, base: str = "four_leg_signalised") -> Path:
    """The shipped scenario with extra TOML tables appended, as a file in `folder`."""
    path = folder / f"{base}_edit.toml"
    path.write_text((SCENARIOS / f"{base}.toml").read_text() + "\n" + extra)
    return path


def test_default_lra_keeps_mains_bytes(tiny_dataset):
    manifest = json.loads((tiny_dataset / "manifest.json").read_text())
    assert manifest["lra"] == "static" and TINY.lra == "static"
    assert {s["path"]: s["sha256"] for s in manifest["shards"]} == MAIN_TINY_SHA256


@pytest.mark.parametrize("kind", ["fixed", "actuated"])
def test_signal_programme_is_the_one_in_force(kind, tmp_path):
    toml = scenario_file(tmp_path, f'[signal]\nkind = "{kind}"\ncycle_s = 60\nleft = "protected"\n')
    scenario = replace(load_scenario(toml), warmup_s=10.0, duration_s=140.0)
    run_simulation(RunSpec(scenario, "high", 0, tmp_path / "run"))
    graph = read_lane_graph(build_network("four_leg_signalised"))
    plan = SignalPlan(kind=kind, cycle_s=60, left="protected")
    phases = {p.state for p in plan_phases(controlled_links(graph, "C"), plan)}
    signals = pq.read_table(tmp_path / "run" / "signals.parquet").to_pydict()
    assert set(signals["state"]) <= phases and len(set(signals["state"])) >= 4
    assert (tmp_path / "run" / "signal_programme.add.xml").is_file()
    first = sorted(phases)[0]
    starts = [
        t
        for t, s, prev in zip(
            signals["time_s"][1:], signals["state"][1:], signals["state"][:-1], strict=True
        )
        if s == first and prev != first
    ]
    cycles = np.diff(starts)
    if kind == "fixed":
        assert len(cycles) >= 1 and np.allclose(cycles, 60.0, atol=0.5)


def test_closure_errors_name_the_file_and_key_before_any_run(tmp_path, capsys):
    toml = scenario_file(tmp_path, '[[closure]]\nlane = "nope_0"\nbegin_s = 10\n')
    out = tmp_path / "tracks"
    assert cli(["simulate", "--scenario", str(toml), "--out", str(out), "--runs", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "closure.lane" in err[0] and str(toml) in err[0], err
    assert not out.exists()
    bad = scenario_file(tmp_path, '[[closure]]\nlane = "W_in_1"\nbegin_s = 30\nend_s = 20\n')
    with pytest.raises(ConfigError, match=r"closure\[0\]\.end_s"):
        load_scenario(bad)


@pytest.fixture(scope="module")
def grid_net(tmp_path_factory):
    path = tmp_path_factory.mktemp("grid") / "grid.net.xml"
    subprocess.run(
        [binary("netgenerate"), "--grid", "--grid.number", "3", "--grid.length", "150",
         "--default.lanenumber", "2", "--grid.attach-length", "100", "--no-turnarounds",
         "-o", str(path)],
        check=True, capture_output=True,
    )  # fmt: skip
    return path


def test_closed_edge_leaves_every_route_while_closed(grid_net, tmp_path):
    closure = Closure(edge="B1C1", begin_s=50.0, end_s=110.0)
    scenario = replace(
        generic_scenario(grid_net), warmup_s=20.0, duration_s=110.0, closures=(closure,)
    )
    run_simulation(RunSpec(scenario, "high", 0, tmp_path / "run"))
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert meta["closures_unrouted"] == [[50.0, 0], [110.0, 0]]  # everyone found a way round
    run = read_run(tmp_path / "run")
    t, edge, vid = run.columns["time_s"], run.columns["edge_id"], run.columns["vehicle_id"]
    at_close = set(vid[np.isclose(t, 50.0) & ((edge == "B1C1") | np.char.startswith(edge, ":"))])
    assert len(set(vid[(t < 50.0) & (edge == "B1C1")])) >= 3  # a road in use before
    during = (t > 50.0) & (t < 110.0)
    assert set(vid[during & (edge == "B1C1")]) <= at_close
    assert (edge[t > 120.0] == "B1C1").any()  # reopened: traffic comes back
    closures = pq.read_table(tmp_path / "run" / "closures.parquet").to_pydict()
    assert closures["lane_id"] == ["B1C1_0", "B1C1_1"] and closures["end_s"] == [110.0] * 2


def test_closed_lane_is_in_no_recorded_vehicles_lra(tmp_path):
    toml = scenario_file(tmp_path, '[[closure]]\nlane = "W_in_up_1"\nbegin_s = 50\nend_s = 80\n')
    scenario = replace(load_scenario(toml), warmup_s=30.0, duration_s=60.0)
    run_simulation(RunSpec(scenario, "high", 0, tmp_path / "run"))
    run = read_run(tmp_path / "run")
    t, lane = run.columns["time_s"], run.columns["lane_id"]
    times = np.unique(t)
    _, closed = read_right_of_way(tmp_path / "run", times)
    assert [bool(c) for c in closed] == [50.0 <= x < 80.0 for x in times]
    on_at_close = set(run.columns["vehicle_id"][np.isclose(t, 50.0) & (lane == "W_in_up_1")])
    entered = set(run.columns["vehicle_id"][(t > 52.0) & (t < 80.0) & (lane == "W_in_up_1")])
    assert len(set(run.columns["vehicle_id"][(t < 50.0) & (lane == "W_in_up_1")])) >= 2
    assert entered <= on_at_close  # nobody new drives onto the closed lane
    graph = read_lane_graph(build_network("four_leg_signalised"))
    shut = closed_lanes(graph, ["W_in_up_1"])
    window = np.flatnonzero((t >= 50.0) & (t < 80.0))
    assert len(window) > 100
    for i in window:
        segments = reachable_segments(
            graph, lane[i], run.columns["lane_pos_m"][i], run.columns["vclass"][i], closed=shut
        )
        assert "W_in_up_1" not in {s[0] for s in segments}


def small(lra: str) -> DatasetConfig:
    return DatasetConfig(
        scenarios=("four_leg_signalised",), densities=("high",), runs_per_density=3,
        warmup_s=60.0, duration_s=24.0, rows_per_group=64, lra=lra,
    )  # fmt: skip


@pytest.fixture(scope="module")
def lra_datasets(tmp_path_factory):
    root = tmp_path_factory.mktemp("lra")
    out = {}
    for lra in ("signal", "signal_channel"):
        build_dataset(small(lra), root / lra, workers=1, profile="tests")
        out[lra] = root / lra
        train(root / lra, root / f"run-{lra}", "sapi", ONE_STEP)
        out[f"run-{lra}"] = root / f"run-{lra}"
    return out


def test_three_channel_dataset_end_to_end(lra_datasets):
    info = open_dataset(lra_datasets["signal_channel"])
    assert info.raster_shape == (12, 3, 96, 48) and info.lra == "signal_channel"
    shard = info.split_shards("train")[0].path
    meta = json.loads(pq.read_schema(shard).metadata[METADATA_KEY])
    assert meta["raster_shape"] == [12, 3, 96, 48] and meta["lra"] == "signal_channel"
    raster = read_split_arrays(info, "train")["raster"]
    assert set(np.unique(raster[:, :, 2])) > {0, 64}  # red and some green
    results, _ = evaluate_runs([lra_datasets["run-signal_channel"]], info, "test", "cpu")
    assert np.isfinite(results["models"][0]["metrics"]["ade_6s"])
    signal = open_dataset(lra_datasets["signal"])
    assert signal.raster_shape == (12, 2, 96, 48) and signal.lra == "signal"


def test_two_channel_model_refuses_three_channel_data(lra_datasets, tmp_path, capsys):
    argv = ["eval", "--data", str(lra_datasets["signal_channel"])]
    argv += ["--runs", str(lra_datasets["run-signal"]), "--report", str(tmp_path / "rep")]
    assert cli(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "2 raster channels, the dataset has 3" in err[0], err


def pick(info, split, test):
    """The first sample of `split` whose last raster step passes `test`."""
    ids = read_split_table(info, split, ["sample_id"]).column("sample_id").to_pylist()
    raster = read_split_arrays(info, split)["raster"]
    return next(ids[i] for i in range(len(ids)) if test(raster[i, -1]))


def test_whatif_closure_changes_only_channel_0_of_the_closed_region(lra_datasets):
    info = open_dataset(lra_datasets["signal"])
    sample_id = pick(info, "test", lambda f: (f[0] > 0).sum() > 400)
    sample = find_sample(info, sample_id)
    run = read_run(info.root / "tracks" / sample["run_id"])
    last = np.flatnonzero(
        (run.columns["vehicle_id"] == sample["vehicle_id"])
        & np.isclose(run.columns["time_s"], sample["time_s"])
    )[0]
    lane = str(run.columns["lane_id"][last])
    stacks = edited_stacks(info, sample, Edit(close_lanes=(lane,)))
    np.testing.assert_array_equal(stacks.before, sample["raster"])
    changed = stacks.after != stacks.before
    assert changed[-1, 0].any() and not changed[:, 1].any()
    assert (stacks.before[changed] == 255).all() and (stacks.after[changed] == 0).all()
    # the region: the closed lane and what lies downstream of it, in the last step's frame
    region_cfg = replace(RasterConfig(), behind_m=0.0, d_m=1000.0)
    graph = read_lane_graph(stacks.network_file)
    c = run.columns
    region = Rasteriser(graph, region_cfg).render(
        np.array([0]), c["x_m"][[last]], c["y_m"][[last]], c["heading_rad"][[last]],
        np.zeros(1), c["length_m"][[last]], c["width_m"][[last]], [lane], np.zeros(1),
        [str(c["vclass"][last])],
    )[0, 0]  # fmt: skip
    assert not (changed[-1, 0] & (region == 0)).any()


def test_whatif_signal_changes_only_the_signal_channel(lra_datasets, tmp_path, capsys):
    info = open_dataset(lra_datasets["signal_channel"])
    sample_id = pick(info, "test", lambda f: (f[2] == 64).any())
    argv = ["whatif", "--run", str(lra_datasets["run-signal_channel"]), "--data", str(info.root)]
    argv += ["--sample", sample_id, "--signal", "green", "--out", str(tmp_path / "w")]
    assert cli(argv) == 0
    (png,) = (tmp_path / "w").glob("*.png")
    numbers = json.loads(png.with_suffix(".json").read_text())
    changed = numbers["changed_pixels_per_channel"]
    assert changed[0] == 0 and changed[1] == 0 and changed[2] > 0
    assert len(numbers["pred_after_xy_m"]) == 15
    assert cli(argv) == 2  # the same what-if again: refused without --overwrite
    assert "exists" in capsys.readouterr().err
    assert cli([*argv[:-4], "--out", str(tmp_path / "w")]) == 2  # no edit given
