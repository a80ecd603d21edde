"""`sapi-sumo gpu-check` (`make gpu-check`): the CUDA training path timed and checked on a GPU."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "train SAPI for a fixed number of steps on CUDA (AMP) and compare CPU and GPU outputs"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--data",
        type=Path,
        default=Path("data/paper"),
        help="dataset folder [data/paper]; without one, a stand-in of the same shape",
    )
    p.add_argument("--steps", type=int, default=200, help="timed training steps [200]")
    p.add_argument(
        "--batch-size", type=int, default=128, help="batch size [128, the paper profile's]"
    )


def run(args: argparse.Namespace) -> int:
    from sapi_sumo.learn.gpu_check import gpu_check, require_cuda

    require_cuda()  # one line and status 2 on a machine without CUDA
    figures, passed = gpu_check(args.data, steps=args.steps, batch_size=args.batch_size)
    width = max(len(k) for k in figures)
    for key, value in figures.items():
        print(f"{key:<{width}}  {value}")
    return 0 if passed else 1
