"""Where and how reproducibly torch runs: the device (`auto` = CUDA when present), seeds."""

from __future__ import annotations

import random

import numpy as np
import torch

from sapi_sumo.config import ConfigError


def resolve_device(name: str | torch.device) -> torch.device:
    """`auto` -> CUDA when available, else CPU; an unavailable CUDA request is a ConfigError."""
    if isinstance(name, torch.device):
        return name
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"train.device: {name!r} requested but CUDA is not available")
    return torch.device(name)


def seed_everything(seed: int) -> None:
    """Seed Python's, numpy's and torch's generators (model initialisation, shuffles)."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def to_device(batch, device: torch.device) -> list[torch.Tensor]:
    """(raster, history, future) of a loader batch on `device`."""
    return [batch[k].to(device, non_blocking=True) for k in ("raster", "history", "future")]


__all__ = ["resolve_device", "seed_everything", "to_device"]
