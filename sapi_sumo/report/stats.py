"""Statistics a results table needs to hold up: spread over seeds and paired comparisons.

All functions are pure numpy. A paired comparison looks at two models' errors on the same
test samples. Samples are not independent: overlapping windows of one vehicle (and vehicles
of one run) share most of their future, so the bootstrap resamples whole groups (a vehicle
of a run) instead of single samples, which gives honest (wider) intervals.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np


def per_sample_ade(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """(N,) mean displacement over the horizon of each sample; pred, gt (N, T, 2) metres."""
    pred_a, gt_a = np.asarray(pred, np.float64), np.asarray(gt, np.float64)
    if pred_a.shape != gt_a.shape or pred_a.ndim != 3:
        raise ValueError(f"pred {pred_a.shape} and gt {gt_a.shape} must both be (N, T, 2)")
    return np.linalg.norm(pred_a - gt_a, axis=-1).mean(axis=1)


def spread(values: Sequence[float]) -> dict[str, float]:
    """Mean, sample standard deviation (ddof 1; 0 for one value), min, max and n."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], np.float64)
    if not len(v):
        return {"mean": math.nan, "std": math.nan, "min": math.nan, "max": math.nan, "n": 0}
    return {
        "mean": float(v.mean()),
        "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0,
        "min": float(v.min()),
        "max": float(v.max()),
        "n": len(v),
    }


def group_ids(keys: Sequence[Any]) -> np.ndarray:
    """(N,) int group index of each sample from any hashable keys (e.g. run/vehicle)."""
    _, index = np.unique(np.asarray([str(k) for k in keys]), return_inverse=True)
    return index.astype(np.int64)


def paired_comparison(
    errors_ref: np.ndarray,
    errors_other: np.ndarray,
    groups: np.ndarray,
    *,
    n_boot: int = 2000,
    seed: int = 0,
    level: float = 0.95,
) -> dict[str, float]:
    """The reference model against another on the same samples.

    errors_*: (N,) per-sample errors (e.g. 6 s ADE) of the two models on the same samples;
    groups: (N,) int cluster of each sample. The difference is other - ref, so a positive
    mean says the reference is better.

    Returns: mean_diff_m, ci_low_m, ci_high_m (cluster bootstrap percentile interval at
    `level`), share_ref_better (fraction of samples where ref's error is strictly smaller),
    n_samples, n_groups.
    """
    ref = np.asarray(errors_ref, np.float64)
    other = np.asarray(errors_other, np.float64)
    groups = np.asarray(groups, np.int64)
    if not (ref.shape == other.shape == groups.shape) or ref.ndim != 1 or not len(ref):
        raise ValueError("errors and groups must be (N,) arrays of one length N > 0")
    diff = other - ref
    n_groups = int(groups.max()) + 1
    sums = np.bincount(groups, weights=diff, minlength=n_groups)
    counts = np.bincount(groups, minlength=n_groups).astype(np.float64)
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, n_groups, size=(n_boot, n_groups))  # groups drawn with replacement
    boot = sums[picks].sum(axis=1) / counts[picks].sum(axis=1)
    alpha = (1.0 - level) / 2.0
    low, high = np.quantile(boot, [alpha, 1.0 - alpha])
    return {
        "mean_diff_m": float(diff.mean()),
        "ci_low_m": float(low),
        "ci_high_m": float(high),
        "share_ref_better": float((ref < other).mean()),
        "n_samples": int(len(diff)),
        "n_groups": n_groups,
    }


__all__ = ["group_ids", "paired_comparison", "per_sample_ade", "spread"]
