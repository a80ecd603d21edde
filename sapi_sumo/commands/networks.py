"""`sapi-sumo networks`: build the shipped networks (and optionally draw them)."""

from __future__ import annotations

import argparse
import logging

from sapi_sumo.sumo.networks import build_network, network_names

log = logging.getLogger(__name__)


def main(args: argparse.Namespace) -> int:
    for name in args.names or network_names():
        path = build_network(name, force=args.force)
        log.info("network %s -> %s", name, path)
        if args.png:
            from sapi_sumo.netplot import draw_network_png

            png = draw_network_png(path, path.with_name(f"{name}.png"))
            log.info("drawing %s", png)
    return 0
