"""`sapi-sumo train`, `train-all` and `model-summary`."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from sapi_sumo.config import load_profile, replace

log = logging.getLogger(__name__)


def _config(args: argparse.Namespace, model: str):
    """(profile, TrainConfig, model kwargs) for `model`: the profile's [train] table with the
    model's own [per_model.<model>] keys on top (e.g. a lower lr for a baseline)."""
    from sapi_sumo.train import train_config_from_profile

    profile = load_profile(args.profile, args.overrides)
    per_model = profile.get("per_model", {}).get(model, {})
    profile = {**profile, "train": {**profile.get("train", {}), **per_model}}
    config, model_kwargs = train_config_from_profile(profile)
    if args.device:
        config = replace(config, device=args.device)
    if args.epochs:
        config = replace(config, epochs=args.epochs)
    return profile, config, model_kwargs


def _data(args: argparse.Namespace) -> Path:
    return args.data or Path("data") / Path(args.profile).stem


def _train_one(args: argparse.Namespace, name: str, run: Path) -> dict:
    """Train model `name` into `run` with the profile's settings for that model.

    The profile's [model] table holds SAPI widths, so only the SAPI family receives it.
    """
    from sapi_sumo.train import train

    profile, config, model_kwargs = _config(args, name)
    log.info("training %s -> %s", name, run)
    return train(
        _data(args),
        run,
        name,
        config,
        model_kwargs=model_kwargs if name.startswith("sapi") else {},
        resume=args.resume,
        overwrite=args.overwrite,
        profile_source=profile.get("_source"),
    )


def main(args: argparse.Namespace) -> int:
    run = args.run or Path("runs") / f"{args.model}-{Path(args.profile).stem}"
    summary = _train_one(args, args.model, run)
    print(f"run: {summary['run_dir']}  (best val 6 s ADE {summary.get('best_val_ade_6s')})")
    return 0


def train_all(args: argparse.Namespace) -> int:
    from sapi_sumo.models.registry import model_names

    for name in args.models or model_names():
        run = args.runs_root / f"{name}-{Path(args.profile).stem}"
        _train_one(args, name, run)
        print(f"run: {run}")
    return 0


def summary(args: argparse.Namespace) -> int:
    from sapi_sumo.models.registry import model_summary

    print(model_summary(args.model, raster_hw=(args.height_px, args.width_px)))
    return 0
