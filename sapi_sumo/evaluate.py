"""Evaluate run folders on a dataset split and write a report folder.

    preds = predict_split("runs/sapi-default", open_dataset("data/default"))
    results = evaluate_runs(["runs/sapi-default", "runs/cv"], "data/default", "reports/default")

A run folder is one model (train.py's layout); its checkpoint_best.pt is evaluated. The
dataset may differ from the one the run was trained on (another density or network), as long
as its rasters have the same size and resolution.

Report folder (written into a staging folder inside it, then renamed into place, so an
error midway leaves the old report untouched; an existing report is replaced only with
`overwrite`):
    results.json              per model: paper metrics, per-step errors, breakdowns, eval rate
    results.md                the paper-style table, breakdown tables, the paper's Table I
    predictions/<label>.npz   pred (N,15,2), gt (N,15,2), sample_id (N,): the table's source
    error_vs_step.png         mean displacement error against prediction time, per model
    render_<kind>.png         bird's-eye scenario renders of the best model (report.py)
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import torch
from tqdm import tqdm

from sapi_sumo.checkpoint import model_from_checkpoint
from sapi_sumo.config import ConfigError
from sapi_sumo.data.reader import DatasetInfo, make_loader, open_dataset, read_split_table
from sapi_sumo.data.schema import FUTURE_STEPS, STEP_S
from sapi_sumo.io import (
    LOCK,
    MARKER,
    FolderClaim,
    FolderKind,
    check_writable_folder,
    claim_folder,
    read_json,
    refuse_foreign,
    temp_path,
)
from sapi_sumo.metrics import METRIC_KEYS, breakdown, paper_metrics, per_step_errors
from sapi_sumo.plots import line_chart, save_png
from sapi_sumo.report import (
    constant_velocity_xy,
    load_scene,
    pick_examples,
    read_sample_raster,
    render_scenario,
)
from sapi_sumo.train import resolve_device

log = logging.getLogger(__name__)

CHECKPOINT_NAME = "checkpoint_best.pt"
BREAKDOWN_COLUMNS = (
    "junction_kind",
    "control",
    "density",
    "movement",
    "lane_change_future",
    "stops_future",
)
META_COLUMNS = (
    "sample_id",
    "run_id",
    "vehicle_id",
    "time_s",
    "speed_mps",
    "origin_x_m",
    "origin_y_m",
    "origin_heading_rad",
    *BREAKDOWN_COLUMNS,
)
PAPER_ORDER = ("constant_velocity", "lstm", "resnet34", "sapi_no_lra", "sapi_no_traffic", "sapi")
MODEL_TITLES = {
    "constant_velocity": "Constant velocity",
    "lstm": "LSTM",
    "resnet34": "ResNet34",
    "sapi_no_lra": "SAPI w/o LRA",
    "sapi_no_traffic": "SAPI w/o traffic",
    "sapi": "SAPI",
}
PAPER_TABLE_I = {  # Zhang et al. 2023, Table I: proprietary data; a reference, not a target
    "resnet34": {"ade_6s": 4.68},
    "lstm": {"ade_6s": 2.90},
    "sapi_no_lra": {"ade_6s": 2.68},
    "sapi_no_traffic": {"ade_6s": 2.19},
    "sapi": {"ade_6s": 1.84, "fde_6s": 4.32},
}
TABLE_COLUMNS = (
    ("fde_4s", "4 s FDE (m)"),
    ("fde_4s_std", "4 s FDE std"),
    ("fde_6s", "6 s FDE (m)"),
    ("fde_6s_std", "6 s FDE std"),
    ("ade_6s", "6 s ADE (m)"),
    ("miss_rate_2m_6s", "miss rate (>2 m at 6 s)"),
)


# --------------------------------------------------------------------------------------------
# Predictions of one run


def _run_config(run_dir: Path) -> dict[str, Any]:
    path = run_dir / "config.json"
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path}: malformed JSON ({exc})") from None


def _check_resolution(run_dir: Path, dataset: DatasetInfo) -> None:
    """A model is tied to its raster's metres per pixel, not only to its size."""
    trained = _run_config(run_dir).get("dataset", {}).get("metres_per_px")
    here = dataset.metres_per_px
    if trained is not None and math.isfinite(here) and not math.isclose(trained, here):
        raise ConfigError(
            f"{run_dir / 'config.json'}: trained on rasters of {trained} m/px, dataset "
            f"{dataset.root} has {here} m/px"
        )


def _meta_arrays(dataset: DatasetInfo, split: str) -> dict[str, np.ndarray]:
    table = read_split_table(dataset, split, META_COLUMNS)
    out = {}
    for name in META_COLUMNS:
        column = table.column(name)
        if pa.types.is_string(column.type) or pa.types.is_large_string(column.type):
            out[name] = np.asarray(column.to_pylist(), dtype=str)
        else:
            out[name] = column.to_numpy()
    return out


def predict_split(
    run_dir: str | Path,
    dataset: DatasetInfo | str | Path,
    split: str = "test",
    device: str | torch.device = "cpu",
    batch_size: int = 256,
) -> dict[str, Any]:
    """Run a run folder's best checkpoint over a whole split, in split order.

    Returns a dict of
        pred (N, 15, 2) float32, gt (N, 15, 2) float32, history (N, 12, 2) float32: metres in
            the sample frame; sample_id (N,) str; and every column of META_COLUMNS (N,);
        model (registry name), model_config, run_dir (str), checkpoint (str),
        samples_per_s (model time only: host-to-device copy + forward),
        samples_per_s_with_loading (wall time including reading and decoding the shards).

    Raises:
        ConfigError: missing run folder or checkpoint, raster size or resolution of the
            dataset unlike the model's, unknown split; the message names the file.
    """
    run_dir = Path(run_dir)
    info = dataset if isinstance(dataset, DatasetInfo) else open_dataset(dataset)
    if not run_dir.is_dir():
        raise ConfigError(f"{run_dir}: run folder not found")
    checkpoint = run_dir / CHECKPOINT_NAME
    if not checkpoint.is_file():
        raise ConfigError(f"{checkpoint}: checkpoint not found (is {run_dir} a finished run?)")
    _check_resolution(run_dir, info)
    expected = _run_config(run_dir).get("model", {}).get("name")
    if expected is None:
        raise ConfigError(f"{run_dir / 'config.json'}: not a run folder (no model in config.json)")
    dev = resolve_device(device) if isinstance(device, str) else torch.device(device)
    model = model_from_checkpoint(
        checkpoint,
        expected_model=expected,
        expected_raster_shape=info.raster_shape,
        map_location="cpu",
    ).to(dev)
    name = str(model.config["name"])
    rows = info.split_rows(split)
    if rows == 0:
        raise ConfigError(
            f"{info.root / 'manifest.json'}: split {split!r} has no samples; nothing to evaluate"
        )
    pred = np.full((rows, FUTURE_STEPS, 2), np.nan, np.float32)
    gt = np.full((rows, FUTURE_STEPS, 2), np.nan, np.float32)
    history = np.zeros((rows, model.history_steps, 2), np.float32)
    loader = make_loader(info, split, batch_size, shuffle=False, pin_memory=dev.type == "cuda")
    model_s, seen, warmed = 0.0, 0, False
    started = time.perf_counter()
    with torch.inference_mode():
        for batch in tqdm(loader, desc=f"predict {run_dir.name}", leave=False, unit="batch"):
            if not warmed:  # first call: lazy allocations, kernel selection; not timed
                model(batch["raster"][:8].to(dev), batch["history"][:8].to(dev))
                warmed = True
            if dev.type == "cuda":
                torch.cuda.synchronize(dev)
            t0 = time.perf_counter()
            out = model(batch["raster"].to(dev), batch["history"].to(dev)).float().cpu()
            model_s += time.perf_counter() - t0
            index = batch["index"].numpy()
            pred[index] = out.numpy()
            gt[index] = batch["future"].numpy()
            history[index] = batch["history"].numpy()
            seen += len(index)
    wall_s = time.perf_counter() - started
    if seen != rows:
        raise ConfigError(f"{info.root}: split {split!r} yielded {seen} samples, expected {rows}")
    return {
        "pred": pred,
        "gt": gt,
        "history": history,
        **_meta_arrays(info, split),
        "model": name,
        "model_config": dict(model.config),
        "run_dir": str(run_dir),
        "checkpoint": str(checkpoint),
        "samples_per_s": rows / model_s if model_s > 0 else math.nan,
        "samples_per_s_with_loading": rows / wall_s if wall_s > 0 else math.nan,
    }


# --------------------------------------------------------------------------------------------
# Results of several runs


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
    rank = PAPER_ORDER.index(entry["model"]) if entry["model"] in PAPER_ORDER else len(PAPER_ORDER)
    ade = entry["metrics"]["ade_6s"]
    return rank, ade if math.isfinite(ade) else math.inf


def model_results(preds: Mapping[str, Any], label: str) -> dict[str, Any]:
    """The results.json entry of one model from `predict_split` output."""
    groups = {name: preds[name] for name in BREAKDOWN_COLUMNS}
    config = _run_config(Path(preds["run_dir"]))
    return {
        "label": label,
        "model": preds["model"],
        "title": MODEL_TITLES.get(preds["model"], preds["model"]),
        "run_dir": preds["run_dir"],
        "checkpoint": preds["checkpoint"],
        "trained_on": config.get("dataset", {}).get("name"),
        "predictions_file": f"predictions/{label}.npz",
        "metrics": paper_metrics(preds["pred"], preds["gt"]),
        "per_step_error_m": per_step_errors(preds["pred"], preds["gt"]).tolist(),
        "breakdown": breakdown(preds["pred"], preds["gt"], groups),
        "samples_per_s": preds["samples_per_s"],
        "samples_per_s_with_loading": preds["samples_per_s_with_loading"],
    }


def _json_safe(obj: Any) -> Any:
    """NaN and inf to None (strict JSON), numpy scalars to Python."""
    if isinstance(obj, Mapping):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _fmt(value: Any, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.{digits}f}"


def markdown_table(models: Sequence[Mapping[str, Any]]) -> str:
    """The paper-style table: one row per model, in the given order."""
    head = ["model", "run", "trained on"] + [title for _, title in TABLE_COLUMNS]
    head += ["samples", "samples/s"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for entry in models:
        m = entry["metrics"]
        cells = [entry["title"], f"`{entry['label']}`", str(entry.get("trained_on") or "-")]
        cells += [_fmt(m[key], 3 if key == "miss_rate_2m_6s" else 2) for key, _ in TABLE_COLUMNS]
        cells += [str(m["count"]), _fmt(entry["samples_per_s"], 0)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _breakdown_table(models: Sequence[Mapping[str, Any]], grouping: str) -> str:
    labels = sorted({key for e in models for key in e["breakdown"][grouping]})
    first = models[0]["breakdown"][grouping]
    head = ["model"] + [f"{lb} (n={first.get(lb, {}).get('count', 0)})" for lb in labels]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for entry in models:
        groups = entry["breakdown"][grouping]
        cells = [entry["title"]] + [
            _fmt(groups[lb]["ade_6s"]) if lb in groups else "-" for lb in labels
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def results_markdown(results: Mapping[str, Any]) -> str:
    """results.md: the main table, the breakdowns (6 s ADE) and the paper's Table I."""
    models = results["models"]
    ds = results["dataset"]
    parts = [
        f"# Evaluation on `{ds['name']}` ({results['split']} split, {ds['samples']} samples)",
        "",
        f"Displacement errors in metres over the {FUTURE_STEPS} future steps of {STEP_S} s; "
        "FDE at 4 s and 6 s with their standard deviation over samples; miss rate = share of "
        f"samples more than 2 m off at 6 s. Device: {results['device']}; samples/s is model "
        "time only (forward pass and copies).",
        "",
        markdown_table(models),
        "",
    ]
    for grouping in BREAKDOWN_COLUMNS:
        parts += [f"## 6 s ADE (m) by {grouping}", "", _breakdown_table(models, grouping), ""]
    parts += [
        "## Paper's Table I, for reference",
        "",
        "Zhang et al. 2023 (arXiv 2306.01812) on their proprietary intersection data: not the "
        "same data, so not a target to match.",
        "",
        "| model | 6 s ADE (m) | 6 s FDE (m) |",
        "|---|---|---|",
    ]
    for name, numbers in PAPER_TABLE_I.items():
        parts.append(
            f"| {MODEL_TITLES[name]} | {_fmt(numbers.get('ade_6s'))} | "
            f"{_fmt(numbers.get('fde_6s'))} |"
        )
    if results.get("renders"):
        parts += ["", "## Scenario renders", ""]
        for kind, render in results["renders"].items():
            parts.append(f"- {kind}: `{render['file']}` (sample `{render['sample_id']}`)")
    return "\n".join(parts) + "\n"


def error_vs_step_chart(models: Sequence[Mapping[str, Any]]) -> np.ndarray:
    """Mean displacement error against prediction time, one line per model."""
    times_s = [STEP_S * (k + 1) for k in range(FUTURE_STEPS)]
    series = {e["title"] + f" ({e['label']})": (times_s, e["per_step_error_m"]) for e in models}
    dashed = {e["title"] + f" ({e['label']})" for e in models if e["model"] == "constant_velocity"}
    return line_chart(
        series,
        title="displacement error against prediction horizon",
        x_label="seconds ahead",
        y_label="mean error (m)",
        width=900,
        height=550,
        dashed=dashed,
    )


# --------------------------------------------------------------------------------------------
# Renders


def _best_index(models: Sequence[Mapping[str, Any]]) -> int:
    """SAPI (its best run) when evaluated, else the model with the lowest 6 s ADE."""

    def ade(i: int) -> float:
        value = models[i]["metrics"]["ade_6s"]
        return value if math.isfinite(value) else math.inf

    sapi = [i for i, e in enumerate(models) if e["model"] == "sapi"]
    return min(sapi or range(len(models)), key=ade)


def _write_renders(
    folder: Path,
    dataset: DatasetInfo,
    split: str,
    entry: Mapping[str, Any],
    preds: Mapping[str, Any],
    cv_pred: np.ndarray,
) -> dict[str, dict[str, Any]]:
    examples = pick_examples(preds, future_xy_m=preds["gt"])
    written = {}
    for kind, index in tqdm(examples.items(), desc="renders", leave=False):
        run_id, time_s = str(preds["run_id"][index]), float(preds["time_s"][index])
        scene = load_scene(dataset.root, run_id, time_s)
        raster = read_sample_raster(dataset, split, index) if scene is None else None
        pred, gt, cv = preds["pred"][index], preds["gt"][index], cv_pred[index]
        errors = np.linalg.norm(pred - gt, axis=-1)
        cv_errors = np.linalg.norm(cv - gt, axis=-1)
        title = f"{kind.replace('_', ' ')}: {entry['title']} ({entry['label']})"
        subtitle = (
            f"6 s ADE {errors.mean():.2f} m, FDE {errors[-1]:.2f} m  (const. vel. "
            f"{cv_errors.mean():.2f} / {cv_errors[-1]:.2f} m)\n{preds['sample_id'][index]}, "
            f"{float(preds['speed_mps'][index]):.1f} m/s"
            + ("" if scene is not None else "  (raster view: no tracks)")
        )
        image = render_scenario(
            origin_xy_m=(float(preds["origin_x_m"][index]), float(preds["origin_y_m"][index])),
            heading_rad=float(preds["origin_heading_rad"][index]),
            history_xy_m=preds["history"][index],
            future_xy_m=gt,
            pred_xy_m=pred,
            cv_xy_m=cv,
            title=title,
            subtitle=subtitle,
            target_id=str(preds["vehicle_id"][index]),
            scene=scene,
            raster=raster,
            raster_metres_per_px=dataset.metres_per_px,
        )
        name = f"render_{kind}.png"
        save_png(folder / name, image)
        written[kind] = {
            "file": name,
            "index": int(index),
            "sample_id": str(preds["sample_id"][index]),
            "model": entry["label"],
            "ade_6s": float(errors.mean()),
            "fde_6s": float(errors[-1]),
            "background": "tracks" if scene is not None else "raster",
        }
    return written


# --------------------------------------------------------------------------------------------
# The report folder


def _is_legacy_report(path: Path) -> bool:
    results = read_json(path / "results.json")
    return isinstance(results, dict) and {"models", "metric_keys"} <= set(results)


REPORT_FOLDER = FolderKind(
    "report",
    (
        "results.json",
        "results.md",
        "error_vs_step.png",
        "render_*.png",
        "predictions/*.npz",
    ),
    _is_legacy_report,
)


def _replace_report(claim: FolderClaim, staging: Path) -> None:
    """Swap the staged report in: delete the old report's files, rename the new ones in."""
    target = claim.path
    for entry in sorted(target.iterdir()):
        if entry.name in (MARKER, LOCK, staging.name):
            continue
        if entry.is_dir():
            shutil.rmtree(entry)
        else:
            entry.unlink()
    for entry in sorted(staging.iterdir()):
        os.replace(entry, target / entry.name)
    staging.rmdir()


def evaluate_runs(
    run_dirs: Sequence[str | Path],
    data_dir: str | Path,
    report_dir: str | Path,
    split: str = "test",
    device: str = "auto",
    *,
    batch_size: int = 256,
    renders: bool = True,
    overwrite: bool = False,
) -> dict[str, Any]:
    """Evaluate every run folder on `split` of `data_dir`; write `report_dir` (see module doc).

    A report folder that exists is replaced only with `overwrite`, only when sapi-sumo wrote
    it and it holds nothing else, and only once the new report is complete.

    Returns:
        The content of results.json (models sorted like the paper's table), plus
        "report_dir" and "markdown_table".
    """
    if not run_dirs:
        raise ConfigError("no run folders to evaluate")
    dataset = open_dataset(data_dir)
    target = Path(report_dir)
    check_writable_folder(target, REPORT_FOLDER)
    if target.is_dir() and any(target.iterdir()):
        refuse_foreign(target, REPORT_FOLDER)
        if not overwrite:
            raise ConfigError(
                f"{target}: a report is already there; pass --overwrite to replace it"
            )
    dev = resolve_device(device)
    paths = [Path(p) for p in run_dirs]
    labels = _unique_labels(paths)
    entries, all_preds = [], {}
    for path, label in zip(tqdm(paths, desc="evaluate", unit="model"), labels, strict=True):
        preds = predict_split(path, dataset, split, dev, batch_size)
        if all_preds and not np.array_equal(
            next(iter(all_preds.values()))["sample_id"], preds["sample_id"]
        ):
            raise ConfigError(f"{path}: predictions out of order with the other runs")
        all_preds[label] = preds
        entries.append(model_results(preds, label))
        log.info(
            "%s (%s): 6 s ADE %.3f m, %.0f samples/s",
            label,
            preds["model"],
            entries[-1]["metrics"]["ade_6s"],
            preds["samples_per_s"],
        )
    order = sorted(range(len(entries)), key=lambda i: _sort_key(entries[i]))
    entries = [entries[i] for i in order]
    results: dict[str, Any] = {
        "dataset": {**dataset.describe(), "samples": dataset.split_rows(split)},
        "split": split,
        "device": str(dev),
        "run_dirs": [str(p) for p in paths],
        "model_names": [e["model"] for e in entries],
        "metric_keys": list(METRIC_KEYS),
        "step_s": STEP_S,
        "models": entries,
        "paper_table_i": PAPER_TABLE_I,
        "renders": {},
    }

    with claim_folder(target, REPORT_FOLDER) as claim:
        refuse_foreign(target, REPORT_FOLDER)
        tmp = temp_path(target / "staging")
        tmp.mkdir()
        try:
            for label, preds in all_preds.items():
                path = tmp / "predictions" / f"{label}.npz"
                path.parent.mkdir(exist_ok=True)
                np.savez_compressed(
                    path, pred=preds["pred"], gt=preds["gt"], sample_id=preds["sample_id"]
                )
            save_png(tmp / "error_vs_step.png", error_vs_step_chart(entries))
            if renders and entries:
                best = entries[_best_index(entries)]
                cv_entry = next((e for e in entries if e["model"] == "constant_velocity"), None)
                preds = all_preds[best["label"]]
                cv_pred = (
                    all_preds[cv_entry["label"]]["pred"]
                    if cv_entry is not None
                    else constant_velocity_xy(preds["history"], FUTURE_STEPS).astype(np.float32)
                )
                results["renders"] = _write_renders(tmp, dataset, split, best, preds, cv_pred)
            safe = _json_safe(results)
            (tmp / "results.json").write_text(json.dumps(safe, indent=2, allow_nan=False) + "\n")
            (tmp / "results.md").write_text(results_markdown(results))
            _replace_report(claim, tmp)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    log.info("report written to %s", target)
    return {**safe, "report_dir": str(target), "markdown_table": markdown_table(entries)}


__all__ = [
    "BREAKDOWN_COLUMNS",
    "META_COLUMNS",
    "PAPER_TABLE_I",
    "error_vs_step_chart",
    "evaluate_runs",
    "markdown_table",
    "model_results",
    "predict_split",
    "results_markdown",
]
