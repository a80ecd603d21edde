"""`sapi-sumo evaluate`: evaluate run folders on a dataset split and write a report folder."""

from __future__ import annotations

import argparse
import glob
import logging
from collections.abc import Sequence
from pathlib import Path

from sapi_sumo.config import ConfigError

log = logging.getLogger(__name__)

DEFAULT_RUNS = ("runs/*",)


def expand_runs(patterns: Sequence[str | Path]) -> list[Path]:
    """Run folders named by paths or globs, in order, without duplicates.

    Folders without config.json are skipped with a warning (a glob such as runs/* may catch
    unrelated folders); ConfigError when none remain.
    """
    found: list[Path] = []
    for pattern in patterns:
        text = str(pattern)
        matches = sorted(glob.glob(text)) if glob.has_magic(text) else [text]
        if not matches:
            log.warning("%s: matches no folder", text)
        for match in matches:
            path = Path(match)
            if not (path / "config.json").is_file():
                log.warning("%s: not a run folder (no config.json), skipped", path)
                continue
            if path.resolve() not in {p.resolve() for p in found}:
                found.append(path)
    if not found:
        shown = " ".join(str(p) for p in patterns)
        raise ConfigError(f"{shown}: no run folder (with config.json) to evaluate")
    return found


def main(args: argparse.Namespace) -> int:
    from sapi_sumo.data.reader import open_dataset
    from sapi_sumo.evaluate import evaluate_runs

    runs = expand_runs(getattr(args, "runs", None) or DEFAULT_RUNS)
    dataset = open_dataset(args.data)
    report = args.report or Path("reports") / dataset.name
    results = evaluate_runs(
        runs,
        args.data,
        report,
        split=getattr(args, "split", "test"),
        device=getattr(args, "device", "auto"),
        overwrite=getattr(args, "overwrite", False),
    )
    print(results["markdown_table"])
    print(f"report: {report}")
    return 0
