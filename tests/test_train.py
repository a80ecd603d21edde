"""Training: the loss falls, checkpoints round-trip, resume continues exactly, clear errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch
from synthetic_dataset import write_synthetic_dataset

from sapi_sumo.config import ConfigError, dataclass_from_table, load_profile
from sapi_sumo.data.manifest import open_dataset
from sapi_sumo.data.stream import make_loader
from sapi_sumo.learn.checkpoint import load_checkpoint, model_from_checkpoint
from sapi_sumo.learn.loader_ratio import measure_loader_ratio
from sapi_sumo.learn.loss import huber_loss, model_loss, winner_takes_all_loss
from sapi_sumo.learn.run_folder import read_metrics
from sapi_sumo.learn.train import train
from sapi_sumo.learn.train_config import TrainConfig, lr_at, train_config_from_profile
from sapi_sumo.models.multimodal import ModalPrediction

FAST = TrainConfig(epochs=2, batch_size=32, early_stopping_patience=0, num_threads=1)


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("train") / "data"
    return write_synthetic_dataset(root, splits={"train": (3, 96), "val": (1, 64)})


@pytest.fixture(scope="module")
def sapi_run(data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    run = tmp_path_factory.mktemp("runs") / "sapi"
    config = TrainConfig(epochs=5, batch_size=32, lr=0.003, num_threads=1, warmup_fraction=0.1)
    return run, train(data_dir, run, "sapi", config)


# ------------------------------------------------------------------------------------- loss


def test_huber_is_quadratic_then_linear_and_summed_over_steps() -> None:
    target = torch.zeros(2, 15, 2)
    pred = torch.zeros(2, 15, 2)
    pred[0, :, 0] = 1.0  # d = 1 <= 3: 0.5 * 1 per step
    pred[1, :, 1] = 5.0  # d = 5 > 3: 3 * (5 - 1.5) per step
    expected = (15 * 0.5 + 15 * 3 * 3.5) / 2
    assert float(huber_loss(pred, target, 3.0)) == pytest.approx(expected)
    # rotation invariant: the same displacement along a diagonal costs the same
    diag = torch.zeros(1, 15, 2) + 5.0 / math.sqrt(2)
    assert float(huber_loss(diag, torch.zeros(1, 15, 2))) == pytest.approx(15 * 3 * 3.5, rel=1e-5)
    zero = torch.zeros(1, 15, 2, requires_grad=True)
    huber_loss(zero, torch.zeros(1, 15, 2)).backward()
    assert torch.isfinite(zero.grad).all()


@pytest.mark.parametrize(
    ("winner", "offsets_m"),
    [(0, (1.0, 4.0, 9.0)), (2, (7.0, 5.0, 2.0)), (1, (6.0, 0.5, 0.5))],
    ids=["first", "last", "tie_goes_first"],
)
def test_winner_takes_all_trains_only_the_closest_mode(winner, offsets_m) -> None:
    target = torch.zeros(1, 15, 2)
    modes = torch.zeros(1, 3, 15, 2)
    modes[0, :, :, 0] = torch.tensor(offsets_m)[:, None]  # mode k is offsets_m[k] off everywhere
    modes.requires_grad_(True)
    logits = torch.zeros(1, 3, requires_grad=True)
    loss = winner_takes_all_loss(modes, logits, target, 3.0)
    d = offsets_m[winner]
    huber = 0.5 * d * d if d <= 3 else 3 * (d - 1.5)
    assert loss.item() == pytest.approx(15 * huber + math.log(3), rel=1e-6)  # + CE of uniform
    loss.backward()
    moved = modes.grad.abs().sum(dim=(0, 2, 3))
    assert moved[winner] > 0 and moved.sum() == moved[winner]  # only the winner's positions
    assert logits.grad[0, winner] < 0 and (logits.grad[0] > 0).sum() == 2  # raise the winner


def test_model_loss_picks_the_loss_of_the_output() -> None:
    pred, target = torch.randn(4, 15, 2), torch.randn(4, 15, 2)
    assert torch.equal(model_loss(pred, target), huber_loss(pred, target))
    one_mode = ModalPrediction(pred[:, None], torch.zeros(4, 1))  # K = 1: CE is log(1) = 0
    assert float(model_loss(one_mode, target)) == pytest.approx(float(huber_loss(pred, target)))
    with pytest.raises(ValueError, match="logits"):
        model_loss(ModalPrediction(pred[:, None], torch.zeros(4, 2)), target)


def test_lr_schedule_warms_up_then_decays() -> None:
    config = TrainConfig(lr=0.003, warmup_fraction=0.1, min_lr_fraction=0.1)
    lrs = [lr_at(s, 100, config) for s in range(100)]
    assert lrs[0] == pytest.approx(0.0003) and lrs[9] == pytest.approx(0.003)
    assert all(a <= b for a, b in zip(lrs[:10], lrs[1:10], strict=False))
    assert all(a >= b for a, b in zip(lrs[10:], lrs[11:], strict=False))
    assert lrs[-1] == pytest.approx(0.0003)
    constant = TrainConfig(lr_schedule="constant", warmup_fraction=0.0)
    assert {lr_at(s, 50, constant) for s in range(50)} == {constant.lr}


def test_train_config_from_profiles() -> None:
    for name in ("tiny", "default", "paper"):
        config, model_kwargs = train_config_from_profile(load_profile(name))
        assert config.lr == 0.003 and config.huber_delta_m == 3.0
        assert isinstance(model_kwargs, dict)
    with pytest.raises(ConfigError, match="train.epochs"):
        dataclass_from_table(TrainConfig, {"epochs": 1.5}, "x.toml", "train")
    with pytest.raises(ConfigError, match="train.nope: unknown key"):
        dataclass_from_table(TrainConfig, {"nope": 1}, "x.toml", "train")
    with pytest.raises(ConfigError, match="lr_schedule"):
        dataclass_from_table(TrainConfig, {"lr_schedule": "step"}, "x.toml", "train")


# ---------------------------------------------------------------------------------- training


def test_short_training_lowers_validation_loss(sapi_run: tuple[Path, dict]) -> None:
    run, summary = sapi_run
    rows = read_metrics(run)
    assert [int(r["epoch"]) for r in rows] == list(range(6))  # epoch 0 = untrained
    assert rows[-1]["val_loss"] < 0.7 * rows[0]["val_loss"], rows
    assert rows[-1]["val_ade_6s"] < 0.7 * rows[0]["val_ade_6s"]
    assert int(rows[-1]["step"]) == 5 * 9 == summary["step"]  # 288 rows / 32
    assert summary["finished"] and summary["best_val_ade_6s"] == min(
        r["val_ade_6s"] for r in rows[1:]
    )
    for name in (
        "config.json",
        "metrics.csv",
        "curves.png",
        "checkpoint_last.pt",
        "checkpoint_best.pt",
    ):
        assert (run / name).is_file(), name
    resolved = json.loads((run / "config.json").read_text())
    assert resolved["model"]["name"] == "sapi" and resolved["model"]["raster_hw"] == [32, 16]
    assert resolved["train"]["epochs"] == 5 and resolved["dataset"]["name"] == "synthetic"
    assert len(resolved["dataset"]["manifest_sha256"]) == 64


def test_short_multimodal_training_lowers_validation_loss(data_dir: Path, tmp_path: Path) -> None:
    """sapi_k6 through the same loop: its own loss (WTA Huber + CE) falls, so does the ADE of
    its most probable mode, and the checkpoint rebuilds the K = 6 model."""
    config = TrainConfig(epochs=5, batch_size=32, lr=0.003, num_threads=1, warmup_fraction=0.1)
    summary = train(data_dir, tmp_path / "k6", "sapi_k6", config)
    rows = read_metrics(tmp_path / "k6")
    assert rows[-1]["val_loss"] < 0.7 * rows[0]["val_loss"], rows
    assert rows[-1]["val_ade_6s"] < 0.7 * rows[0]["val_ade_6s"]
    assert summary["finished"]
    model = model_from_checkpoint(tmp_path / "k6" / "checkpoint_best.pt")
    assert model.num_modes == 6 and model.config["name"] == "sapi_k6"


def test_checkpoint_save_load_gives_identical_predictions(
    sapi_run: tuple[Path, dict], data_dir: Path
) -> None:
    run, _ = sapi_run
    batch = next(iter(make_loader(open_dataset(data_dir), "val", 16, shuffle=False)))
    state = load_checkpoint(
        run / "checkpoint_last.pt", expected_model="sapi", expected_raster_shape=(12, 2, 32, 16)
    )
    first = model_from_checkpoint(run / "checkpoint_last.pt")
    second = model_from_checkpoint(run / "checkpoint_last.pt")
    with torch.no_grad():
        a = first(batch["raster"], batch["history"])
        b = second(batch["raster"], batch["history"])
    assert torch.equal(a, b)
    assert torch.equal(first.state_dict()["output.weight"], state["model"]["output.weight"])
    assert state["step"] == 45 and state["epoch"] == 5


def test_checkpoint_errors(sapi_run: tuple[Path, dict], tmp_path: Path) -> None:
    run, _ = sapi_run
    with pytest.raises(ConfigError, match=r"missing\.pt: checkpoint not found"):
        load_checkpoint(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint at all")
    with pytest.raises(ConfigError, match=r"junk\.pt: not a checkpoint"):
        model_from_checkpoint(tmp_path / "junk.pt")
    with pytest.raises(ConfigError, match="holds model 'sapi', expected 'lstm'"):
        load_checkpoint(run / "checkpoint_best.pt", expected_model="lstm")
    with pytest.raises(ConfigError, match="built for rasters 32x16 .* expected 96x48"):
        load_checkpoint(run / "checkpoint_best.pt", expected_raster_shape=(96, 48))


def test_resume_matches_uninterrupted_run(data_dir: Path, tmp_path: Path) -> None:
    whole = train(data_dir, tmp_path / "whole", "sapi", FAST)
    part = train(data_dir, tmp_path / "part", "sapi", FAST, stop_after_epoch=1)
    assert part["epochs_done"] == 1 and not part["finished"]
    resumed = train(data_dir, tmp_path / "part", "sapi", FAST, resume=True)
    assert resumed["step"] == whole["step"] == 2 * 9 and resumed["finished"]
    a = load_checkpoint(tmp_path / "whole" / "checkpoint_last.pt")["model"]
    b = load_checkpoint(tmp_path / "part" / "checkpoint_last.pt")["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    rows_a, rows_b = read_metrics(tmp_path / "whole"), read_metrics(tmp_path / "part")
    assert [r["val_loss"] for r in rows_a] == [r["val_loss"] for r in rows_b]


def test_run_folder_refuses_to_mix_runs(data_dir: Path, tmp_path: Path) -> None:
    one = TrainConfig(epochs=1, batch_size=64, num_threads=1, max_train_batches_per_epoch=1)
    train(data_dir, tmp_path / "run", "sapi", one)
    again = train(data_dir, tmp_path / "run", "sapi", one)  # the same finished run: kept
    assert again["skipped"] and again["step"] == 1
    other = TrainConfig(epochs=2, batch_size=64, num_threads=1, max_train_batches_per_epoch=1)
    with pytest.raises(ConfigError, match="holds a run; pass --resume"):
        train(data_dir, tmp_path / "run", "sapi", other)
    with pytest.raises(ConfigError, match="changed train settings"):
        train(data_dir, tmp_path / "run", "sapi", TrainConfig(epochs=1, batch_size=32), resume=True)
    fresh = train(data_dir, tmp_path / "empty", "sapi", one, resume=True)  # nothing to resume
    assert fresh["step"] == 1 and not fresh["skipped"]
    summary = train(data_dir, tmp_path / "run", "sapi", other, overwrite=True)
    assert summary["step"] == 2 and not summary["skipped"]


def test_constant_velocity_writes_run_without_training(data_dir: Path, tmp_path: Path) -> None:
    run = tmp_path / "cv"
    summary = train(data_dir, run, "constant_velocity", FAST)
    assert summary["step"] == 0 and summary["finished"]
    rows = read_metrics(run)
    assert len(rows) == 1 and rows[0]["epoch"] == 0 and rows[0]["val_ade_6s"] > 0
    model = model_from_checkpoint(run / "checkpoint_best.pt", expected_model="constant_velocity")
    assert sum(p.numel() for p in model.parameters()) == 0
    assert json.loads((run / "config.json").read_text())["model"]["name"] == "constant_velocity"


def test_measure_loader_ratio(data_dir: Path) -> None:
    result = measure_loader_ratio(data_dir, "sapi", batches=4, batch_size=32, warmup_batches=1)
    assert result["batches"] == 4  # the same 4 batches timed from memory and from the loader
    assert result["ratio"] > 0 and result["real_s_per_step"] > 0  # timings: bench, not tests
    with pytest.raises(ConfigError, match="nothing to time"):
        measure_loader_ratio(data_dir, "constant_velocity", batches=2)
