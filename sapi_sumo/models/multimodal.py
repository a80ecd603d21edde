"""Multi-modal SAPI (`sapi_k6`): the paper's network with K trajectories and their probabilities.

At an intersection the future is several: go straight, turn, wait. `SAPIMultiModal` keeps
SAPI's scene encoder, sequence encoder, refiner and decoder (GRU + two FC layers, see
sapi.py) and replaces only the dense output layer by two heads on the same features:

    decoder features                         (B, 128)
    Linear(128 -> K*n*2), reshape, * 20 m    (B, K, n, 2)   K trajectories, metres
    Linear(128 -> K)                         (B, K)         mode logits (softmax = probability)

The model returns a `ModalPrediction` (a NamedTuple, so autocast, DDP and `torch.no_grad`
treat it like a tuple of tensors). Single-mode models keep returning a (B, n, 2) tensor;
`as_modes` and `most_probable` read either output, and learn/loss.py's `model_loss` picks
the loss that fits it (winner-takes-all Huber + cross-entropy here, plain Huber otherwise).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import torch
from torch import nn

from sapi_sumo.models.base import POSITION_SCALE_M
from sapi_sumo.models.sapi import SAPI


class ModalPrediction(NamedTuple):
    """Output of a multi-modal model.

    xy_m: (B, K, n, 2) K future trajectories, metres, in the target's frame at the last
        history step. logits: (B, K) unnormalised log-probabilities of the modes.
    """

    xy_m: torch.Tensor
    logits: torch.Tensor


class SAPIMultiModal(SAPI):
    """SAPI with K output trajectories and a probability per trajectory (module docstring)."""

    def __init__(self, *, num_modes: int = 6, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if num_modes < 1:
            raise ValueError(f"num_modes must be >= 1, got {num_modes}")
        self.num_modes = int(num_modes)
        self.config.update(num_modes=self.num_modes)
        width = self.output.in_features
        self.output = nn.Linear(width, self.num_modes * self.future_steps * 2)
        self.mode_logits = nn.Linear(width, self.num_modes)

    def forward(self, raster: torch.Tensor, history: torch.Tensor) -> ModalPrediction:  # type: ignore[override]
        features = self.decode_features(raster, history)  # (B, decoder_hidden[1])
        b, k, n = features.shape[0], self.num_modes, self.future_steps
        xy = self.output(features).view(b, k, n, 2) * POSITION_SCALE_M  # (B, K, n, 2) metres
        return ModalPrediction(xy, self.mode_logits(features))  # logits (B, K)


def as_modes(output: torch.Tensor | ModalPrediction) -> tuple[torch.Tensor, torch.Tensor]:
    """Any model's output as (trajectories (B, K, n, 2), probabilities (B, K)), float32.

    A single-mode output (B, n, 2) is one mode of probability 1.
    """
    if isinstance(output, ModalPrediction):
        return output.xy_m.float(), torch.softmax(output.logits.float(), dim=-1)
    xy = output.float()
    return xy[:, None], torch.ones(xy.shape[0], 1, dtype=xy.dtype, device=xy.device)


def most_probable(output: torch.Tensor | ModalPrediction) -> torch.Tensor:
    """(B, n, 2) float32: the most probable mode (the prediction itself for single-mode models).

    This is what the paper's columns (ADE, FDE, miss rate) score. Ties go to the first mode.
    """
    if not isinstance(output, ModalPrediction):
        return output.float()
    best = output.logits.argmax(dim=-1)  # (B,)
    return output.xy_m[torch.arange(len(best), device=best.device), best].float()


__all__ = ["ModalPrediction", "SAPIMultiModal", "as_modes", "most_probable"]
