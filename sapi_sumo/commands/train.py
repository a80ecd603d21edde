"""`sapi-sumo train`: train one model on a dataset folder; writes a run folder.

Under torchrun (`make train NPROC=N`) every process runs this command; rank 0 logs, shows
progress and prints the result, the others stay quiet unless something fails.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
from pathlib import Path
from typing import Any

from sapi_sumo.commands.options import add_train_options

HELP = "train one model on a dataset folder; writes a run folder"
TAKES_OVERRIDES = True
log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", default="sapi", help="a registered model name [sapi]")
    p.add_argument(
        "--run",
        "--run-dir",  # under torchrun: its parser takes `--run` for its own `--run-path`
        dest="run",
        type=Path,
        default=None,
        help="run folder [runs/<model>-<profile>]",
    )
    p.add_argument(
        "--init",
        type=Path,
        default=None,
        help="start from this run folder's best weights (fine-tuning; recorded as train.init)",
    )
    add_train_options(p)


def model_settings(args: argparse.Namespace, model: str) -> tuple[dict, Any, dict]:
    """(profile, TrainConfig, create_model kwargs) for `model`: the profile's [train] table
    with the model's own [per_model.<model>] keys on top (e.g. a lower lr for a baseline),
    the command-line flags on top of both. Everything is checked here, before any work."""
    from sapi_sumo.config import ConfigError, load_profile, replace
    from sapi_sumo.learn.train_config import train_config_from_profile
    from sapi_sumo.models.registry import create_model, model_names, model_spec

    spec = model_spec(model)  # an unknown name fails here, listing the known ones
    profile = load_profile(args.profile, args.overrides)
    for name in profile.get("per_model", {}):
        if name not in model_names():
            raise ConfigError(f"{profile['_source']}: per_model.{name}: unknown model")
    per_model = profile.get("per_model", {}).get(model, {})
    profile = {**profile, "train": {**profile.get("train", {}), **per_model}}
    config, model_kwargs = train_config_from_profile(profile)
    if args.device:
        if args.device not in ("auto", "cpu") and not args.device.startswith("cuda"):
            raise ConfigError(f"--device: {args.device!r} must be auto, cpu or cuda[:n]")
        config = replace(config, device=args.device)
    if getattr(args, "init", None) is not None:
        if not args.init.exists():
            raise ConfigError(f"--init: {args.init}: no such run folder or checkpoint")
        config = replace(config, init=str(args.init))
    if args.epochs is not None:
        if args.epochs < 1:
            raise ConfigError(f"--epochs: {args.epochs} must be >= 1")
        config = replace(config, epochs=args.epochs)
    model_kwargs = model_kwargs if spec.takes_model_table else {}
    try:
        create_model(model, **model_kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{profile.get('_source')}: model: {exc}") from None
    return profile, config, model_kwargs


def data_folder(args: argparse.Namespace) -> list[Path]:
    """The --data folders (repeatable) or the profile's default, data/<profile>."""
    from sapi_sumo.config import ConfigError

    folders = args.data or [Path("data") / Path(args.profile).stem]
    for data in folders:
        if data.exists() and not data.is_dir():
            raise ConfigError(f"{data}: is a file, expected a dataset folder")
    return folders


def train_one(args: argparse.Namespace, name: str, run_dir: Path) -> dict:
    """Train model `name` into `run_dir` with the profile's settings for that model."""
    from sapi_sumo.data.manifest import open_dataset
    from sapi_sumo.learn.train import train

    profile, config, model_kwargs = model_settings(args, name)
    datasets = [open_dataset(folder, verify=not args.no_verify) for folder in data_folder(args)]
    log.info("training %s -> %s", name, run_dir)
    return train(
        datasets,
        run_dir,
        name,
        config,
        model_kwargs=model_kwargs,
        resume=args.resume,
        overwrite=args.overwrite,
        profile_source=profile.get("_source"),
    )


def is_main_process() -> bool:
    """Rank 0 of a torchrun job, or a plain run."""
    return os.environ.get("RANK", "0") == "0"


def quiet_other_ranks() -> None:
    """Ranks > 0 of a torchrun job: warnings and errors only, no progress bars."""
    if not is_main_process():
        logging.getLogger().setLevel(logging.WARNING)
        os.environ["SAPI_SUMO_PROGRESS"] = "off"


def report(summary: dict) -> None:
    if not is_main_process():
        return
    state = "already trained, kept" if summary.get("skipped") else "trained"
    rate = summary.get("train_samples_per_s", math.nan)
    speed = f"; {rate:,.0f} training samples/s" if math.isfinite(rate) else ""
    if math.isfinite(rate) and summary.get("torch_threads"):
        speed += f", {summary['torch_threads']} torch thread(s)"
    print(
        f"run: {summary['run_dir']}  ({state}; best val 6 s ADE "
        f"{summary.get('best_val_ade_6s'):.3f} m at epoch {summary.get('best_epoch')}{speed})"
    )
    use = summary.get("input_use")
    if use:
        from sapi_sumo.learn.input_use import input_use_line

        print(f"  {input_use_line(use)}")
        for line in use["warnings"]:
            print(f"  WARNING: {line}")


def run(args: argparse.Namespace) -> int:
    from sapi_sumo.learn.distributed import MainRankError

    quiet_other_ranks()
    model_settings(args, args.model)
    run_dir = args.run or Path("runs") / f"{args.model}-{Path(args.profile).stem}"
    try:
        report(train_one(args, args.model, run_dir))
    except MainRankError:
        return 2  # rank 0 prints the message
    return 0
