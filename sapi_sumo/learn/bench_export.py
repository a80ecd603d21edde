"""`bench --only export`: SAPI shipped as ONNX: export time, file size, parity with PyTorch,
and batch-1 latency of PyTorch and onnxruntime (median of 50 calls each, default threads)."""

from __future__ import annotations

import time
from pathlib import Path


def bench_export(work: Path) -> dict[str, str]:
    """Export time / size, max |onnxruntime - torch| and both batch-1 latencies."""
    import torch

    from sapi_sumo.learn.export import batch1_latencies_ms, export_onnx, parity_max_abs_m
    from sapi_sumo.models.registry import create_model

    torch.manual_seed(0)
    model = create_model("sapi").eval()
    t0 = time.perf_counter()
    path = export_onnx(model, work / "sapi.onnx")
    export_s = time.perf_counter() - t0
    latency = batch1_latencies_ms(model, path)
    return {
        "SAPI ONNX export (s) / file (MB)": f"{export_s:.1f} / {path.stat().st_size / 1e6:.1f}",
        "max |onnxruntime - torch| (m)": f"{parity_max_abs_m(model, path):.1e}",
        "SAPI batch-1 latency, PyTorch (ms)": f"{latency['torch_ms']:.2f}",
        "SAPI batch-1 latency, onnxruntime (ms)": f"{latency['onnxruntime_ms']:.2f}",
    }


__all__ = ["bench_export"]
