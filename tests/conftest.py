"""Shared fixtures: one tiny real dataset (real SUMO runs, real shards) per test session, runs
trained on it for a few batches, and the report of those runs."""

from pathlib import Path

import pytest

from sapi_sumo.data.builder import build_dataset
from sapi_sumo.data.config import DatasetConfig
from sapi_sumo.learn.train import train
from sapi_sumo.learn.train_config import TrainConfig
from sapi_sumo.report.build import write_report

# Small enough for seconds: one T junction and one four-leg junction, 5 runs each (3/1/1 split).
TINY = DatasetConfig(
    scenarios=("t_priority", "four_leg_signalised"),
    densities=("medium",),
    runs_per_density=5,
    warmup_s=40.0,
    duration_s=24.0,
    stride_steps=4,
    rows_per_group=64,
)


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("data") / "tiny"
    build_dataset(TINY, root, workers=1, profile="tests")
    return root


@pytest.fixture(scope="session")
def runs(tiny_dataset, tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("runs")
    train(tiny_dataset, root / "cv-tiny", "constant_velocity", TrainConfig(device="cpu"))
    short = TrainConfig(
        epochs=1, batch_size=16, max_train_batches_per_epoch=2, device="cpu", seed=0
    )
    train(tiny_dataset, root / "sapi-tiny", "sapi", short)
    train(tiny_dataset, root / "k6-tiny", "sapi_k6", short)
    return {"cv": root / "cv-tiny", "sapi": root / "sapi-tiny", "k6": root / "k6-tiny"}


@pytest.fixture(scope="session")
def report(runs, tiny_dataset, tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("reports") / "tiny"
    results = write_report([runs["sapi"], runs["cv"], runs["k6"]], tiny_dataset, out, device="cpu")
    return out, results
