"""Train a model of the zoo on a dataset folder; write a run folder.

    train("data/tiny", "runs/sapi-tiny", "sapi", TrainConfig(epochs=3))

Run folder:
    config.json          resolved config: model config, TrainConfig, dataset name/path/hash
    metrics.csv          one row per epoch; epoch 0 = the untrained model on validation
    curves.png           losses and validation ADE per epoch
    checkpoint_last.pt   everything needed to resume (model, optimiser, step, RNG, ...)
    checkpoint_best.pt   the weights of the epoch with the lowest validation 6 s ADE

Choices: AdamW (weight_decay 0 = Adam) at the paper's lr 0.003 with a linear warm-up and a
cosine decay (`lr_at`, a pure function of the step); Huber loss on per-step displacement
(losses.py); early stopping on validation ADE. The shuffle of each epoch is a function of
(seed, epoch), so a resumed run sees the same batches as an uninterrupted one.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import random
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from itertools import islice
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from sapi_sumo import __version__
from sapi_sumo.checkpoint import capture_rng, load_checkpoint, restore_rng, save_checkpoint
from sapi_sumo.config import ConfigError, dataclass_from_table, require, to_dict
from sapi_sumo.data.reader import DatasetInfo, make_loader, open_dataset
from sapi_sumo.io import FolderClaim, FolderKind, atomic_write_text, claim_folder, read_json
from sapi_sumo.losses import huber_loss
from sapi_sumo.metrics import MetricAccumulator
from sapi_sumo.models.registry import create_model
from sapi_sumo.plots import line_chart, save_png

log = logging.getLogger(__name__)

METRICS_COLUMNS = (
    "epoch",
    "step",
    "lr",
    "train_loss",
    "val_loss",
    "val_ade_6s",
    "val_fde_6s",
    "seconds",
)
# TrainConfig fields a resumed run must share with the run it continues (others may change)
RESUME_FIXED = (
    "batch_size",
    "lr",
    "weight_decay",
    "lr_schedule",
    "warmup_fraction",
    "min_lr_fraction",
    "huber_delta_m",
    "grad_clip",
    "seed",
    "max_train_batches_per_epoch",
)


@dataclass(frozen=True)
class TrainConfig:
    """The `[train]` table of a profile."""

    epochs: int = 12
    batch_size: int = 64
    lr: float = 0.003  # paper
    weight_decay: float = 0.0
    lr_schedule: str = "cosine"  # cosine | constant (both after the linear warm-up)
    warmup_fraction: float = 0.05  # of all steps
    min_lr_fraction: float = 0.05  # cosine ends at lr * min_lr_fraction
    huber_delta_m: float = 3.0  # paper's r
    early_stopping_patience: int = 4  # epochs without a better val ADE; 0 = never stop
    grad_clip: float = 5.0  # max gradient norm; 0 = off
    workers: int = 0  # DataLoader worker processes
    seed: int = 0
    device: str = "auto"  # auto | cpu | cuda | cuda:<n>
    amp: bool = True  # mixed precision, CUDA only
    max_train_batches_per_epoch: int = 0  # 0 = all (time-boxing on CPU)
    eval_every_epochs: int = 1
    num_threads: int = 0  # torch CPU threads; 0 = torch default

    def __post_init__(self) -> None:
        for key in ("epochs", "batch_size", "eval_every_epochs"):
            require(getattr(self, key) >= 1, key, getattr(self, key), "must be >= 1")
        for key in (
            "workers",
            "early_stopping_patience",
            "max_train_batches_per_epoch",
            "num_threads",
            "weight_decay",
            "grad_clip",
        ):
            require(getattr(self, key) >= 0, key, getattr(self, key), "must be >= 0")
        for key in ("lr", "huber_delta_m"):
            require(getattr(self, key) > 0, key, getattr(self, key), "must be > 0")
        require(
            self.lr_schedule in ("cosine", "constant"),
            "lr_schedule",
            self.lr_schedule,
            "must be cosine or constant",
        )
        require(
            0 <= self.warmup_fraction < 1,
            "warmup_fraction",
            self.warmup_fraction,
            "must be in [0, 1)",
        )
        require(
            0 <= self.min_lr_fraction <= 1,
            "min_lr_fraction",
            self.min_lr_fraction,
            "must be in [0, 1]",
        )
        require(
            self.device in ("auto", "cpu") or self.device.startswith("cuda"),
            "device",
            self.device,
            "must be auto, cpu or cuda[:n]",
        )


def train_config_from_profile(profile: Mapping[str, Any]) -> tuple[TrainConfig, dict[str, Any]]:
    """(TrainConfig from `[train]`, create_model kwargs from the optional `[model]` table)."""
    source = str(profile.get("_source", "<profile>"))
    config = dataclass_from_table(TrainConfig, profile.get("train", {}), source, "train")
    return config, dict(profile.get("model", {}))


def lr_at(step: int, total_steps: int, config: TrainConfig) -> float:
    """Learning rate of optimiser step `step` (0-based) out of `total_steps`.

    Linear warm-up over the first warmup_fraction of the steps, then constant or a cosine
    decay from lr to lr * min_lr_fraction at the last step.
    """
    warmup = round(config.warmup_fraction * total_steps)
    if step < warmup:
        return config.lr * (step + 1) / warmup
    if config.lr_schedule == "constant":
        return config.lr
    progress = min(1.0, (step - warmup) / max(1, total_steps - 1 - warmup))
    floor = config.lr * config.min_lr_fraction
    return floor + (config.lr - floor) * 0.5 * (1.0 + math.cos(math.pi * progress))


def resolve_device(name: str) -> torch.device:
    """`auto` -> CUDA when available, else CPU; an unavailable CUDA request is an error."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"train.device: {name!r} requested but CUDA is not available")
    return torch.device(name)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


# --------------------------------------------------------------------------------------------
# Small helpers: batches on a device, one validation pass, files written atomically


def _to_device(batch: Mapping[str, torch.Tensor], device: torch.device):
    keys = ("raster", "history", "future")
    return [batch[k].to(device, non_blocking=True) for k in keys]


@torch.no_grad()
def evaluate(
    model: nn.Module,
    batches: Iterable[Mapping[str, torch.Tensor]],
    device: torch.device,
    huber_delta_m: float = 3.0,
) -> dict[str, float]:
    """Mean loss per sample and the paper metrics (metrics.MetricAccumulator) over `batches`."""
    model.eval()
    acc, loss_sum, count = MetricAccumulator(), 0.0, 0
    for batch in batches:
        raster, history, future = _to_device(batch, device)
        pred = model(raster, history).float()
        loss_sum += float(huber_loss(pred, future, huber_delta_m)) * len(future)
        count += len(future)
        acc.update(pred, future)
    return {
        "val_loss": loss_sum / max(count, 1),
        **{f"val_{k}": v for k, v in acc.compute().items()},
    }


def _write_metrics(run_dir: Path, rows: list[dict[str, Any]]) -> None:
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=METRICS_COLUMNS, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(run_dir / "metrics.csv", out.getvalue())


def read_metrics(run_dir: str | Path) -> list[dict[str, float]]:
    """metrics.csv as a list of rows of floats (empty cells -> NaN)."""
    with (Path(run_dir) / "metrics.csv").open() as fh:
        return [
            {k: float(v) if v != "" else math.nan for k, v in row.items()}
            for row in csv.DictReader(fh)
        ]


def _write_curves(run_dir: Path, rows: list[dict[str, Any]]) -> None:
    epochs = [r["epoch"] for r in rows]
    col = lambda key: [float(r[key]) if r[key] != "" else math.nan for r in rows]  # noqa: E731
    losses = line_chart(
        {"train loss": (epochs, col("train_loss")), "val loss": (epochs, col("val_loss"))},
        title="Huber loss (sum over 15 steps)",
        x_label="epoch",
        y_label="loss",
        width=800,
        height=400,
        dashed={"val loss"},
    )
    ade = line_chart(
        {"val ADE 6 s": (epochs, col("val_ade_6s")), "val FDE 6 s": (epochs, col("val_fde_6s"))},
        title="validation displacement error",
        x_label="epoch",
        y_label="metres",
        width=800,
        height=400,
        dashed={"val FDE 6 s"},
    )
    save_png(run_dir / "curves.png", np.vstack([losses, ade]))


def _resolved_config(
    model: nn.Module, config: TrainConfig, dataset: DatasetInfo, profile_source: str | None
) -> dict[str, Any]:
    return to_dict(
        {
            "model": model.config,
            "train": config,
            "dataset": dataset.describe(),
            "profile_source": profile_source,
            "package_version": __version__,
            "torch_version": str(torch.__version__),
        }
    )


RUN_FILES = ("config.json", "metrics.csv", "curves.png", "checkpoint_last.pt", "checkpoint_best.pt")


def _is_legacy_run(path: Path) -> bool:
    config = read_json(path / "config.json")
    return isinstance(config, dict) and {"model", "train", "dataset"} <= set(config)


RUN_FOLDER = FolderKind("run", RUN_FILES, _is_legacy_run)


def _prepare_run_dir(claim: FolderClaim, resolved: dict, resume: bool, overwrite: bool) -> str:
    """Decide what to do with the run folder; returns "fresh", "resume" or "finished".

    - No checkpoint yet (a new folder, or a run killed before its first checkpoint): start
      from the beginning, with or without `resume`; nothing finished is lost.
    - A checkpoint and `overwrite`: delete what this tool wrote there, start afresh.
    - A checkpoint and `resume`: continue, if model, dataset and fixed settings match.
    - A checkpoint of a finished run with the same config: nothing to do ("finished").
    - Otherwise refuse, saying which flag does what.
    """
    run_dir = claim.path
    existing = run_dir / "config.json"
    last = run_dir / "checkpoint_last.pt"
    mode = "fresh"
    if last.is_file():
        old = read_json(existing) or {}
        if overwrite:
            claim.clear()
        elif resume:
            if old.get("model") != resolved["model"]:
                raise ConfigError(f"{existing}: resume with another model config than the run's")
            old_hash = old.get("dataset", {}).get("manifest_sha256")
            if old_hash != resolved["dataset"]["manifest_sha256"]:
                raise ConfigError(f"{existing}: resume on another dataset than the run's")
            changed = [
                k for k in RESUME_FIXED if old.get("train", {}).get(k) != resolved["train"][k]
            ]
            if changed:
                raise ConfigError(f"{existing}: resume with changed train settings {changed}")
            mode = "resume"
        elif _same_run(old, resolved) and _finished(last):
            return "finished"
        else:
            raise ConfigError(
                f"{run_dir}: holds a run; pass --resume to continue it, or --overwrite to "
                "replace it (or choose another --run folder)"
            )
    elif existing.is_file():
        log.info("%s: no checkpoint yet, starting from the beginning", run_dir)
        for name in RUN_FILES:
            (run_dir / name).unlink(missing_ok=True)
    atomic_write_text(existing, json.dumps(resolved, indent=2) + "\n")
    return mode


def _same_run(old: dict, resolved: dict) -> bool:
    """The same model, training settings and dataset (whichever profile file named them)."""
    keys = ("model", "train", "dataset")
    new = json.loads(json.dumps(resolved))
    return all(old.get(k) == new.get(k) for k in keys)


def _finished(checkpoint: Path) -> bool:
    try:
        return bool(load_checkpoint(checkpoint)["extra"].get("finished"))
    except ConfigError:
        return False


# --------------------------------------------------------------------------------------------
# Training


def train_epoch(
    model: nn.Module,
    batches: Iterable[Mapping[str, torch.Tensor]],
    optimizer: torch.optim.Optimizer,
    scaler: torch.amp.GradScaler,
    config: TrainConfig,
    *,
    step: int,
    total_steps: int,
) -> tuple[int, float, float]:
    """One pass over `batches`; returns (step after it, mean train loss, last lr).

    The device is the model's; AMP (float16 autocast + loss scaling) is on when the scaler is.
    """
    device = next(model.parameters()).device
    model.train()
    loss_sum, count, lr = 0.0, 0, lr_at(step, total_steps, config)
    for batch in batches:
        lr = lr_at(step, total_steps, config)
        for group in optimizer.param_groups:
            group["lr"] = lr
        raster, history, future = _to_device(batch, device)
        with torch.autocast(device.type, dtype=torch.float16, enabled=scaler.is_enabled()):
            pred = model(raster, history)  # (B, 15, 2) metres
        loss = huber_loss(pred.float(), future, config.huber_delta_m)
        optimizer.zero_grad(set_to_none=True)
        scaler.scale(loss).backward()
        if config.grad_clip:
            scaler.unscale_(optimizer)  # clip the true gradients, not the scaled ones
            nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
        scaler.step(optimizer)
        scaler.update()
        step += 1
        loss_sum, count = loss_sum + loss.item(), count + 1
        if hasattr(batches, "set_postfix"):  # a tqdm bar
            batches.set_postfix(loss=f"{loss_sum / count:.3f}", lr=f"{lr:.2e}")
    return step, loss_sum / max(count, 1), lr


def train(
    data_dir: str | Path,
    run_dir: str | Path,
    model_name: str,
    config: TrainConfig,
    *,
    model_kwargs: Mapping[str, Any] | None = None,
    resume: bool = False,
    overwrite: bool = False,
    stop_after_epoch: int | None = None,
    profile_source: str | None = None,
) -> dict[str, Any]:
    """Train `model_name` on the train split of `data_dir`, validate on val; write `run_dir`.

    Args:
        model_kwargs: extra create_model arguments (the profile's `[model]` table).
        resume: continue from run_dir/checkpoint_last.pt (same step, optimiser, RNG, shuffle).
        overwrite: replace a run already in run_dir.
        stop_after_epoch: end this call after that epoch (the schedule still spans
            config.epochs), to time-box work and resume later.

    Returns:
        Summary: run_dir, model, epochs_done, step, best_epoch, best_val_ade_6s, finished.
    """
    threads = torch.get_num_threads()
    if config.num_threads:
        torch.set_num_threads(config.num_threads)
    try:
        return _train(
            Path(data_dir),
            Path(run_dir),
            model_name,
            config,
            dict(model_kwargs or {}),
            resume,
            overwrite,
            stop_after_epoch,
            profile_source,
        )
    finally:
        torch.set_num_threads(threads)  # the caller's setting, whatever this run used


def _train(
    data_dir: Path,
    run_dir: Path,
    model_name: str,
    config: TrainConfig,
    model_kwargs: dict[str, Any],
    resume: bool,
    overwrite: bool,
    stop_after_epoch: int | None,
    profile_source: str | None,
) -> dict[str, Any]:
    dataset = open_dataset(data_dir)
    device = resolve_device(config.device)
    seed_everything(config.seed)
    model = create_model(model_name, raster_hw=dataset.raster_hw, **model_kwargs)
    for split in ("train", "val") if model.requires_training else ("val",):
        if dataset.split_rows(split) == 0:
            raise ConfigError(
                f"{dataset.root / 'manifest.json'}: the {split} split has no samples; "
                "nothing to train or validate on"
            )
    resolved = _resolved_config(model, config, dataset, profile_source)
    scratch = ("config.json", "metrics.csv", "curves.png")
    with claim_folder(run_dir, RUN_FOLDER, scratch=scratch) as claim:
        mode = _prepare_run_dir(claim, resolved, resume, overwrite)
        if mode == "finished":
            state = load_checkpoint(run_dir / "checkpoint_last.pt")
            log.info("%s: already trained with this config; kept", run_dir)
            extra = state["extra"]
            return _summary(
                run_dir,
                model_name,
                state["epoch"],
                state["step"],
                extra.get("best_epoch", 0),
                state["best_metric"],
                True,
                skipped=True,
            )
        return _train_loop(
            dataset,
            run_dir,
            model,
            model_name,
            config,
            device,
            resolved,
            mode == "resume",
            stop_after_epoch,
        )


def _train_loop(
    dataset: DatasetInfo,
    run_dir: Path,
    model: nn.Module,
    model_name: str,
    config: TrainConfig,
    device: torch.device,
    resolved: dict[str, Any],
    resume: bool,
    stop_after_epoch: int | None,
) -> dict[str, Any]:
    model.to(device)
    val_loader = make_loader(
        dataset, "val", config.batch_size, shuffle=False, workers=config.workers
    )
    validate = lambda: evaluate(  # noqa: E731
        model, tqdm(val_loader, desc="validate", leave=False), device, config.huber_delta_m
    )

    if not model.requires_training:  # e.g. constant_velocity: a run folder like any other
        row = {"epoch": 0, "step": 0, "lr": 0.0, "train_loss": "", "seconds": 0.0, **validate()}
        _write_metrics(run_dir, [row])
        _write_curves(run_dir, [row])
        for name in ("checkpoint_last.pt", "checkpoint_best.pt"):
            save_checkpoint(
                run_dir / name,
                model=model,
                optimizer=None,
                scheduler_state={},
                step=0,
                epoch=0,
                config=resolved,
                best_metric=row["val_ade_6s"],
                extra={"finished": True, "best_epoch": 0},
            )
        log.info("%s needs no training: val ADE 6 s %.3f m", model_name, row["val_ade_6s"])
        return _summary(run_dir, model_name, 0, 0, 0, row["val_ade_6s"], True)

    pin = device.type == "cuda"
    train_loader = make_loader(
        dataset,
        "train",
        config.batch_size,
        shuffle=True,
        seed=config.seed,
        workers=config.workers,
        pin_memory=pin,
    )
    # with several workers an epoch's batch count can vary by a partial batch or so; the
    # schedule uses epoch 1's count (lr_at clamps past the end)
    train_loader.dataset.set_epoch(1)
    batches = len(train_loader.dataset)
    if config.max_train_batches_per_epoch:
        batches = min(batches, config.max_train_batches_per_epoch)
    total_steps = config.epochs * batches
    optimizer = torch.optim.AdamW(
        model.parameters(), lr=config.lr, weight_decay=config.weight_decay
    )
    use_amp = config.amp and device.type == "cuda"
    scaler = torch.amp.GradScaler(device.type, enabled=use_amp)

    step, epoch_done, best_ade, best_epoch, finished = 0, 0, math.inf, 0, False
    if resume:
        state = load_checkpoint(
            run_dir / "checkpoint_last.pt",
            expected_model=model_name,
            expected_raster_shape=dataset.raster_shape,
        )
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        scaler.load_state_dict(state["extra"].get("scaler") or scaler.state_dict())
        restore_rng(state["rng"])
        step, epoch_done, best_ade = state["step"], state["epoch"], state["best_metric"]
        best_epoch, finished = state["extra"]["best_epoch"], state["extra"]["finished"]
        finished = finished and (state["extra"].get("early_stopped") or epoch_done >= config.epochs)
        rows = [r for r in _read_rows(run_dir) if int(r["epoch"]) <= epoch_done]
        log.info("resuming %s at epoch %d, step %d", run_dir, epoch_done, step)
    else:
        rows = [{"epoch": 0, "step": 0, "lr": 0.0, "train_loss": "", "seconds": 0.0, **validate()}]
        _write_metrics(run_dir, rows)
        log.info(
            "epoch 0 (untrained): val loss %.3f, ADE 6 s %.3f m",
            rows[0]["val_loss"],
            rows[0]["val_ade_6s"],
        )

    def checkpoint(path: Path, with_optimizer: bool, early_stopped: bool = False) -> None:
        save_checkpoint(
            path,
            model=model,
            optimizer=optimizer if with_optimizer else None,
            scheduler_state={"kind": config.lr_schedule, "total_steps": total_steps},
            step=step,
            epoch=epoch,
            config=resolved,
            best_metric=best_ade,
            rng=capture_rng(),
            extra={
                "best_epoch": best_epoch,
                "finished": finished,
                "early_stopped": early_stopped,
                "scaler": scaler.state_dict() if use_amp else {},
            },
        )

    epoch, lr = epoch_done, lr_at(step, total_steps, config)
    while not finished and epoch < config.epochs:
        epoch += 1
        train_loader.dataset.set_epoch(epoch)
        started = time.perf_counter()
        epoch_batches = min(batches, len(train_loader.dataset))
        bar = tqdm(
            islice(train_loader, epoch_batches),
            total=epoch_batches,
            desc=f"epoch {epoch}/{config.epochs}",
            leave=False,
            dynamic_ncols=True,
        )
        step, train_loss, lr = train_epoch(
            model, bar, optimizer, scaler, config, step=step, total_steps=total_steps
        )
        evaluated = epoch % config.eval_every_epochs == 0 or epoch == config.epochs
        val = validate() if evaluated else {"val_loss": "", "val_ade_6s": "", "val_fde_6s": ""}
        rows.append(
            {
                "epoch": epoch,
                "step": step,
                "lr": lr,
                "train_loss": train_loss,
                "seconds": round(time.perf_counter() - started, 3),
                **val,
            }
        )
        log.info(
            "epoch %d/%d step %d: train loss %.3f, val loss %s, val ADE 6 s %s m (%.1f s)",
            epoch,
            config.epochs,
            step,
            rows[-1]["train_loss"],
            _fmt(val["val_loss"]),
            _fmt(val["val_ade_6s"]),
            rows[-1]["seconds"],
        )
        if evaluated and val["val_ade_6s"] < best_ade:
            best_ade, best_epoch = val["val_ade_6s"], epoch
            checkpoint(run_dir / "checkpoint_best.pt", with_optimizer=False)
        stop = (
            bool(config.early_stopping_patience)
            and epoch - best_epoch >= config.early_stopping_patience
        )
        finished = stop or epoch >= config.epochs
        checkpoint(run_dir / "checkpoint_last.pt", with_optimizer=True, early_stopped=stop)
        _write_metrics(run_dir, rows)
        _write_curves(run_dir, rows)
        if stop:
            log.info(
                "early stop: no better val ADE for %d epochs (best %.3f m at epoch %d)",
                epoch - best_epoch,
                best_ade,
                best_epoch,
            )
        if stop_after_epoch is not None and epoch >= stop_after_epoch:
            break
    return _summary(run_dir, model_name, epoch, step, best_epoch, best_ade, finished)


def _fmt(value: Any) -> str:
    return f"{value:.3f}" if isinstance(value, float) else "-"


def _read_rows(run_dir: Path) -> list[dict[str, Any]]:
    if not (run_dir / "metrics.csv").is_file():
        return []
    with (run_dir / "metrics.csv").open() as fh:
        return [dict(r) for r in csv.DictReader(fh)]


def _summary(
    run_dir: Path,
    model: str,
    epochs: int,
    step: int,
    best_epoch: int,
    best_ade: float,
    finished: bool,
    skipped: bool = False,
) -> dict[str, Any]:
    return {
        "skipped": skipped,
        "run_dir": str(run_dir),
        "model": model,
        "epochs_done": epochs,
        "step": step,
        "best_epoch": best_epoch,
        "best_val_ade_6s": best_ade,
        "finished": finished,
    }


# --------------------------------------------------------------------------------------------
# Benchmark: is the loader the bottleneck?


def measure_loader_ratio(
    data_dir: str | Path,
    model_name: str = "sapi",
    batches: int = 20,
    *,
    batch_size: int = 64,
    workers: int = 0,
    warmup_batches: int = 3,
    device: str = "auto",
) -> dict[str, float]:
    """Seconds per training step fed by the real loader vs by the same batches in memory.

    Returns {"real_s_per_step", "memory_s_per_step", "ratio"}; ratio = memory / real, so 1.0
    means the loader costs nothing and < 0.9 means it holds training back by over 10 %.
    """
    dataset, dev = open_dataset(data_dir), resolve_device(device)
    seed_everything(0)
    model = create_model(model_name, raster_hw=dataset.raster_hw).to(dev).train()
    if not model.requires_training:
        raise ConfigError(f"{model_name}: has no parameters to train, nothing to time")
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-4)

    def step_on(batch: Mapping[str, torch.Tensor]) -> None:
        raster, history, future = _to_device(batch, dev)
        loss = huber_loss(model(raster, history), future)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    def timed(source: Iterable[Mapping[str, torch.Tensor]]) -> float:
        iterator = iter(source)
        for batch in islice(iterator, warmup_batches):
            step_on(batch)
        if dev.type == "cuda":
            torch.cuda.synchronize()
        started, count = time.perf_counter(), 0
        for batch in tqdm(islice(iterator, batches), total=batches, desc="timing", leave=False):
            step_on(batch)
            count += 1
        if dev.type == "cuda":
            torch.cuda.synchronize()
        return (time.perf_counter() - started) / max(count, 1)

    loader = make_loader(dataset, "train", batch_size, shuffle=True, seed=0, workers=workers)
    held = list(
        islice(
            make_loader(dataset, "train", batch_size, shuffle=True, seed=0),
            warmup_batches + batches,
        )
    )
    memory = timed(held)
    real = timed(loader)
    return {
        "real_s_per_step": real,
        "memory_s_per_step": memory,
        "ratio": memory / real,
        "batches": float(min(batches, len(held) - warmup_batches)),
    }


__all__ = [
    "TrainConfig",
    "evaluate",
    "lr_at",
    "measure_loader_ratio",
    "read_metrics",
    "resolve_device",
    "train",
    "train_config_from_profile",
]
