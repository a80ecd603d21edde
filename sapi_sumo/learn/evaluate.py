"""Evaluation: a model over batches (the validation pass of training), and trained runs over a
dataset split (what `make eval` reports). Numbers only; report/ writes the report folder.

    metrics = evaluate_batches(model, loader, device)            # during training
    results, preds = evaluate_runs(["runs/sapi"], dataset, "test")  # make eval
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from sapi_sumo.config import ConfigError
from sapi_sumo.data.manifest import DatasetInfo
from sapi_sumo.data.policy import still_mask
from sapi_sumo.data.shards import read_split_table
from sapi_sumo.horizon import STEP_S
from sapi_sumo.learn.allocator import keep_freed_memory
from sapi_sumo.learn.device import resolve_device, to_device
from sapi_sumo.learn.input_use import run_input_use
from sapi_sumo.learn.loss import model_loss
from sapi_sumo.learn.metrics import (
    METRIC_KEYS,
    MULTIMODAL_KEYS,
    MetricAccumulator,
    breakdown,
    multimodal_metrics,
    paper_metrics,
    per_step_errors,
)
from sapi_sumo.learn.predict import BREAKDOWN_COLUMNS, predict_split
from sapi_sumo.learn.run_folder import read_run_config
from sapi_sumo.learn.threads import use_threads
from sapi_sumo.models.multimodal import most_probable
from sapi_sumo.models.registry import model_title, paper_rank
from sapi_sumo.progress import progress

log = logging.getLogger(__name__)


@torch.no_grad()
def evaluate_batches(
    model: nn.Module,
    batches: Iterable[Mapping[str, torch.Tensor]],
    device: torch.device,
    huber_delta_m: float = 3.0,
) -> dict[str, float]:
    """Mean loss per sample ("loss", the model's own: model_loss) and the paper metrics
    (MetricAccumulator, of the most probable mode) over `batches`."""
    model.eval()
    acc, loss_sum, count = MetricAccumulator(), 0.0, 0
    for batch in batches:
        raster, history, future = to_device(batch, device)
        out = model(raster, history)  # (B, 15, 2), or K modes and their logits
        loss_sum += float(model_loss(out, future, huber_delta_m)) * len(future)
        count += len(future)
        acc.update(most_probable(out), future)  # the paper's metrics: the most probable mode
    return {"loss": loss_sum / max(count, 1), **acc.compute()}


def _unique_labels(run_dirs: Sequence[Path]) -> list[str]:
    labels: list[str] = []
    for run_dir in run_dirs:
        base = run_dir.name or "run"
        label, k = base, 2
        while label in labels:
            label, k = f"{base}-{k}", k + 1
        labels.append(label)
    return labels


def _sort_key(entry: Mapping[str, Any]) -> tuple[int, float]:
    """Paper order (constant velocity, LSTM, ResNet34, ablations, SAPI), then 6 s ADE."""
    ade = entry["metrics"]["ade_6s"]
    return paper_rank(entry["model"]), ade if math.isfinite(ade) else math.inf


def sample_subsets(
    dataset: DatasetInfo, split: str, preds: Mapping[str, Any]
) -> dict[str, np.ndarray]:
    """Named (N,) masks the report gives the paper's columns for, besides all samples:
    `moving` (the target moves at least 1 m over its window, data/policy.py's still_mask);
    on a dataset split by intersection also `seen` (networks its train split holds: test
    runs of training intersections, in-distribution) and `held_out` (networks it does not),
    and each of those two on moving samples only (`seen_moving`, `held_out_moving`); on
    imported real data with the `lra_truncated` flag also `moving_not_truncated` (moving, and
    the LRA never cut short by the map's edge in the history)."""
    out = {"moving": ~still_mask(preds["history"], preds["gt"])}
    if "lra_truncated" in preds:
        out["moving_not_truncated"] = out["moving"] & ~np.asarray(preds["lra_truncated"], bool)
    trained_on = dataset.manifest.get("intersections", {}).get("trained_on")
    if trained_on is not None:
        table = read_split_table(dataset, split, ["network"])
        network = np.asarray(table.column("network").to_pylist(), dtype=str)
        out["seen"] = np.isin(network, np.asarray(trained_on, dtype=str))
        out["held_out"] = ~out["seen"]
        out["seen_moving"] = out["seen"] & out["moving"]
        out["held_out_moving"] = out["held_out"] & out["moving"]
    return out


def model_results(
    preds: Mapping[str, Any], label: str, subsets: Mapping[str, np.ndarray] | None = None
) -> dict[str, Any]:
    """The results.json entry of one model from `predict_split` output; `subsets` (named
    sample masks, `sample_subsets`) get the paper's metrics of their own."""
    names = (*BREAKDOWN_COLUMNS, *preds.get("flag_columns", ()))
    groups = {name: preds[name] for name in names}
    config = read_run_config(Path(preds["run_dir"]))
    subset_metrics = {
        name: paper_metrics(preds["pred"][mask], preds["gt"][mask])
        for name, mask in (subsets or {}).items()
    }
    return {
        "label": label,
        "model": preds["model"],
        "title": model_title(preds["model"]),
        "run_dir": preds["run_dir"],
        "checkpoint": preds["checkpoint"],
        "trained_on": config.get("dataset", {}).get("name"),
        "predictions_file": f"predictions/{label}.npz",
        "metrics": paper_metrics(preds["pred"], preds["gt"]),
        # AV2's minADE_K, minFDE_K, miss rate and brier-minFDE over the K modes (K = 1: the
        # prediction itself)
        "multimodal": multimodal_metrics(preds["modes"], preds["mode_probs"], preds["gt"]),
        "per_step_error_m": per_step_errors(preds["pred"], preds["gt"]).tolist(),
        "breakdown": breakdown(preds["pred"], preds["gt"], groups),
        "subsets": subset_metrics,
        "samples_per_s": preds["samples_per_s"],
        "samples_per_s_with_loading": preds["samples_per_s_with_loading"],
    }


def evaluate_runs(
    run_dirs: Sequence[str | Path],
    dataset: DatasetInfo,
    split: str = "test",
    device: str | torch.device = "auto",
    *,
    batch_size: int = 256,
) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """Every run folder's best checkpoint on `split`: (results, predictions by label).

    results: dataset, split, device, the models' entries (`model_results` and the input-use
    check on this split, `input_use`) sorted in the paper's order, metric keys, step. predictions: `predict_split` output per run label.
    """
    if not run_dirs:
        raise ConfigError("no run folders to evaluate")
    keep_freed_memory()  # a batch of 256 rasters as float32 is 113 MB (allocator.py)
    threads = torch.get_num_threads()
    use_threads()  # chosen from the usable cores (threads.py)
    try:
        return _evaluate_runs(run_dirs, dataset, split, resolve_device(device), batch_size)
    finally:
        torch.set_num_threads(threads)


def _evaluate_runs(
    run_dirs: Sequence[str | Path],
    dataset: DatasetInfo,
    split: str,
    dev: torch.device,
    batch_size: int,
) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    paths = [Path(p) for p in run_dirs]
    labels = _unique_labels(paths)
    entries: list[dict[str, Any]] = []
    all_preds: dict[str, dict[str, Any]] = {}
    subsets: dict[str, np.ndarray] | None = None
    for path, label in zip(progress(paths, "evaluate", unit="model"), labels, strict=True):
        preds = predict_split(path, dataset, split, dev, batch_size)
        if all_preds and not np.array_equal(
            next(iter(all_preds.values()))["sample_id"], preds["sample_id"]
        ):
            raise ConfigError(f"{path}: predictions out of order with the other runs")
        all_preds[label] = preds
        if subsets is None:
            subsets = sample_subsets(dataset, split, preds)
        entries.append(model_results(preds, label, subsets))
        # what zeroing each input does on this split, dead units (learn/input_use.py)
        entries[-1]["input_use"] = run_input_use(path, dataset, split, dev)
        log.info(
            "%s (%s): 6 s ADE %.3f m, %.0f samples/s",
            label,
            preds["model"],
            entries[-1]["metrics"]["ade_6s"],
            preds["samples_per_s"],
        )
    entries.sort(key=_sort_key)
    results: dict[str, Any] = {
        "dataset": {**dataset.describe(), "samples": dataset.split_rows(split)},
        "split": split,
        "device": str(dev),
        "run_dirs": [str(p) for p in paths],
        "model_names": [e["model"] for e in entries],
        "metric_keys": list(METRIC_KEYS),
        "multimodal_keys": list(MULTIMODAL_KEYS),
        "step_s": STEP_S,
        "models": entries,
        "subsets": {name: int(mask.sum()) for name, mask in (subsets or {}).items()},
    }
    return results, all_preds


__all__ = ["evaluate_batches", "evaluate_runs", "model_results", "sample_subsets"]
