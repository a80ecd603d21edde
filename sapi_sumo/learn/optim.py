"""The optimiser a training run steps: AdamW (weight_decay 0 = Adam), built in one place.

`foreach=True` on every device: torch's multi-tensor implementation gives the same numbers
as its per-tensor loop (checked: identical predictions after training steps) with fewer
kernel launches; on CPU torch would otherwise take the loop. `train.fused_optimizer = true`
takes the fused kernel instead (one pass over each parameter per step: about 1.3x the SAPI
training rate on this CPU), whose different rounding changes the numbers in the last bits
(docs/speed.md), so it is off by default.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch

from sapi_sumo.learn.train_config import TrainConfig


def make_optimizer(
    parameters: Iterable[torch.nn.Parameter], config: TrainConfig
) -> torch.optim.Optimizer:
    """AdamW at config.lr and weight_decay: multi-tensor, or fused if the config asks."""
    fused = config.fused_optimizer
    return torch.optim.AdamW(
        parameters,
        lr=config.lr,
        weight_decay=config.weight_decay,
        foreach=None if fused else True,
        fused=True if fused else None,
    )


__all__ = ["make_optimizer"]
