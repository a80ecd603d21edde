"""`sapi-sumo bench` (`make bench`): measured figures for every stage, printed as a table.

Each benchmark is a function returning {figure name: value}; `--only` picks some. Speed and
size targets live here as printed figures with their goals, never in timed tests.
"""

from __future__ import annotations

import argparse
import logging
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from sapi_sumo.config import replace
from sapi_sumo.sumo.runner import RunSpec, run_simulation
from sapi_sumo.sumo.scenario import load_scenario

HELP = "print measured speed and size figures of every stage"
log = logging.getLogger(__name__)
BENCHES: dict[str, Callable[[Path], dict[str, str]]] = {}
_SHARED: dict[str, Path] = {}  # a dataset made by one benchmark, reused by the later ones


def _dataset(work: Path) -> Path:
    """The default-profile dataset of this bench run (built here if `dataset` did not run)."""
    if "data" not in _SHARED:
        from sapi_sumo.config import load_profile
        from sapi_sumo.data.builder import build_dataset
        from sapi_sumo.data.config import dataset_config

        build_dataset(
            dataset_config(load_profile("default")), work / "data", workers=2, profile="default"
        )
        _SHARED["data"] = work / "data"
    return _SHARED["data"]


def bench(name: str):
    def deco(fn):
        BENCHES[name] = fn
        return fn

    return deco


@bench("simulate")
def bench_simulate(work: Path) -> dict[str, str]:
    """Recording throughput on four_leg_signalised at high density, against a bare run of the
    same scenario and seed with no reads, measured side by side (best of 2 each)."""
    s = replace(load_scenario("four_leg_signalised"), warmup_s=120.0, duration_s=480.0)
    bare, recorded, steps = [], [], 0
    for i in range(2):  # whole calls: demand, SUMO start, loop, conversion and Parquet writes
        t0 = time.perf_counter()
        run_simulation(RunSpec(s, "high", 0, work / f"bare{i}"), record=False)
        bare.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        steps = run_simulation(
            RunSpec(s, "high", 0, work / f"rec{i}"), overwrite=True
        ).vehicle_steps
        recorded.append(time.perf_counter() - t0)
    ratio = min(recorded) / min(bare)
    return {
        "recorded vehicle-steps": f"{steps}",
        "bare run wall (s)": f"{min(bare):.2f}",
        "recorded run wall (s)": f"{min(recorded):.2f}",
        "recording throughput (vehicle-steps/s)": f"{steps / min(recorded):,.0f}",
        "recorded / bare wall time (goal <= 1.5)": f"{ratio:.2f}",
    }


# Rasteriser.render's per-vehicle arguments, in order
_RENDER_COLUMNS = "x_m y_m heading_rad speed_mps length_m width_m lane_id lane_pos_m vclass".split()


@bench("raster")
def bench_raster(work: Path) -> dict[str, str]:
    """LRA + both channels for every (vehicle, step) of a recorded run of four_leg_signalised
    at high density, on one core (OpenCV and numpy single-threaded), cold LRA cache."""
    import cv2
    import numpy as np

    from sapi_sumo.data.tracks import read_right_of_way, read_run
    from sapi_sumo.scene.raster import RasterConfig, Rasteriser
    from sapi_sumo.sumo.build import build_network
    from sapi_sumo.sumo.netreader import read_lane_graph

    s = replace(load_scenario("four_leg_signalised"), warmup_s=120.0, duration_s=120.0)
    run_simulation(RunSpec(s, "high", 0, work / "run"))
    arrays = read_run(work / "run").columns
    cv2.setNumThreads(1)
    graph = read_lane_graph(build_network("four_leg_signalised"))
    states, _ = read_right_of_way(work / "run", np.unique(arrays["time_s"]))
    time_s = arrays["time_s"]
    steps = np.split(np.arange(len(time_s)), np.flatnonzero(np.diff(time_s)) + 1)
    out: dict[str, str] = {}
    for lra in ("static", "signal", "signal_channel"):  # right of way: issue 12
        rasteriser = Rasteriser(graph, RasterConfig(lra=lra))
        frames = 0
        t0 = time.process_time()
        for rows, state in zip(steps, states, strict=True):
            each: dict = {k: arrays[k][rows] for k in _RENDER_COLUMNS}
            each["lane_ids"], each["vclass"] = list(each.pop("lane_id")), list(each["vclass"])
            signals = state if lra != "static" else None
            frames += len(rasteriser.render(np.arange(len(rows)), signal_states=signals, **each))
        cpu_s = time.process_time() - t0
        if lra == "static":
            out["frames (every vehicle, every step)"] = f"{frames}"
            out["vehicles per step"] = f"{frames / len(steps):.0f}"
            out["frames/s per core, 96x48 (goal >= 5,000)"] = f"{frames / cpu_s:,.0f}"
        else:
            out[f"frames/s per core, lra = {lra}"] = f"{frames / cpu_s:,.0f}"
    return out


@bench("dataset")
def bench_dataset(work: Path) -> dict[str, str]:
    """End-to-end generation (default profile, 2 workers), bytes per sample on disk, and the
    reader's throughput on one core; the paper-size time is extrapolated from the rate."""
    import resource

    import torch

    from sapi_sumo.config import load_profile
    from sapi_sumo.data.builder import build_dataset
    from sapi_sumo.data.config import dataset_config
    from sapi_sumo.data.manifest import open_dataset
    from sapi_sumo.data.stream import make_loader

    config = dataset_config(load_profile("default"))
    t0 = time.perf_counter()
    manifest = build_dataset(config, work / "data", workers=2, profile="default")
    wall_s = time.perf_counter() - t0
    _SHARED["data"] = work / "data"
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu_s = usage.ru_utime + usage.ru_stime
    n = manifest["counts"]["total"]
    shard_bytes = sum(s["bytes"] for s in manifest["shards"])

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        info = open_dataset(work / "data")
        loader = make_loader(info, "train", 256, shuffle=True, seed=0, workers=0)
        t1 = time.perf_counter()
        seen = sum(len(batch["history"]) for batch in loader)
        read_s = time.perf_counter() - t1
    finally:
        torch.set_num_threads(threads)
    paper_n = 77_876 + 25_962 + 25_962
    return {
        "samples (default profile)": f"{n}",
        "generation wall time, 2 workers (s)": f"{wall_s:.1f}",
        "generation rate (samples/s)": f"{n / wall_s:,.0f}",
        "CPU time per sample (ms)": f"{1000 * cpu_s / n:.2f}",
        "paper size 129,800 at this rate (s, goal <= 300)": f"{paper_n / (n / wall_s):.0f}",
        "bytes per sample on disk (goal <= 16,384)": f"{shard_bytes / n:,.0f}",
        "reader, shuffled, 1 core (samples/s, goal >= 3,000)": f"{seen / read_s:,.0f}",
    }


@bench("variety")
def bench_variety(work: Path) -> dict[str, str]:
    """Generation cost per sample of the default profile and of the `diverse` profile (family
    members: network builds, route demand, split by intersection, sample policy) at 12
    members, built one after the other here with 2 workers: CPU time of the workers per
    sample written, and its ratio."""
    import resource

    from sapi_sumo.config import load_profile
    from sapi_sumo.data.builder import build_dataset
    from sapi_sumo.data.config import dataset_config

    def cpu_s() -> float:
        usage = resource.getrusage(resource.RUSAGE_CHILDREN)
        return usage.ru_utime + usage.ru_stime

    figures: dict[str, float] = {}
    for name, overrides in (("default", []), ("diverse", ["dataset.members=12"])):
        config = dataset_config(load_profile(name, overrides))
        before, t0 = cpu_s(), time.perf_counter()
        manifest = build_dataset(config, work / name, workers=2, profile=name)
        n = manifest["counts"]["total"]
        figures[f"{name} wall"] = time.perf_counter() - t0
        figures[f"{name} ms"] = 1000 * (cpu_s() - before) / n
        figures[f"{name} n"] = n
    return {
        "default profile: samples, CPU ms per sample": (
            f"{figures['default n']:,}, {figures['default ms']:.2f}"
        ),
        "diverse profile, 12 members: samples, CPU ms per sample": (
            f"{figures['diverse n']:,}, {figures['diverse ms']:.2f}"
        ),
        "diverse / default CPU per sample (goal <= 1.3)": (
            f"{figures['diverse ms'] / figures['default ms']:.2f}"
        ),
        "wall time default / diverse (s)": (
            f"{figures['default wall']:.0f} / {figures['diverse wall']:.0f}"
        ),
    }


@bench("train")
def bench_train(work: Path) -> dict[str, str]:
    """Training samples/s per model on CPU (batch 64, this machine's threads), the loader
    ratio (training step fed from memory / fed by the real loader), and inference latency at
    batch size 1 (median of 30 calls)."""
    import statistics

    import torch

    from sapi_sumo.data.manifest import open_dataset
    from sapi_sumo.data.stream import make_loader
    from sapi_sumo.learn.loss import model_loss
    from sapi_sumo.models.registry import count_parameters, create_model, model_names

    info = open_dataset(_dataset(work))
    batch = next(iter(make_loader(info, "train", 64, shuffle=True, seed=0)))
    out: dict[str, str] = {}
    for name in model_names():
        torch.manual_seed(0)
        model = create_model(name, raster_hw=info.raster_hw)
        params = count_parameters(model)
        if model.requires_training:
            optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)
            steps = 2 if name == "resnet34" else 6
            for i in range(steps + 1):
                if i == 1:
                    t0 = time.perf_counter()
                loss = model_loss(model(batch["raster"], batch["history"]), batch["future"])
                optimizer.zero_grad()
                loss.backward()
                optimizer.step()
            out[f"{name}: training samples/s ({params:,} params)"] = (
                f"{steps * 64 / (time.perf_counter() - t0):,.0f}"
            )
        model.eval()
        one_r, one_h = batch["raster"][:1], batch["history"][:1]
        times = []
        with torch.inference_mode():
            for _ in range(31):
                t0 = time.perf_counter()
                model(one_r, one_h)
                times.append(time.perf_counter() - t0)
        out[f"{name}: latency at batch 1 (ms)"] = f"{1000 * statistics.median(times[1:]):.2f}"
    from sapi_sumo.learn.loader_ratio import measure_loader_ratio

    ratio = measure_loader_ratio(info.root, "sapi", batches=20, device="cpu")
    out["loader ratio, SAPI (memory / real loader, goal >= 0.9)"] = f"{ratio['ratio']:.2f}"
    return out


@bench("export")
def bench_export(work: Path) -> dict[str, str]:
    """SAPI shipped as ONNX: export time, file size, parity and batch-1 latency of PyTorch and
    onnxruntime (median of 50 calls each, this machine's default threads)."""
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


@bench("eval")
def bench_eval(work: Path) -> dict[str, str]:
    """SAPI evaluation rate on CPU over the default test split: model time, batch 256."""
    import torch

    from sapi_sumo.data.manifest import open_dataset
    from sapi_sumo.data.stream import make_loader
    from sapi_sumo.models.registry import create_model

    info = open_dataset(_dataset(work))
    model = create_model("sapi", raster_hw=info.raster_hw).eval()
    batches = list(make_loader(info, "test", 256, shuffle=False))
    with torch.inference_mode():
        model(batches[0]["raster"], batches[0]["history"])
        t0 = time.perf_counter()
        n = 0
        for b in batches:
            model(b["raster"], b["history"])
            n += len(b["history"])
        model_s = time.perf_counter() - t0
    return {
        "SAPI eval samples/s, CPU, batch 256 (goal >= 2,000)": f"{n / model_s:,.0f}",
        "test samples": f"{n}",
    }


@bench("import")
def bench_import(work: Path) -> dict[str, str]:
    """import-av2 on >= 1,000 round-trip scenarios and on the Miami log (data/av2_bench.py)."""
    from sapi_sumo.data.av2_bench import import_rate

    return import_rate(work)


@bench("ray")
def bench_ray(work: Path) -> dict[str, str]:
    """The default profile with 2 workers on the process pool, then on a local Ray instance
    (started and shut down inside the timing); both must give the same shards."""
    from sapi_sumo.config import load_profile
    from sapi_sumo.data.builder import build_dataset
    from sapi_sumo.data.config import dataset_config
    from sapi_sumo.parallel import check_workers, run_tasks

    config, wall, shards = dataset_config(load_profile("default")), {}, {}
    for backend in ("local", "ray", "start"):
        t0 = time.perf_counter()
        if backend == "start":  # Ray's own cost: start, one trivial task, shut down
            list(run_tasks(check_workers, [1], 2, backend="ray"))
        else:
            m = build_dataset(config, work / backend, workers=2, backend=backend, profile="default")
            shards[backend] = [s["sha256"] for s in m["shards"]]
        wall[backend] = time.perf_counter() - t0
    return {
        "process pool wall time (s)": f"{wall['local']:.1f}",
        "Ray wall time (s)": f"{wall['ray']:.1f}",
        "Ray start + one trivial task + shutdown (s)": f"{wall['start']:.1f}",
        "Ray / process pool wall time (goal <= 1.15)": f"{wall['ray'] / wall['local']:.2f}",
        "same shards, byte for byte": "yes" if shards["ray"] == shards["local"] else "NO",
    }


@bench("ddp")
def bench_ddp(work: Path) -> dict[str, str]:
    """SAPI training samples/s on the default dataset, global batch 64, 40 steps: one process
    (torch's threads, then one thread) vs two under torchrun (gloo, one thread each)."""
    import sapi_sumo

    data, out, where = _dataset(work), {}, Path(sapi_sumo.__file__).resolve().parent.parent
    torchrun = ["-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2"]
    runs = {"1 process": [], "1 process, 1 thread": ["--train.num_threads=1"], "2 processes": []}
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


@bench("gpu")
def bench_gpu(work: Path) -> dict[str, str]:
    """`make gpu-check` on data/paper (or its stand-in) when CUDA is present."""
    import torch

    from sapi_sumo.learn.gpu_check import gpu_check

    return gpu_check(Path("data/paper"))[0] if torch.cuda.is_available() else {"gpu": "no CUDA"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--only", action="append", default=None, help="run only this benchmark")


def run(args: argparse.Namespace) -> int:
    from sapi_sumo.config import ConfigError

    names = args.only or list(BENCHES)
    unknown = [n for n in names if n not in BENCHES]
    if unknown:
        raise ConfigError(f"--only: unknown benchmark(s) {unknown}; known: {', '.join(BENCHES)}")
    rows = []
    with tempfile.TemporaryDirectory(prefix="sapi-bench-") as tmp:
        for name in names:
            t0 = time.perf_counter()
            log.info("bench %s ...", name)
            figures = BENCHES[name](Path(tmp) / name)
            rows += [(name, k, v) for k, v in figures.items()]
            log.info("bench %s done in %.0f s", name, time.perf_counter() - t0)
    width = max(len(k) for _, k, _ in rows)
    print()
    for name, key, value in rows:
        print(f"{name:<10} {key:<{width}}  {value}")
    return 0
