"""Ship a trained model: ONNX export, its parity with PyTorch, and batch-1 latency of both.

    path = export_onnx(model, "runs/sapi-default/model.onnx")
    parity_max_abs_m(model, path)            # largest |onnx - torch| over a random batch, m

The ONNX graph takes the model's own inputs, `raster` uint8 (B, 12, C, H, W) and `history`
float32 (B, 12, 2), and returns `future` float32 (B, 15, 2) metres (a multi-modal model:
`modes` (B, K, 15, 2) metres and `mode_logits` (B, K)); the batch axis is dynamic. Why ONNX (and `torch.onnx.export(dynamo=True)`): onnxruntime runs it on any CPU,
GPU or vehicle computer without PyTorch, the graph keeps both inputs for every model (so
one caller serves the whole zoo), and the exporter is the one PyTorch maintains. SAPI's
Conv3d is exported as a Conv3d (`fold_conv3d = False`): the CPU fold computes its weight at
run time, which an exporter cannot keep as a constant; onnxruntime then picks its own kernel.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import statistics
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from sapi_sumo.config import ConfigError
from sapi_sumo.horizon import HISTORY_STEPS
from sapi_sumo.io import atomic_write
from sapi_sumo.models.base import TrajectoryModel

PARITY_TOLERANCE_M = 1e-4
"""Largest |onnxruntime - PyTorch| accepted, metres (float32 kernels differ in rounding)."""


def example_inputs(
    model: TrajectoryModel, batch: int, seed: int = 0
) -> tuple[torch.Tensor, torch.Tensor]:
    """A random (raster, history) batch of the model's input shape."""
    gen = torch.Generator().manual_seed(seed)
    h, w = model.raster_hw
    channels = int(getattr(model, "in_channels", 2))
    raster = torch.randint(
        0, 256, (batch, HISTORY_STEPS, channels, h, w), dtype=torch.uint8, generator=gen
    )
    history = torch.cumsum(torch.randn(batch, HISTORY_STEPS, 2, generator=gen), dim=1)
    return raster, history - history[:, -1:]  # the last history point is the origin


def export_onnx(model: TrajectoryModel, path: str | os.PathLike[str]) -> Path:
    """Write `model` as an ONNX file at `path` (atomically); returns the path."""
    try:
        import onnxscript  # noqa: F401  (the exporter needs it)
    except ImportError:
        raise ConfigError(
            "ONNX export needs onnxscript and onnxruntime: pip install 'sapi-sumo[export]'"
        ) from None
    model = model.eval()
    has_fold = hasattr(model, "fold_conv3d")
    previous = getattr(model, "fold_conv3d", None)
    if has_fold:
        setattr(model, "fold_conv3d", False)  # noqa: B010 - only SAPI models have it
    batch = torch.export.Dim("batch")
    try:

        def write(tmp: Path) -> None:
            with _quiet():
                program = torch.onnx.export(
                    model,
                    example_inputs(model, 2),  # batch 2: a batch of 1 would be frozen static
                    dynamo=True,
                    input_names=["raster", "history"],
                    output_names=output_names(model),
                    dynamic_shapes={"raster": {0: batch}, "history": {0: batch}},
                )
                if program is None:  # only the legacy exporter returns nothing
                    raise RuntimeError("torch.onnx.export returned no program")
                program.save(str(tmp), external_data=False)

        return atomic_write(path, write)
    finally:
        if has_fold:
            setattr(model, "fold_conv3d", previous)  # noqa: B010


def output_names(model: TrajectoryModel) -> list[str]:
    """Names of the ONNX graph's outputs: one prediction, or K modes and their logits."""
    return ["modes", "mode_logits"] if model.num_modes > 1 else ["future"]


def onnx_session(path: str | os.PathLike[str], threads: int = 0):
    """An onnxruntime CPU session of the exported model (threads 0 = onnxruntime's default)."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    if threads:
        options.intra_op_num_threads = threads
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def parity_max_abs_m(model: TrajectoryModel, path: str | os.PathLike[str], batch: int = 8) -> float:
    """Largest |onnxruntime - PyTorch| of the predictions on a random batch, metres."""
    raster, history = example_inputs(model, batch, seed=1)
    session = onnx_session(path)
    got = session.run(None, {"raster": raster.numpy(), "history": history.numpy()})
    with torch.no_grad():
        out = model.eval()(raster, history)
    want = list(out) if isinstance(out, tuple) else [out]  # a multi-modal model's outputs
    return max(float(np.abs(g - w.numpy()).max()) for g, w in zip(got, want, strict=True))


def latency_ms(call: Callable[[], object], repeats: int = 50) -> float:
    """Median wall time of `call()` in milliseconds (after two warm-up calls)."""
    call(), call()
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        call()
        times.append(time.perf_counter() - started)
    return 1000.0 * statistics.median(times)


def batch1_latencies_ms(model: TrajectoryModel, path: str | os.PathLike[str]) -> dict[str, float]:
    """Batch-1 latency of the PyTorch model and of its ONNX export under onnxruntime."""
    raster, history = example_inputs(model, 1)
    session = onnx_session(path)
    feed = {"raster": raster.numpy(), "history": history.numpy()}
    model = model.eval()
    with torch.inference_mode():
        torch_ms = latency_ms(lambda: model(raster, history))
    return {"torch_ms": torch_ms, "onnxruntime_ms": latency_ms(lambda: session.run(None, feed))}


@contextlib.contextmanager
def _quiet():
    """The exporter prints its progress and warns about torchvision; keep the CLI's log clean."""
    names = ("torch.onnx", "torch.export", "onnxscript", "onnx_ir")
    loggers = [logging.getLogger(n) for n in names]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            yield
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)


__all__ = [
    "PARITY_TOLERANCE_M",
    "batch1_latencies_ms",
    "example_inputs",
    "export_onnx",
    "onnx_session",
    "output_names",
    "parity_max_abs_m",
]
