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


def main(args: argparse.Namespace) -> int:
    from sapi_sumo.train import train

    profile, config, model_kwargs = _config(args, args.model)
    run = args.run or Path("runs") / f"{args.model}-{Path(args.profile).stem}"
    summary = train(
        _data(args),
        run,
        args.model,
        config,
        model_kwargs=model_kwargs,
        resume=args.resume,
        overwrite=args.overwrite,
        profile_source=profile.get("_source"),
    )
    print(f"run: {summary['run_dir']}  (best val 6 s ADE {summary.get('best_val_ade_6s')})")
    return 0


def train_all(args: argparse.Namespace) -> int:
    from sapi_sumo.models.registry import model_names
    from sapi_sumo.train import train

    root = args.runs_root
    for name in args.models or model_names():
        profile, config, model_kwargs = _config(args, name)
        run = root / f"{name}-{Path(args.profile).stem}"
        kwargs = model_kwargs if name.startswith("sapi") else {}
        log.info("training %s -> %s", name, run)
        train(
            _data(args),
            run,
            name,
            config,
            model_kwargs=kwargs,
            resume=args.resume,
            overwrite=args.overwrite,
            profile_source=profile.get("_source"),
        )
        print(f"run: {run}")
    return 0


def summary(args: argparse.Namespace) -> int:
    from sapi_sumo.models.registry import model_summary

    print(model_summary(args.model, raster_hw=(args.height_px, args.width_px)))
    return 0
