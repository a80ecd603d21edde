"""`sapi-sumo train`, `train-all` and `model-summary`."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from sapi_sumo.config import ConfigError, load_profile, replace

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
        if args.device not in ("auto", "cpu") and not args.device.startswith("cuda"):
            raise ConfigError(f"--device: {args.device!r} must be auto, cpu or cuda[:n]")
        config = replace(config, device=args.device)
    if args.epochs is not None:
        if args.epochs < 1:
            raise ConfigError(f"--epochs: {args.epochs} must be >= 1")
        config = replace(config, epochs=args.epochs)
    return profile, config, model_kwargs


def _check_model_table(args: argparse.Namespace, name: str) -> None:
    """The profile's [model] table must build the model (unknown keys, bad widths)."""
    from sapi_sumo.models.registry import create_model

    profile, _config_, model_kwargs = _config(args, name)
    if not name.startswith("sapi") or not model_kwargs:
        return
    try:
        create_model(name, **model_kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{profile.get('_source')}: model: {exc}") from None


def _data(args: argparse.Namespace) -> Path:
    return args.data or Path("data") / Path(args.profile).stem


def _train_one(args: argparse.Namespace, name: str, run: Path) -> dict:
    """Train model `name` into `run` with the profile's settings for that model.

    The profile's [model] table holds SAPI widths, so only the SAPI family receives it.
    """
    from sapi_sumo.train import train

    profile, config, model_kwargs = _config(args, name)
    data = _data(args)
    if data.exists() and not data.is_dir():
        raise ConfigError(f"{data}: is a file, expected a dataset folder")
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


def _report(summary: dict) -> None:
    state = "already trained, kept" if summary.get("skipped") else "trained"
    print(
        f"run: {summary['run_dir']}  ({state}; best val 6 s ADE "
        f"{summary.get('best_val_ade_6s'):.3f} m at epoch {summary.get('best_epoch')})"
    )


def main(args: argparse.Namespace) -> int:
    from sapi_sumo.models.registry import create_model

    create_model(args.model)  # an unknown name fails before anything else
    _check_model_table(args, args.model)
    run = args.run or Path("runs") / f"{args.model}-{Path(args.profile).stem}"
    _report(_train_one(args, args.model, run))
    return 0


def train_all(args: argparse.Namespace) -> int:
    from sapi_sumo.models.registry import create_model, model_names

    names = args.models or model_names()
    for name in names:  # every model and its settings are checked before the first trains
        create_model(name)
        _config(args, name)
        _check_model_table(args, name)
    for name in names:
        run = args.runs_root / f"{name}-{Path(args.profile).stem}"
        _report(_train_one(args, name, run))
    return 0


def summary(args: argparse.Namespace) -> int:
    from sapi_sumo.models.registry import model_summary

    print(model_summary(args.model, raster_hw=(args.height_px, args.width_px)))
    return 0
