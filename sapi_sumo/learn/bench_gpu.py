"""`bench --only gpu`: `make gpu-check` on data/paper (or its stand-in) when CUDA is present."""

from __future__ import annotations

from pathlib import Path


def bench_gpu(work: Path) -> dict[str, str]:
    """The GPU check's figures, or one line saying there is no CUDA."""
    import torch

    from sapi_sumo.learn.gpu_check import gpu_check

    return gpu_check(Path("data/paper"))[0] if torch.cuda.is_available() else {"gpu": "no CUDA"}


__all__ = ["bench_gpu"]
