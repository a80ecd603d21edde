"""`sapi-sumo networks`: build the shipped networks with netconvert (and draw them)."""

from __future__ import annotations

import argparse
import logging

HELP = "build every shipped network (or the named ones) with netconvert"
log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("names", nargs="*", help="network names (default: all shipped)")
    p.add_argument("--force", action="store_true", help="rebuild even if up to date")
    p.add_argument("--png", action="store_true", help="also draw networks/<name>/<name>.png")


def run(args: argparse.Namespace) -> int:
    from sapi_sumo.scene.netplot import draw_network_png
    from sapi_sumo.sumo.build import build_network, network_names

    for name in args.names or network_names():
        path = build_network(name, force=args.force)
        log.info("network %s -> %s", name, path)
        if args.png:
            log.info("drawing %s", draw_network_png(path, path.with_name(f"{name}.png")))
    return 0
