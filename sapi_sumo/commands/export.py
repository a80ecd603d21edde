"""`sapi-sumo export`: a trained run's model as an ONNX file, checked against PyTorch."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "export a trained run's best checkpoint as ONNX (parity-checked, with batch-1 latency)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--run", type=Path, required=True, help="a run folder (checkpoint_best.pt)")
    p.add_argument("--format", choices=["onnx"], default="onnx", help="export format [onnx]")
    p.add_argument("--out", type=Path, default=None, help="output file [RUN/model.onnx]")
    p.add_argument("--overwrite", action="store_true", help="replace an export this tool wrote")


def run(args: argparse.Namespace) -> int:
    from sapi_sumo.config import ConfigError
    from sapi_sumo.io import check_new_file, claim_folder
    from sapi_sumo.learn.checkpoint import model_from_checkpoint
    from sapi_sumo.learn.export import (
        PARITY_TOLERANCE_M,
        batch1_latencies_ms,
        export_onnx,
        parity_max_abs_m,
    )
    from sapi_sumo.learn.run_folder import RUN_FOLDER, read_run_config

    checkpoint = args.run / "checkpoint_best.pt"
    expected = read_run_config(args.run).get("model", {}).get("name")
    if expected is None:
        raise ConfigError(f"{args.run}: not a run folder (no config.json with a model)")
    model = model_from_checkpoint(checkpoint, expected_model=expected)
    out = args.out or args.run / "model.onnx"
    if out.suffix != ".onnx":
        raise ConfigError(f"{out}: --out must end in .onnx")
    check_new_file(out, overwrite=args.overwrite, owned_parent=RUN_FOLDER)
    if out.parent.resolve() == args.run.resolve():
        with claim_folder(args.run, RUN_FOLDER):  # no training may be writing the run meanwhile
            export_onnx(model, out)
    else:
        export_onnx(model, out)
    diff = parity_max_abs_m(model, out)
    if diff > PARITY_TOLERANCE_M:
        out.unlink()
        raise ConfigError(f"{out}: onnxruntime differs from PyTorch by {diff:.2e} m; not kept")
    latency = batch1_latencies_ms(model, out)
    print(f"onnx: {out}  ({out.stat().st_size / 1e6:.1f} MB; max |onnx - torch| {diff:.1e} m)")
    print(
        f"batch-1 latency on this CPU: PyTorch {latency['torch_ms']:.2f} ms, "
        f"onnxruntime {latency['onnxruntime_ms']:.2f} ms"
    )
    return 0
