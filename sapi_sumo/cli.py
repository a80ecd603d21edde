"""Command line: `sapi-sumo <command>` / `python -m sapi_sumo <command>`.

Every command has `--help`. Errors in the user's input (a bad network, scenario, density,
shard or checkpoint) print one line naming the file and the problem and exit with status 2.
Logging is configured here and only here.
"""

from __future__ import annotations

import argparse
import logging
import re
import sys
from collections.abc import Callable
from pathlib import Path

from sapi_sumo.config import ConfigError

log = logging.getLogger("sapi_sumo")

COMMANDS: dict[str, tuple[str, Callable[[argparse.ArgumentParser], None], str]] = {}


def command(name: str, help_text: str, target: str):
    """Register `add_arguments` for a command whose implementation is `module:function`."""

    def deco(add_arguments: Callable[[argparse.ArgumentParser], None]):
        COMMANDS[name] = (help_text, add_arguments, target)
        return add_arguments

    return deco


@command(
    "networks",
    "build every shipped network (or the named ones) with netconvert",
    "sapi_sumo.commands.networks:main",
)
def _networks(p: argparse.ArgumentParser) -> None:
    p.add_argument("names", nargs="*", help="network names (default: all shipped)")
    p.add_argument("--force", action="store_true", help="rebuild even if up to date")
    p.add_argument("--png", action="store_true", help="also draw networks/<name>/<name>.png")


@command(
    "simulate",
    "run SUMO simulations of scenarios at densities and record tracks",
    "sapi_sumo.commands.simulate:main",
)
def _simulate(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scenario",
        action="append",
        default=None,
        help="scenario name or TOML path; repeatable; 'all' (default) for every one",
    )
    p.add_argument(
        "--density",
        action="append",
        default=None,
        help="density level (low, medium, high, ...) or mean veh/h per approach; "
        "repeatable; default: every level of the scenario",
    )
    p.add_argument(
        "--net",
        default=None,
        help="any SUMO .net.xml instead of the shipped scenarios (generic demand)",
    )
    p.add_argument("--runs", type=int, default=None, help="runs per density (default: scenario's)")
    p.add_argument("--duration-s", type=float, default=None, help="recorded seconds per run")
    p.add_argument("--out", type=Path, default=Path("tracks"), help="output folder [tracks]")
    p.add_argument("--workers", type=int, default=None, help="worker processes [all cores]")
    p.add_argument("--overwrite", action="store_true", help="re-run finished runs")


@command(
    "dataset",
    "build a dataset folder: simulations -> windows -> rasters -> Parquet shards",
    "sapi_sumo.commands.dataset:main",
)
def _dataset(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", default="default", help="tiny | default | paper | a TOML path")
    p.add_argument("--data", type=Path, default=None, help="dataset folder [data/<profile>]")
    p.add_argument(
        "--density",
        action="append",
        default=None,
        help="density level or mean veh/h per approach (repeatable); default: the profile's levels",
    )
    p.add_argument("--net", default=None, help="any SUMO .net.xml instead of the shipped scenarios")
    p.add_argument("--workers", type=int, default=None, help="worker processes [all cores]")
    p.add_argument(
        "--overwrite", action="store_true", help="replace a dataset folder made with another config"
    )
    p.epilog = "Any profile key can be overridden: --dataset.stride_steps=2"


@command(
    "dataset-stats",
    "print a dataset's counts and write a PNG grid of example samples",
    "sapi_sumo.commands.dataset:stats",
)
def _dataset_stats(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=Path, required=True, help="dataset folder")
    p.add_argument("--out", type=Path, default=None, help="PNG path [DATA/examples.png]")
    p.add_argument("--samples", type=int, default=4, help="example samples in the grid")


@command(
    "render-frame",
    "write a PNG of one vehicle's scene, LRA, traffic and stacked input",
    "sapi_sumo.commands.dataset:render_frame",
)
def _render_frame(p: argparse.ArgumentParser) -> None:
    p.add_argument("--tracks", type=Path, required=True, help="a run folder with tracks.parquet")
    p.add_argument(
        "--vehicle",
        action="append",
        default=None,
        help="target vehicle id (repeatable; default: one turning vehicle)",
    )
    p.add_argument("--time-s", type=float, default=None, help="time (default: mid-track)")
    p.add_argument("--out", type=Path, default=Path("frames"), help="output folder [frames]")


def _train_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", default="default", help="tiny | default | paper | a TOML path")
    p.add_argument("--data", type=Path, default=None, help="dataset folder [data/<profile>]")
    p.add_argument("--device", default=None, help="auto (CUDA when present) | cpu | cuda[:n]")
    p.add_argument("--epochs", type=int, default=None, help="override the profile's epochs")
    p.add_argument("--resume", action="store_true", help="continue a killed run where it stopped")
    p.add_argument("--overwrite", action="store_true", help="replace an existing run folder")
    p.epilog = "Any profile key can be overridden: --train.lr=0.001 --model.scene_hidden=512"


@command(
    "train",
    "train one model on a dataset folder; writes a run folder",
    "sapi_sumo.commands.train:main",
)
def _train(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", default="sapi", help="a registered model name [sapi]")
    p.add_argument("--run", type=Path, default=None, help="run folder [runs/<model>-<profile>]")
    _train_common(p)


@command(
    "train-all",
    "train every registered model (or the named ones)",
    "sapi_sumo.commands.train:train_all",
)
def _train_all(p: argparse.ArgumentParser) -> None:
    p.add_argument("models", nargs="*", help="model names (default: all registered)")
    p.add_argument("--runs-root", type=Path, default=Path("runs"), help="parent of run folders")
    _train_common(p)


@command(
    "model-summary",
    "print a model's layers and parameter count",
    "sapi_sumo.commands.train:summary",
)
def _model_summary(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", default="sapi", help="a registered model name [sapi]")
    p.add_argument("--height-px", type=int, default=96)
    p.add_argument("--width-px", type=int, default=48)


@command(
    "eval",
    "evaluate trained runs on a dataset's test split; writes a report folder",
    "sapi_sumo.commands.evaluate:main",
)
def _eval(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=Path, required=True, help="dataset folder")
    p.add_argument("--runs", nargs="+", default=["runs/*"], help="run folders or globs [runs/*]")
    p.add_argument("--report", type=Path, default=None, help="report folder [reports/<dataset>]")
    p.add_argument("--split", default="test", help="split to evaluate [test]")
    p.add_argument("--device", default="auto", help="auto | cpu | cuda[:n]")


@command("bench", "print measured speed and size figures of every stage", "sapi_sumo.bench:main")
def _bench(p: argparse.ArgumentParser) -> None:
    p.add_argument("--only", action="append", default=None, help="run only this benchmark")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sapi-sumo", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (help_text, add_arguments, _target) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    # `--section.key=value` overrides of profile keys, passed through to the command
    overrides = [a for a in argv if re.match(r"^--[a-z_]+\.[a-z_.]+=", a)]
    args = build_parser().parse_args([a for a in argv if a not in overrides])
    args.overrides = [a[2:] for a in overrides]
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(message)s",
        datefmt="%H:%M:%S",
    )
    module_name, func_name = COMMANDS[args.command][2].split(":")
    import importlib

    func = getattr(importlib.import_module(module_name), func_name)
    try:
        return int(func(args) or 0)
    except (ConfigError, FileNotFoundError, ValueError) as exc:
        print(f"sapi-sumo {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"sapi-sumo {args.command}: interrupted; finished outputs are kept", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
