"""`sapi-sumo verify`: every shard of a dataset against its manifest (size and sha256)."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "check a dataset folder: every shard's size and sha256 against manifest.json"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=Path, required=True, help="dataset folder")


def run(args: argparse.Namespace) -> int:
    from sapi_sumo.data.manifest import open_dataset

    info = open_dataset(args.data)
    shards = [s for split in info.shards.values() for s in split]
    size = sum(s.path.stat().st_size for s in shards)
    print(f"{info.root}: {len(shards)} shards, {size:,} bytes: sizes and sha256 match the manifest")
    return 0
