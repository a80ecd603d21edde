"""A short SAPI training on the tiny REAL dataset (SUMO-made shards) lowers validation loss."""

from sapi_sumo.learn.run_folder import read_metrics
from sapi_sumo.learn.train import train
from sapi_sumo.learn.train_config import TrainConfig


def test_sapi_learns_on_real_sumo_samples(tiny_dataset, tmp_path):
    config = TrainConfig(
        epochs=4,
        batch_size=32,
        lr=0.003,
        early_stopping_patience=0,
        seed=1,
        device="cpu",
        num_threads=2,
    )
    summary = train(tiny_dataset, tmp_path / "run", "sapi", config)
    assert summary["finished"]
    rows = read_metrics(tmp_path / "run")
    first, last = float(rows[0]["val_loss"]), float(rows[-1]["val_loss"])
    assert last < 0.6 * first, (first, last)
    assert float(rows[-1]["val_ade_6s"]) < float(rows[0]["val_ade_6s"])
    for name in (
        "config.json",
        "metrics.csv",
        "curves.png",
        "checkpoint_best.pt",
        "checkpoint_last.pt",
    ):
        assert (tmp_path / "run" / name).is_file()
