"""Command line: `sapi-sumo <command>` / `python -m sapi_sumo <command>`.

Every command is a module of sapi_sumo/commands with HELP, add_arguments(parser) and
run(args); COMMANDS below lists them. Errors in the user's input (a bad network, scenario,
density, shard, checkpoint or option) print one line naming the file or key and exit with
status 2; a full disk or a missing permission one line and status 1; Ctrl-C 130 and SIGTERM
143, keeping every finished output; a bug one line and status 1 (its traceback with `-v`).
Logging is configured here and only here.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import re
import signal
import sys
from types import ModuleType

from sapi_sumo.config import ConfigError, Terminated
from sapi_sumo.io import user_os_error
from sapi_sumo.progress import close_all

# command name -> module of sapi_sumo.commands, in the order `--help` lists them
COMMANDS = {
    "networks": "networks",
    "simulate": "simulate",
    "dataset": "dataset",
    "dataset-stats": "dataset_stats",
    "render-frame": "render_frame",
    "whatif": "whatif",
    "verify": "verify",
    "train": "train",
    "train-all": "train_all",
    "model-summary": "model_summary",
    "eval": "evaluate",
    "table": "table",
    "compare": "compare",
    "export": "export",
    "export-av2": "export_av2",
    "import-av2": "import_av2",
    "bench": "bench",
    "gpu-check": "gpu_check",
    "clean": "clean",
}
# `--section.key=value` overrides of profile keys (`--per_model.resnet34.lr=0.001` too)
OVERRIDE = re.compile(r"^--[a-z_][a-z0-9_]*(\.[a-z0-9_]+)+=")


def command_module(name: str) -> ModuleType:
    """The module implementing command `name`."""
    return importlib.import_module(f"sapi_sumo.commands.{COMMANDS[name]}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sapi-sumo", description=__doc__.splitlines()[0])
    parser.add_argument(
        "-v", "--verbose", action="store_true", help="debug logging and tracebacks of bugs"
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        module = command_module(name)
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
    return parser


def _on_sigterm(_signum: int, _frame: object) -> None:
    raise Terminated("terminated (SIGTERM)")


def _fail(command: str, message: str) -> None:
    close_all()
    print(f"sapi-sumo {command}: error: {message}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    overrides = [a for a in argv if OVERRIDE.match(a)]
    args = build_parser().parse_args([a for a in argv if a not in overrides])
    args.overrides = [a[2:] for a in overrides]
    module = command_module(args.command)
    if overrides and not getattr(module, "TAKES_OVERRIDES", False):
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
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        return int(module.run(args) or 0)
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
        close_all()
        what = str(exc) if str(exc) else "finished outputs are kept"
        kind = "terminated" if isinstance(exc, Terminated) else "interrupted"
        print(f"sapi-sumo {args.command}: {kind}: {what}", file=sys.stderr)
        return 143 if isinstance(exc, Terminated) else 130
    except Exception as exc:  # a bug: say so in one line, the traceback with -v
        if args.verbose:
            raise
        first = str(exc).splitlines()[0] if str(exc) else ""
        _fail(
            args.command,
            f"internal error: {type(exc).__name__}: {first} (a bug; rerun with -v for the traceback)",
        )
        return 1
    finally:
        signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
