"""Options several commands share (not a command)."""

from __future__ import annotations

import argparse
from pathlib import Path

PROFILE_HELP = "a profile of sapi_sumo/profiles (tiny, demo, default, paper) or a TOML path"


def add_train_options(p: argparse.ArgumentParser) -> None:
    """What `train` and `train-all` both take."""
    p.add_argument("--profile", default="default", help=PROFILE_HELP)
    p.add_argument(
        "--data",
        type=Path,
        action="append",
        default=None,
        help="dataset folder [data/<profile>]; repeat to train on several together, mixed by "
        "[train] data_weights (docs/real-data.md)",
    )
    p.add_argument("--device", default=None, help="auto (CUDA when present) | cpu | cuda[:n]")
    p.add_argument("--epochs", type=int, default=None, help="override the profile's epochs")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue a killed run from its last checkpoint (starts over if it has none)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace a run folder this tool wrote")
    p.epilog = "Any profile key can be overridden: --train.lr=0.001 --per_model.lstm.lr=0.0003"
