"""Shared fixtures: one tiny real dataset (real SUMO runs, real shards) per test session."""

from pathlib import Path

import pytest

from sapi_sumo.data.builder import build_dataset
from sapi_sumo.data.config import DatasetConfig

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
