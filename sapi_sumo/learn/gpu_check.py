"""The GPU path, checked on a GPU: SAPI trained for a fixed number of steps through the real
training step (CUDA, AMP float16 autocast + loss scaling), and one forward pass on CPU and on
the GPU compared.

    sapi-sumo gpu-check --data data/paper --steps 200          (make gpu-check)

The batches come from the dataset's real loader when DATA holds a dataset (the `paper`
profile's, by default); otherwise from an in-memory stand-in of the same shape (uint8
rasters (B, 12, 2, 96, 48), a straight-line history and its continuation as the future),
which times the model but not the loader. Parity compares the CPU path (the Conv3d folded
into a 2-D convolution) with the GPU path (Conv3d as is), in float32 and under autocast.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Iterator
from itertools import cycle, islice
from pathlib import Path

import numpy as np
import torch

from sapi_sumo.config import ConfigError
from sapi_sumo.data.manifest import open_dataset
from sapi_sumo.data.stream import make_loader
from sapi_sumo.horizon import FUTURE_STEPS, HISTORY_STEPS, STEP_S
from sapi_sumo.learn.device import seed_everything
from sapi_sumo.learn.train import train_epoch
from sapi_sumo.learn.train_config import TrainConfig
from sapi_sumo.models.registry import create_model

WARMUP_STEPS = 10
PARITY_LIMIT_M = 0.05  # float32 CPU vs GPU; above it the check fails (cuDNN's TF32 stays far below)


def require_cuda() -> torch.device:
    """The first CUDA device, or a one-line ConfigError saying why there is none."""
    if torch.cuda.is_available():
        return torch.device("cuda", 0)
    build = (
        "a CPU-only build" if torch.version.cuda is None else f"built for CUDA {torch.version.cuda}"
    )
    raise ConfigError(
        f"no CUDA device on this machine (torch {torch.__version__}, {build}); "
        "run it where a GPU is (TORCH_SPEC=torch make setup)"
    )


def stand_in_batches(batch_size: int, hw: tuple[int, int], count: int = 8) -> list[dict]:
    """`count` batches shaped like a dataset's: sparse rasters, straight-line trajectories."""
    rng = np.random.default_rng(0)
    out = []
    for _ in range(count):
        raster = (rng.random((batch_size, HISTORY_STEPS, 2, *hw)) < 0.05).astype(np.uint8) * 255
        speed = rng.uniform(0.0, 15.0, (batch_size, 1, 1))  # m/s along +y
        t_hist = (np.arange(HISTORY_STEPS) - (HISTORY_STEPS - 1))[None, :, None] * STEP_S
        t_fut = np.arange(1, FUTURE_STEPS + 1)[None, :, None] * STEP_S
        y_hist, y_fut = speed * t_hist, speed * t_fut
        out.append(
            {
                "raster": torch.from_numpy(raster),
                "history": torch.from_numpy(np.concatenate([0 * y_hist, y_hist], -1)).float(),
                "future": torch.from_numpy(np.concatenate([0 * y_fut, y_fut], -1)).float(),
            }
        )
    return out


def _forever(loader) -> Iterator[dict]:
    while True:  # a new pass when one ends (itertools.cycle would keep every batch)
        yield from loader


def _batches(data: Path | None, batch_size: int) -> tuple[Iterator[dict], str, tuple[int, int]]:
    if data is not None and (data / "manifest.json").is_file():
        info = open_dataset(data)
        loader = make_loader(
            info, "train", batch_size, shuffle=True, seed=0, workers=4, pin_memory=True
        )
        rows = info.split_rows("train")
        return _forever(loader), f"{data} (train, {rows:,} samples)", info.raster_hw
    hw = (96, 48)
    where = f"{data} holds no dataset; " if data is not None else ""
    return (
        cycle(stand_in_batches(batch_size, hw)),
        f"{where}a stand-in of shape (12, 2, 96, 48)",
        hw,
    )


def gpu_check(
    data: Path | None,
    *,
    steps: int = 200,
    batch_size: int = 128,
    model_name: str = "sapi",
    device: torch.device | None = None,
    warmup: int = WARMUP_STEPS,
) -> tuple[dict[str, str], bool]:
    """Train `steps` steps on CUDA with AMP and compare one forward pass with the CPU's.

    Returns ({figure: value}, passed): passed means finite losses and float32 parity
    within PARITY_LIMIT_M metres. `device` defaults to the first GPU (a ConfigError where
    there is none); the tests pass the CPU to run the same code without AMP.
    """
    device = device or require_cuda()
    cuda = device.type == "cuda"
    if steps < 1 or batch_size < 1:
        raise ConfigError(f"--steps {steps} and --batch-size {batch_size} must be >= 1")
    batches, source, hw = _batches(data, batch_size)
    seed_everything(0)
    model = create_model(model_name, raster_hw=hw).to(device)
    config = TrainConfig(batch_size=batch_size, device=device.type, amp=cuda, warmup_fraction=0.0)
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.lr)
    scaler = torch.amp.GradScaler(device.type, enabled=cuda)
    total, step, losses = warmup + steps, 0, []

    def run(n: int) -> None:
        nonlocal step
        step, loss, _ = train_epoch(
            model, islice(batches, n), optimizer, scaler, config, step=step, total_steps=total
        )
        losses.append(loss)

    run(warmup)  # cuDNN's choice of kernels and the allocator's first blocks, untimed
    _sync(device)
    if cuda:
        torch.cuda.reset_peak_memory_stats(device)
    started = time.perf_counter()
    for chunk in range(0, steps, 50):  # a mean loss per 50 steps shows the trend
        run(min(50, steps - chunk))
    _sync(device)
    seconds = time.perf_counter() - started
    parity = forward_parity(model, next(batches))
    passed = bool(np.isfinite(losses).all()) and parity["float32"] <= PARITY_LIMIT_M
    name = torch.cuda.get_device_name(device) if cuda else "CPU"
    peak = torch.cuda.max_memory_allocated(device) / 2**20 if cuda else float("nan")
    figures = {
        "device": f"{name} (torch {torch.__version__}, CUDA {torch.version.cuda})",
        "data": source,
        f"training samples/s, batch {batch_size}, AMP float16": f"{steps * batch_size / seconds:,.0f}",
        "peak GPU memory while training (MiB)": f"{peak:,.0f}",
        f"mean loss: first {warmup} steps, then per 50": ", ".join(f"{v:.2f}" for v in losses),
        "CPU vs GPU forward, float32: max |diff| (m)": f"{parity['float32']:.2e}",
        "CPU vs GPU forward, AMP float16: max |diff| (m)": f"{parity['amp']:.2e}",
        f"verdict (finite losses, float32 parity <= {PARITY_LIMIT_M} m)": "pass"
        if passed
        else "FAIL",
    }
    return figures, passed


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def forward_parity(model: torch.nn.Module, batch: dict) -> dict[str, float]:
    """Max |CPU - model's device| of one forward pass (metres), float32 and under float16
    autocast (CUDA only; NaN elsewhere)."""
    model.eval()
    device = next(model.parameters()).device
    cpu = copy.deepcopy(model).cpu()
    raster, history = batch["raster"][:32], batch["history"][:32]
    with torch.inference_mode():
        want = cpu(raster, history)
        got = model(raster.to(device), history.to(device)).float().cpu()
        amp = float("nan")
        if device.type == "cuda":
            with torch.autocast("cuda", dtype=torch.float16):
                got_amp = model(raster.to(device), history.to(device)).float().cpu()
            amp = float((got_amp - want).abs().max())
    return {"float32": float((got - want).abs().max()), "amp": amp}


__all__ = ["PARITY_LIMIT_M", "forward_parity", "gpu_check", "require_cuda", "stand_in_batches"]
