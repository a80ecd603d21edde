"""Every model against constant velocity on the same samples, with paired intervals: how a
trained model does on data unlike its training data (imported real data above all).

    table = paired_vs_reference(results["models"], predictions, masks)

Per model and sample subset (all, and the named masks eval reports: moving, on imported data
also moving_not_truncated): the 6 s ADE of both, their difference (model - constant
velocity: positive = constant velocity is better) with a 95 % cluster-bootstrap interval
over vehicles (report/stats.paired_comparison; a vehicle's overlapping windows move
together), and the share of samples the model gets closer.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from sapi_sumo.report.stats import group_ids, paired_comparison, per_sample_ade

REFERENCE = "constant_velocity"
N_BOOT = 2000


def paired_vs_reference(
    entries: Sequence[Mapping[str, Any]],
    predictions: Mapping[str, Mapping[str, Any]],
    masks: Mapping[str, np.ndarray],
    *,
    reference: str = REFERENCE,
    n_boot: int = N_BOOT,
) -> dict[str, dict[str, dict[str, float]]]:
    """label -> subset -> comparison (module docstring); {} without a `reference` run."""
    ref = next((e for e in entries if e["model"] == reference), None)
    if ref is None:
        return {}
    base = predictions[ref["label"]]
    ref_ade = per_sample_ade(base["pred"], base["gt"])
    keys = [f"{r}/{v}" for r, v in zip(base["run_id"], base["vehicle_id"], strict=True)]
    groups = group_ids(keys)
    subsets = {
        "all": np.ones(len(ref_ade), bool),
        **{k: np.asarray(v, bool) for k, v in masks.items()},
    }
    out: dict[str, dict[str, dict[str, float]]] = {}
    for entry in entries:
        if entry["model"] == reference:
            continue
        preds = predictions[entry["label"]]
        ade = per_sample_ade(preds["pred"], preds["gt"])
        rows = {}
        for name, mask in subsets.items():
            if not mask.any():
                continue
            _, local = np.unique(groups[mask], return_inverse=True)
            comparison = paired_comparison(ref_ade[mask], ade[mask], local, n_boot=n_boot)
            rows[name] = {
                "ade_6s_m": float(ade[mask].mean()),
                "reference_ade_6s_m": float(ref_ade[mask].mean()),
                **comparison,
                "share_model_better": float((ade[mask] < ref_ade[mask]).mean()),
            }
        out[entry["label"]] = rows
    return out


def paired_markdown(paired: Mapping[str, Mapping[str, Mapping[str, float]]]) -> str:
    """The comparison as a Markdown section ("" when there is none)."""
    if not paired:
        return ""
    lines = [
        "## Against constant velocity (paired, 95 % intervals over vehicles)",
        "",
        "6 s ADE of each model and of constant velocity on the same samples; difference = "
        "model - constant velocity (positive: constant velocity is better), with a cluster "
        "bootstrap over vehicles.",
        "",
        "| model | samples | vehicles | model ADE (m) | const. vel. ADE (m) | difference (m) [95 %] |",
        "|---|---|---|---|---|---|",
    ]
    for label, rows in paired.items():
        for subset, r in rows.items():
            lines.append(
                f"| {label} ({subset}) | {r['n_samples']} | {r['n_groups']} | "
                f"{r['ade_6s_m']:.2f} | {r['reference_ade_6s_m']:.2f} | "
                f"{r['mean_diff_m']:+.2f} [{r['ci_low_m']:+.2f}, {r['ci_high_m']:+.2f}] |"
            )
    return "\n".join(lines) + "\n"


__all__ = ["REFERENCE", "paired_markdown", "paired_vs_reference"]
