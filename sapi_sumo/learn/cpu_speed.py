"""Two CPU speed-ups of training that change the numbers in their last bits, so each is
opt-in per model (the default profile turns both on for ResNet34, whose Table I row they
bring to its full budget; docs/speed.md):

- `train.channels_last`: every 2-D convolution's weights (and so its activations) in
  channels-last memory, the layout oneDNN's CPU kernels work in (no reorder per layer);
- `train.cpu_bf16`: the forward pass under bfloat16 autocast on CPU (AMX/AVX-512 BF16 where
  the CPU has them), master weights, loss and optimiser in float32, as CUDA's float16 AMP.

Checkpoints are unchanged: the same keys and float32 values (a channels-last tensor loads
into a plain one and back).

A caution, measured here: in torch 2.13's CPU build a bfloat16 stride-2 3x3 convolution on
a tiny input (4 x 2 pixels, 128 -> 256 channels) read uninitialised memory and returned NaN
(every time with channels-last, 1 in 30 without, once freed memory held NaN bits). At the
profiles' 96 x 48 rasters ResNet34's smallest input is 6 x 3 and 24 poisoned training steps
(batches of 1 to 64) stayed finite (tests/test_speed.py keeps checking); with much smaller
rasters keep `cpu_bf16` off.
"""

from __future__ import annotations

from contextlib import AbstractContextManager

import torch
from torch import nn

from sapi_sumo.learn.train_config import TrainConfig


def use_channels_last(model: nn.Module, config: TrainConfig) -> nn.Module:
    """Every Conv2d of `model` in channels-last memory when the config asks (in place)."""
    if config.channels_last:
        for module in model.modules():
            if isinstance(module, nn.Conv2d):
                weight = module.weight
                weight.data = weight.data.contiguous(memory_format=torch.channels_last)
    return model


def autocast_for(
    device: torch.device, scaler: torch.amp.GradScaler, config: TrainConfig
) -> AbstractContextManager:
    """The forward pass's autocast: float16 on CUDA with AMP (the scaler on), bfloat16 on
    CPU with `cpu_bf16`, else none."""
    if device.type == "cpu":
        return torch.autocast("cpu", dtype=torch.bfloat16, enabled=config.cpu_bf16)
    return torch.autocast(device.type, dtype=torch.float16, enabled=scaler.is_enabled())


__all__ = ["autocast_for", "use_channels_last"]
