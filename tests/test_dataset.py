"""The dataset builder on real SUMO runs: shards, splits, determinism, resume, bad input."""

import json
import shutil

import numpy as np
import pyarrow.dataset as pads
import pyarrow.parquet as pq
import pytest
from conftest import TINY

from sapi_sumo.config import ConfigError, replace
from sapi_sumo.data.builder import build_dataset
from sapi_sumo.data.schema import SPLITS, schema_metadata


def load(root, split=None):
    files = sorted(root.glob(f"{split or '*'}/*.parquet"))
    return pq.ParquetDataset([str(f) for f in files]).read() if files else None


def test_manifest_lists_every_shard(tiny_dataset):
    manifest = json.loads((tiny_dataset / "manifest.json").read_text())
    assert manifest["raster_shape"] == [12, 2, 96, 48]
    assert {s["split"] for s in manifest["shards"]} == set(SPLITS)
    assert sum(s["rows"] for s in manifest["shards"]) == manifest["counts"]["total"] > 100
    for shard in manifest["shards"]:
        path = tiny_dataset / shard["path"]
        assert pq.read_metadata(path).num_rows == shard["rows"]
        assert len(shard["sha256"]) == 64
    assert manifest["versions"]["sumo"].startswith("1.")
    assert manifest["config"]["dataset"]["stride_steps"] == TINY.stride_steps
    assert set(manifest["counts"]["junction_kind"]) == {"four_leg", "t"}


def test_samples_have_the_documented_shapes_and_frames(tiny_dataset):
    table = load(tiny_dataset)
    meta = schema_metadata(table.schema, "shard")
    assert meta["raster_shape"] == [12, 2, 96, 48]
    raster = np.frombuffer(table["raster"].combine_chunks().buffers()[1], np.uint8).reshape(
        -1, 12, 2, 96, 48
    )
    assert len(raster) == table.num_rows
    assert set(np.unique(raster[:, :, 0])) <= {0, 255}  # LRA is a mask
    assert (raster[:, :, 0] > 0).any(axis=(2, 3)).all()  # every frame shows the target's lane
    hist = table["history_xy_m"].combine_chunks().flatten().to_numpy().reshape(-1, 12, 2)
    fut = table["future_xy_m"].combine_chunks().flatten().to_numpy().reshape(-1, 15, 2)
    assert np.allclose(hist[:, -1], 0.0)
    # The sample frame looks along the heading: history lies behind (y < 0) when moving.
    moving = table["speed_mps"].to_numpy() > 5
    assert (hist[moving, 0, 1] < 0).mean() > 0.95
    assert np.isfinite(fut).all()
    assert set(table["movement"].to_pylist()) <= {"left", "straight", "right", "u_turn", "none"}
    assert {"left", "straight", "right"} <= set(table["movement"].to_pylist())


def test_splits_are_by_run_and_vehicle(tiny_dataset):
    table = load(tiny_dataset)
    runs = {}
    vehicles = {}
    for split, run, vid in zip(
        table["split"].to_pylist(),
        table["run_id"].to_pylist(),
        table["vehicle_id"].to_pylist(),
        strict=True,
    ):
        runs.setdefault(run, set()).add(split)
        vehicles.setdefault((run, vid), set()).add(split)
    assert all(len(s) == 1 for s in runs.values())
    assert all(len(s) == 1 for s in vehicles.values())
    per_split = {sp: {r for r, s in runs.items() if sp in s} for sp in SPLITS}
    # 5 runs per (scenario, density): 3 train, 1 val, 1 test
    assert [len(per_split[s]) for s in SPLITS] == [6, 2, 2]


def test_standard_parquet_readers_need_no_package(tiny_dataset):
    ds = pads.dataset(str(tiny_dataset / "train"), format="parquet")
    assert ds.count_rows() > 0
    assert "raster" in ds.schema.names


def test_same_config_same_bytes(tiny_dataset, tmp_path):
    config = replace(TINY, scenarios=("t_priority",))
    a = build_dataset(config, tmp_path / "a", workers=1, profile="tests")
    b = build_dataset(config, tmp_path / "b", workers=1, profile="tests")
    assert [s["sha256"] for s in a["shards"]] == [s["sha256"] for s in b["shards"]]
    assert [s["sha256"] for s in a["shards"]] == [
        s["sha256"]
        for s in json.loads((tiny_dataset / "manifest.json").read_text())["shards"]
        if s["scenario"] == "t_priority"
    ]


def test_killed_build_resumes_to_the_same_manifest(tmp_path):
    config = replace(TINY, scenarios=("t_priority",))
    root = tmp_path / "d"
    full = build_dataset(config, root, workers=1, profile="tests")
    # a kill after two shards: the rest, the manifest and a half-written temp file are gone
    for shard in full["shards"][2:]:
        (root / shard["path"]).unlink()
    (root / "manifest.json").unlink()
    (root / "train" / ".partial.parquet.tmp-1").write_bytes(b"PAR1 half")
    shutil.rmtree(root / "tracks" / full["shards"][-1]["run_id"])
    again = build_dataset(config, root, workers=1, profile="tests")
    assert again == full


def test_other_config_into_same_folder_is_refused(tmp_path):
    config = replace(TINY, scenarios=("t_priority",), runs_per_density=3)
    root = tmp_path / "d"
    build_dataset(config, root, workers=1, profile="tests")
    with pytest.raises(ConfigError, match="another config"):
        build_dataset(replace(config, stride_steps=2), root, workers=1, profile="tests")
    m = build_dataset(
        replace(config, stride_steps=2), root, workers=1, profile="tests", overwrite=True
    )
    assert m["config"]["dataset"]["stride_steps"] == 2


def test_a_truncated_shard_is_rebuilt_by_the_next_build(tmp_path, caplog):
    config = replace(TINY, scenarios=("t_priority",), runs_per_density=3)
    root = tmp_path / "d"
    m = build_dataset(config, root, workers=1, profile="tests")
    path = root / m["shards"][0]["path"]
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    assert build_dataset(config, root, workers=1, profile="tests") == m  # its own file
    assert f"{path}: sha256" in caplog.text and "rebuilding it" in caplog.text


def test_max_samples_cuts_splits_exactly(tmp_path):
    config = replace(TINY, scenarios=("t_priority",), max_samples={"train": 50, "val": 7})
    m = build_dataset(config, tmp_path / "d", workers=1, profile="tests")
    assert m["counts"]["split"]["train"] == 50 and m["counts"]["split"]["val"] == 7
    again = build_dataset(config, tmp_path / "d", workers=1, profile="tests")
    assert again == m


def test_parallel_workers_give_the_same_shards(tmp_path):
    config = replace(TINY, scenarios=("t_priority",), runs_per_density=3)
    one = build_dataset(config, tmp_path / "one", workers=1, profile="tests")
    two = build_dataset(config, tmp_path / "two", workers=2, profile="tests")
    assert [s["sha256"] for s in one["shards"]] == [s["sha256"] for s in two["shards"]]
