"""How much the data loader holds training back: a step fed by the real loader against the
same batches held in memory (`bench --only train`, tests/test_train.py)."""

from __future__ import annotations

import time
from pathlib import Path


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
    from collections.abc import Iterable, Mapping
    from itertools import islice

    import torch

    from sapi_sumo.config import ConfigError
    from sapi_sumo.data.manifest import open_dataset
    from sapi_sumo.data.stream import make_loader
    from sapi_sumo.learn.device import resolve_device, seed_everything, to_device
    from sapi_sumo.learn.loss import model_loss
    from sapi_sumo.models.registry import create_model
    from sapi_sumo.progress import progress

    dataset, dev = open_dataset(data_dir), resolve_device(device)
    seed_everything(0)
    model = create_model(model_name, raster_hw=dataset.raster_hw).to(dev).train()
    if not model.requires_training:
        raise ConfigError(f"{model_name}: has no parameters to train, nothing to time")
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-4)

    def step_on(batch: Mapping[str, torch.Tensor]) -> None:
        raster, history, future = to_device(batch, dev)
        loss = model_loss(model(raster, history), future)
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
        for batch in progress(islice(iterator, batches), "timing", total=batches, leave=False):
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


__all__ = ["measure_loader_ratio"]
