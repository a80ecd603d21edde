"""Training on several datasets: row groups drawn per epoch by weight (data/mix.py)."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from synthetic_dataset import write_synthetic_dataset

from sapi_sumo.config import ConfigError
from sapi_sumo.data.manifest import open_dataset
from sapi_sumo.data.mix import MixedStream, group_counts
from sapi_sumo.learn.run_folder import read_run_config
from sapi_sumo.learn.train import train
from sapi_sumo.learn.train_config import TrainConfig


@pytest.fixture(scope="module")
def two(tmp_path_factory):
    root = tmp_path_factory.mktemp("mix")
    big = write_synthetic_dataset(root / "big", rows_per_group=16, name="big")  # 18 groups
    small = write_synthetic_dataset(
        root / "small", splits={"train": (1, 16), "val": (1, 16)}, seed=1, name="small"
    )  # 1 train group
    return open_dataset(big), open_dataset(small)


@pytest.mark.parametrize(
    "sizes, weights, counts",
    [
        ([18, 1], [18, 1], [18, 1]),  # proportional: every group once
        ([18, 1], [1, 1], [10, 9]),  # 19 slots, halves: largest remainders
        ([3, 3], [1, 0], [6, 0]),
        ([4, 2, 1], [1, 1, 1], [3, 2, 2]),
    ],
)
def test_group_counts(sizes, weights, counts):
    assert group_counts(sizes, weights) == counts
    assert sum(counts) == sum(sizes)


def test_an_epoch_draws_groups_by_weight(two):
    big, small = two
    plain = MixedStream([big, small], None, "train", 8, seed=3)
    plain.set_epoch(1)
    units = plain.epoch_units()
    assert sorted(units) == sorted(plain.units[0] + plain.units[1])  # each group once
    even = MixedStream([big, small], [1.0, 1.0], "train", 8, seed=3)
    even.set_epoch(1)
    drawn = Counter(u[0] for u in even.epoch_units())
    assert drawn == {0: 10, 1: 9}  # the one small group nine times
    assert even.epoch_units() == even.epoch_units()  # a function of (seed, epoch)
    even.set_epoch(2)
    assert even.epoch_units() != plain.epoch_units()
    seen = np.concatenate([b["index"].numpy() for b in even])
    offset = plain.units[1][0][3]  # the small dataset's samples come after the big one's
    assert (seen >= offset).sum() == 9 * 16 and len(seen) == 19 * 16
    assert even.num_batches() == len(list(even))


def test_training_on_two_datasets(two, tmp_path):
    big, small = two
    config = TrainConfig(epochs=1, batch_size=16, max_train_batches_per_epoch=2, device="cpu",
                         data_weights=(1.0, 1.0))  # fmt: skip
    summary = train([big.root, small.root], tmp_path / "run", "sapi", config)
    assert summary["epochs_done"] == 1
    resolved = read_run_config(tmp_path / "run")
    assert resolved["dataset"]["name"] == "big+small"
    assert [d["name"] for d in resolved["datasets"]] == ["big", "small"]


def test_datasets_that_do_not_fit_together(two, tmp_path):
    big, small = two
    other = write_synthetic_dataset(tmp_path / "other", raster_hw=(16, 16))
    config = TrainConfig(epochs=1, device="cpu")
    with pytest.raises(ConfigError, match="must match"):
        train([big.root, other], tmp_path / "r1", "sapi", config)
    with pytest.raises(ConfigError, match="2 weights for 3"):
        train([big.root, small.root, big.root], tmp_path / "r2", "sapi",
              TrainConfig(device="cpu", data_weights=(1.0, 2.0)))  # fmt: skip
    with pytest.raises(ConfigError, match="data_weights"):
        MixedStream([big, small], [0.0, 0.0], "train", 8)
