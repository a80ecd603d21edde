"""Command line: `sapi-sumo <command>` / `python -m sapi_sumo <command>`.

Every command has `--help`. Errors in the user's input (a bad network, scenario, density,
shard, checkpoint or option) print one line naming the file or key and exit with status 2; a
full disk or a missing permission one line and status 1; Ctrl-C 130 and SIGTERM 143, keeping
every finished output; a bug one line and status 1 (its traceback with `-v`). Logging is
configured here and only here.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import re
import signal
import sys
from collections.abc import Callable
from pathlib import Path

from sapi_sumo.config import ConfigError, Terminated
from sapi_sumo.io import user_os_error

log = logging.getLogger("sapi_sumo")

COMMANDS: dict[str, tuple[str, Callable[[argparse.ArgumentParser], None], str]] = {}
PROFILE_HELP = "a profile of sapi_sumo/profiles (tiny, demo, default, paper) or a TOML path"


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
    p.add_argument(
        "--overwrite", action="store_true", help="re-run finished runs (replacing their folders)"
    )


@command(
    "dataset",
    "build a dataset folder: simulations -> windows -> rasters -> Parquet shards",
    "sapi_sumo.commands.dataset:main",
)
def _dataset(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", default="default", help=PROFILE_HELP)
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
        "--overwrite",
        action="store_true",
        help="replace a dataset this tool made with another config (only its own files)",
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
    p.add_argument(
        "--overwrite", action="store_true", help="replace an examples PNG this tool wrote"
    )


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
    p.add_argument("--overwrite", action="store_true", help="replace frames this tool wrote")


def _train_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", default="default", help=PROFILE_HELP)
    p.add_argument("--data", type=Path, default=None, help="dataset folder [data/<profile>]")
    p.add_argument("--device", default=None, help="auto (CUDA when present) | cpu | cuda[:n]")
    p.add_argument("--epochs", type=int, default=None, help="override the profile's epochs")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue a killed run from its last checkpoint (starts over if it has none)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace a run folder this tool wrote")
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
    p.add_argument(
        "--overwrite", action="store_true", help="replace a report folder this tool wrote"
    )


@command(
    "verify",
    "check a dataset folder: every shard's size and sha256 against manifest.json",
    "sapi_sumo.commands.dataset:verify",
)
def _verify(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=Path, required=True, help="dataset folder")


@command(
    "clean",
    "remove the outputs sapi-sumo wrote under a folder (data/, runs/, reports/, tracks/), "
    "and the built networks; nothing else",
    "sapi_sumo.commands.clean:main",
)
def _clean(p: argparse.ArgumentParser) -> None:
    p.add_argument("--root", type=Path, default=Path("."), help="the checkout [.]")


@command("bench", "print measured speed and size figures of every stage", "sapi_sumo.bench:main")
def _bench(p: argparse.ArgumentParser) -> None:
    p.add_argument("--only", action="append", default=None, help="run only this benchmark")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sapi-sumo", description=__doc__.splitlines()[0])
    parser.add_argument(
        "-v", "--verbose", action="store_true", help="debug logging and tracebacks of bugs"
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (help_text, add_arguments, _target) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        add_arguments(p)
    return parser


# `--section.key=value` overrides of profile keys (`--per_model.resnet34.lr=0.001` too)
OVERRIDE = re.compile(r"^--[a-z_][a-z0-9_]*(\.[a-z0-9_]+)+=")
# commands that read a profile and so take overrides
TAKES_OVERRIDES = {"dataset", "train", "train-all"}


def _on_sigterm(_signum: int, _frame: object) -> None:
    raise Terminated("terminated (SIGTERM)")


def _close_progress_bars() -> None:
    """End every progress bar so that a message starts on its own line."""
    from tqdm import tqdm

    for bar in list(getattr(tqdm, "_instances", ())):
        bar.close()


def _fail(command: str, message: str) -> None:
    _close_progress_bars()
    print(f"sapi-sumo {command}: error: {message}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    overrides = [a for a in argv if OVERRIDE.match(a)]
    args = build_parser().parse_args([a for a in argv if a not in overrides])
    args.overrides = [a[2:] for a in overrides]
    if overrides and args.command not in TAKES_OVERRIDES:
        _fail(
            args.command,
            f"{overrides[0]}: {args.command} reads no profile, so it takes no overrides",
        )
        return 2
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(message)s",
        datefmt="%H:%M:%S",
    )
    module_name, func_name = COMMANDS[args.command][2].split(":")
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        func = getattr(importlib.import_module(module_name), func_name)
        return int(func(args) or 0)
    except ConfigError as exc:  # the user's input: one line, status 2
        _fail(args.command, str(exc))
        return 2
    except OSError as exc:
        if not user_os_error(exc) or args.verbose:
            raise
        where = f"{exc.filename}: " if exc.filename else ""
        _fail(args.command, f"{where}{exc.strerror or exc}")  # a full disk, no permission, ...
        return 1
    except KeyboardInterrupt as exc:
        _close_progress_bars()
        what = str(exc) if str(exc) else "finished outputs are kept"
        kind = "terminated" if isinstance(exc, Terminated) else "interrupted"
        print(f"sapi-sumo {args.command}: {kind}: {what}", file=sys.stderr)
        return 143 if isinstance(exc, Terminated) else 130
    except Exception as exc:  # a bug: say so in one line, the traceback with -v
        if args.verbose:
            raise
        _fail(
            args.command,
            f"internal error: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
            " (a bug; rerun with -v for the traceback)",
        )
        return 1
    finally:
        signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
