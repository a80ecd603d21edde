"""Training loss of the SAPI paper: Huber with threshold r = 3 m, summed over the horizon.

The Huber function is applied to the Euclidean displacement d = ||pred - target|| of each
future step (not to x and y separately): the loss is then independent of the frame's
rotation, and above r it grows like r * d, i.e. like the ADE the model is judged on.

    h(d) = 0.5 * d^2              if d <= r
           r * (d - 0.5 * r)      otherwise
    loss = mean over the batch of sum over the n steps of h(d)
"""

from __future__ import annotations

import torch

HUBER_DELTA_M = 3.0
"""The paper's threshold r, metres."""


def huber_loss(
    pred: torch.Tensor, target: torch.Tensor, delta: float = HUBER_DELTA_M
) -> torch.Tensor:
    """Huber on the per-step displacement, summed over steps, mean over the batch.

    Args:
        pred, target: (B, n, 2) positions, metres, same frame.
        delta: threshold r, metres (> 0).

    Returns:
        Scalar tensor (metres^2 in the quadratic zone, metres * r above it).
    """
    if pred.shape != target.shape or pred.dim() != 3 or pred.shape[-1] != 2:
        raise ValueError(
            f"pred {tuple(pred.shape)} and target {tuple(target.shape)}: need (B, n, 2)"
        )
    if delta <= 0:
        raise ValueError(f"delta must be positive, got {delta}")
    squared = (pred.float() - target.float()).pow(2).sum(-1)  # (B, n), metres^2
    # clamp keeps the sqrt's gradient finite at d = 0; that branch is not selected there anyway
    distance = squared.clamp_min(1e-12).sqrt()  # (B, n), metres
    per_step = torch.where(distance <= delta, 0.5 * squared, delta * (distance - 0.5 * delta))
    return per_step.sum(-1).mean()
