"""`bench --only ddp`: SAPI training on the default dataset, global batch 64, 40 steps, in
one process (the default thread choice, then one thread) and in two under torchrun (gloo,
one thread each); samples/s as each run's summary reports it."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

from sapi_sumo.data.bench_data import default_dataset


def bench_ddp(work: Path) -> dict[str, str]:
    """Samples/s of the three runs and 2 processes / 1 process."""
    import sapi_sumo

    data, out, where = default_dataset(work), {}, Path(sapi_sumo.__file__).resolve().parent.parent
    torchrun = ["-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2"]
    runs = {"1 process": [], "1 process, 1 thread": ["--train.num_threads=1"], "2 processes": []}
    # "1 process" takes the thread count a run chooses (threads.py); its summary says which
    for label, extra in runs.items():
        argv = [sys.executable, *(torchrun if label == "2 processes" else []), "-m", "sapi_sumo"]
        argv += ["train", "--profile", "default", "--data", str(data), "--epochs", "1", *extra]
        argv += ["--run-dir", str(work / label.replace(" ", "_")), "--train.workers=0"]
        argv += ["--train.max_train_batches_per_epoch=40"]
        done = subprocess.run(argv, cwd=where, capture_output=True, text=True, check=False)
        found = re.search(r"([\d,]+) training samples/s", done.stdout)
        if done.returncode or not found:
            raise RuntimeError(f"training ({label}) failed: {done.stderr.strip()[-300:]}")
        out[label] = float(found.group(1).replace(",", ""))
    figures = {f"SAPI, {k} (samples/s; validation untimed)": f"{v:,.0f}" for k, v in out.items()}
    figures["2 processes / 1 process"] = f"{out['2 processes'] / out['1 process']:.2f}"
    return figures


__all__ = ["bench_ddp"]
