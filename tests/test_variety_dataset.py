"""Datasets of many intersections: the sample policy, splits by intersection that leak no
junction, a family dataset through real SUMO (member parameters in run.json and the
manifest), and `eval`'s moving-sample and in-distribution / held-out columns."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from sapi_sumo.cli import main as cli
from sapi_sumo.config import ConfigError, replace
from sapi_sumo.data.builder import build_dataset
from sapi_sumo.data.config import DatasetConfig
from sapi_sumo.data.plan import plan, prepare_networks
from sapi_sumo.data.policy import apply_policy, shard_policy, still_mask
from sapi_sumo.data.schema import FUTURE_STEPS, HISTORY_STEPS, SPLITS
from sapi_sumo.sumo.binaries import binary
from sapi_sumo.sumo.netreader import read_lane_graph

FAMILY = DatasetConfig(
    family="urban",
    members=4,
    densities=("medium",),
    runs_per_density=2,
    warmup_s=40.0,
    duration_s=20.0,
    split_by="intersection",
    seen_test_runs=1,
    split_fractions=(0.5, 0.25, 0.25),
    rows_per_group=64,
)


def _table(movement, still, stops) -> pa.Table:
    """A stand-in samples table with the columns the policy reads."""
    n = len(movement)
    hist = np.zeros((n, HISTORY_STEPS, 2), np.float32)
    fut = np.zeros((n, FUTURE_STEPS, 2), np.float32)
    fut[~np.asarray(still), :, 1] = np.arange(1, FUTURE_STEPS + 1)  # moving ones drive ahead
    return pa.table(
        {
            "sample_id": [f"run/v{i}/{i}" for i in range(n)],
            "movement": list(movement),
            "stops_future": list(stops),
            "history_xy_m": pa.FixedSizeListArray.from_arrays(pa.array(hist.ravel()), 24),
            "future_xy_m": pa.FixedSizeListArray.from_arrays(pa.array(fut.ravel()), 30),
        }
    )


def test_still_mask_is_the_whole_window_within_a_metre():
    hist = np.zeros((3, HISTORY_STEPS, 2))
    fut = np.zeros((3, FUTURE_STEPS, 2))
    fut[1, -1, 1] = 0.99  # creeps less than a metre: still
    fut[2, -1, 1] = 1.01
    assert still_mask(hist, fut).tolist() == [True, True, False]


def test_policy_drops_stills_balances_and_counts():
    rng = np.random.default_rng(0)
    n = 400
    movement = rng.choice(["left", "straight", "right", "none"], n, p=[0.1, 0.6, 0.2, 0.1])
    still = rng.random(n) < 0.35
    stops = still | (rng.random(n) < 0.3)
    table = _table(movement, still, stops)
    out = apply_policy(table, DatasetConfig(keep_still_share=0.25))
    kept_still = still_mask(
        np.asarray(out["history_xy_m"].combine_chunks().flatten()).reshape(-1, 12, 2),
        np.asarray(out["future_xy_m"].combine_chunks().flatten()).reshape(-1, 15, 2),
    )
    assert kept_still.sum() == round(0.25 * still.sum()) and (~kept_still).sum() == (~still).sum()
    ids = out["sample_id"].to_pylist()
    assert ids == sorted(ids, key=lambda s: int(s.rsplit("/", 1)[1]))  # rows keep their order
    assert out.equals(apply_policy(table, DatasetConfig(keep_still_share=0.25)))  # deterministic
    counts = shard_policy(out.schema)
    assert counts["before"]["total"] == n and counts["after"]["total"] == out.num_rows
    assert counts["before"]["still"] == still.sum() and counts["after"]["still"] == kept_still.sum()

    balanced = apply_policy(table, DatasetConfig(balance_movements=1.0, balance_stops=1.5))
    moves = balanced["movement"].to_pylist()
    per = {m: moves.count(m) for m in ("left", "straight", "right")}
    assert max(per.values()) <= min(per.values()) * 1.5 + 1
    assert moves.count("none") <= (movement == "none").sum()
    with pytest.raises(ConfigError):
        from sapi_sumo.config import dataclass_from_table

        dataclass_from_table(DatasetConfig, {"balance_movements": 0.5}, "p.toml", "dataset")


def _split_networks(tasks) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {s: set() for s in SPLITS}
    for t in tasks:
        out[t.split].add(t.network)
    return out


def test_split_by_intersection_keeps_held_out_members_out_of_training(tmp_path):
    config = replace(FAMILY, members=12, runs_per_density=3, split_fractions=(0.6, 0.2, 0.2))
    tasks = plan(config, tmp_path)
    nets = _split_networks(tasks)
    held_out = (nets["val"] | nets["test"]) - nets["train"]
    assert len(nets["train"]) == 7 and len(held_out) == 5
    assert not nets["val"] & nets["train"]  # validation: unseen intersections only
    assert nets["test"] & nets["train"]  # test also holds runs of training members ...
    for t in tasks:  # ... one run per training member and density, never a trained run
        if t.network in nets["train"]:
            assert t.split in ("train", "test")
    assert plan(config, tmp_path) == tasks  # deterministic
    none_seen = plan(replace(config, seen_test_runs=0), tmp_path)
    nets0 = _split_networks(none_seen)
    assert not nets0["train"] & (nets0["val"] | nets0["test"])
    with pytest.raises(ConfigError, match="seen_test_runs"):
        from sapi_sumo.config import dataclass_from_table

        dataclass_from_table(DatasetConfig, {"seen_test_runs": 1}, "p.toml", "dataset")


@pytest.fixture(scope="module")
def big_grid(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("grid7") / "city.net.xml"
    subprocess.run(
        [
            binary("netgenerate"),
            "--grid",
            "--grid.number",
            "7",
            "--grid.length",
            "150",
            "--grid.attach-length",
            "60",
            "-o",
            str(path),
        ],
        check=True,
        capture_output=True,
    )
    return path


def test_split_by_intersection_of_city_crops_leaks_no_junction(big_grid, tmp_path):
    # C1 lies next to B1: their crops share junctions, so they must share a split
    config = DatasetConfig(
        net=str(big_grid),
        crop_radius_m=80.0,
        junctions=("B1", "C1", "E1", "B4", "E4"),
        densities=("medium",),
        runs_per_density=1,
        split_by="intersection",
        split_fractions=(0.5, 0.25, 0.25),
    )
    tasks = plan(config, tmp_path)
    assert prepare_networks(tasks, 2) == 5
    split_of = {t.network: t.split for t in tasks}
    assert split_of["city-B1"] == split_of["city-C1"]
    junctions: dict[str, set[str]] = {s: set() for s in SPLITS}
    for t in tasks:
        junctions[t.split] |= set(read_lane_graph(t.scenario.network).junctions)
    assert all(junctions[s] for s in SPLITS)
    for a in SPLITS:
        for b in SPLITS:
            if a < b:
                assert not junctions[a] & junctions[b], (a, b, junctions[a] & junctions[b])


@pytest.fixture(scope="module")
def family_data(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("variety") / "fam"
    config = replace(FAMILY, keep_still_share=0.0, balance_movements=3.0)
    build_dataset(config, root, workers=2, profile="tests")
    return root


def test_family_dataset_records_members_policy_and_held_out(family_data):
    manifest = json.loads((family_data / "manifest.json").read_text())
    inter = manifest["intersections"]
    assert inter["split_by"] == "intersection" and len(inter["members"]) == 4
    assert set(inter["held_out"]).isdisjoint(inter["trained_on"])
    assert len(inter["trained_on"]) == 2 and len(inter["held_out"]) == 2
    member = inter["members"]["urban-0000"]
    assert member["family"] == "urban" and member["legs"][0]["angle_deg"] >= 0
    policy = manifest["policy"]
    assert policy["settings"]["keep_still_share"] == 0.0
    assert policy["after"]["still"] == 0 < policy["before"]["still"]
    assert policy["after"]["total"] == manifest["counts"]["total"] < policy["before"]["total"]
    run = json.loads(next((family_data / "tracks").glob("urban-0001-*/run.json")).read_text())
    assert run["scenario"]["member"]["seed"] == 1 and run["scenario"]["sources"]
    assert (family_data / "networks" / "urban-0001" / "urban-0001.net.xml").is_file()
    for shard in manifest["shards"]:  # no still sample is left in any shard
        table = pq.read_table(family_data / shard["path"], columns=["history_xy_m", "future_xy_m"])
        n = table.num_rows
        h = np.asarray(table["history_xy_m"].combine_chunks().flatten()).reshape(n, 12, 2)
        f = np.asarray(table["future_xy_m"].combine_chunks().flatten()).reshape(n, 15, 2)
        assert not still_mask(h, f).any()


def test_eval_reports_moving_seen_and_held_out_side_by_side(family_data, tmp_path):
    profile = tmp_path / "p.toml"
    profile.write_text("[train]\nepochs = 1\nbatch_size = 16\nworkers = 0\ndevice = 'cpu'\n")
    run = tmp_path / "cv"
    argv = ["train", "--model", "constant_velocity", "--profile", str(profile)]
    assert cli(argv + ["--data", str(family_data), "--run", str(run)]) == 0
    report = tmp_path / "report"
    assert (
        cli(["eval", "--data", str(family_data), "--runs", str(run), "--report", str(report)]) == 0
    )
    results = json.loads((report / "results.json").read_text())
    subsets = results["models"][0]["subsets"]
    assert set(subsets) == {"moving", "seen", "held_out", "seen_moving", "held_out_moving"}
    assert subsets["seen"]["count"] + subsets["held_out"]["count"] == results["dataset"]["samples"]
    assert subsets["seen"]["count"] > 0 and subsets["held_out"]["count"] > 0
    md = (report / "results.md").read_text()
    assert "## Moving samples" in md and "## In-distribution and held-out intersections" in md
