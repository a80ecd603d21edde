"""Real city networks: OpenStreetMap import, junction selection and crops around junctions.

    net = import_osm(Path("city.osm"), Path("out/city.net.xml"))       # netconvert's OSM import
    picked = select_junctions(read_lane_graph(net), SelectRule(min_legs=3, max_count=4))
    crop_network(net, picked[0], 200.0, Path("out/city-J1.net.xml"))  # keeps ids and coords

A crop keeps every edge with a part inside a circle of `radius_m` around the junction
(netconvert's `--keep-edges.in-boundary` with a 32-gon; edges crossing the circle are kept
whole), only the largest connected part (`--keep-edges.components 1`), only edges that cars
may use, no isolated edges, and the source's coordinates and ids (`--offset.disable-
normalization`), so a crop's junction is the city's junction. The cut roads become the
crop's fringe, where sumo/demand.py places the demand. Outputs are deterministic (the date
comment netconvert writes is stripped) and written atomically.
"""

from __future__ import annotations

import math
import os
import random
import re
import subprocess
import tempfile
import zlib
from dataclasses import dataclass
from pathlib import Path

from sapi_sumo.config import ConfigError
from sapi_sumo.io import atomic_write_bytes, atomic_write_json, read_json
from sapi_sumo.sumo.binaries import binary, sumo_home
from sapi_sumo.sumo.intersections import Intersection, find_intersections
from sapi_sumo.sumo.netreader import LaneGraph

OSM_SUFFIXES = (".osm", ".osm.xml", ".osm.gz", ".osm.xml.gz")
# netconvert's recommended OSM import (SUMO docs, "Networks/Import/OpenStreetMap"), cars only
OSM_OPTIONS = (
    "--geometry.remove",
    "--roundabouts.guess",
    "--ramps.guess",
    "--junctions.join",
    "--tls.guess-signals",
    "--tls.discard-simple",
    "--tls.join",
    "--output.original-names",
    "--keep-edges.by-vclass",
    "passenger",
    "--remove-edges.isolated",
    "--no-warnings",
)
CROP_OPTIONS = (
    "--keep-edges.components",
    "1",
    "--remove-edges.isolated",
    "--keep-edges.by-vclass",
    "passenger",
    "--offset.disable-normalization",
    "--no-warnings",
)
CONTROLS = ("any", "signalised", "unsignalised")
CROP_RECORD = "crop.json"
SIGNAL_TYPES = ("traffic_light", "traffic_light_right_on_red", "traffic_light_unregulated")
_HEADER = re.compile(rb"<!-- generated on .*?-->\s*", re.DOTALL)


def is_osm(path: str | Path) -> bool:
    return str(path).endswith(OSM_SUFFIXES)


@dataclass(frozen=True)
class SelectRule:
    """Which junctions of a city network to crop around.

    junction_ids: these (in this order), else every intersection with at least `min_legs`
    legs and the `control` asked for, picked in an order shuffled with `seed` so that no two
    crops overlap (centres at least two radii apart), at most `max_count` (0: no limit).
    """

    junction_ids: tuple[str, ...] = ()
    min_legs: int = 3
    control: str = "any"  # any | signalised | unsignalised
    max_count: int = 0
    radius_m: float = 200.0
    seed: int = 1


def _signalised(junction: Intersection) -> bool:
    return junction.sumo_type in SIGNAL_TYPES


def select_junctions(graph: LaneGraph, rule: SelectRule) -> list[Intersection]:
    """The junctions to crop around; ConfigError (one line) when none is selectable."""
    found = {j.junction_id: j for j in find_intersections(graph, 1, "passenger")}
    if rule.junction_ids:
        picked = []
        for jid in rule.junction_ids:
            if jid not in graph.junctions:
                raise ConfigError(f"{graph.net_path}: junction {jid!r} not found")
            if jid not in found or found[jid].n_legs < 3:
                legs = found[jid].n_legs if jid in found else 0
                raise ConfigError(
                    f"{graph.net_path}: junction {jid!r} has {legs} leg(s), not an intersection"
                )
            picked.append(found[jid])
        return picked
    candidates = [
        j
        for _, j in sorted(found.items())
        if j.n_legs >= rule.min_legs
        and (rule.control == "any" or _signalised(j) == (rule.control == "signalised"))
    ]
    random.Random(rule.seed).shuffle(candidates)
    picked = []
    for j in candidates:
        if all(math.hypot(j.x_m - p.x_m, j.y_m - p.y_m) >= 2 * rule.radius_m for p in picked):
            picked.append(j)
        if rule.max_count and len(picked) >= rule.max_count:
            break
    if not picked:
        what = "" if rule.control == "any" else f" {rule.control}"
        raise ConfigError(
            f"{graph.net_path}: no{what} junction with {rule.min_legs} or more legs to select"
        )
    return picked


def crop_id(stem: str, junction_id: str) -> str:
    """A file-safe name of the crop of `stem` around a junction (long ids are shortened)."""
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", junction_id).strip("_") or "j"
    if len(safe) > 40:
        safe = f"{safe[:24]}_{zlib.crc32(junction_id.encode()):08x}"
    return f"{stem}-{safe}"


def crop_junction_ids(graph: LaneGraph, x_m: float, y_m: float, radius_m: float) -> set[str]:
    """Junctions a crop around (x, y) may hold: the ends of every edge with a shape point
    inside the circle (a superset of what netconvert keeps)."""
    out: set[str] = set()
    for edge in graph.edges.values():
        if edge.is_special:
            continue
        d = ((edge.shape_xy_m - (x_m, y_m)) ** 2).sum(axis=1).min() ** 0.5
        if d <= radius_m:
            out.update((edge.from_node, edge.to_node))
    return out


def _circle(x_m: float, y_m: float, radius_m: float, corners: int = 32) -> str:
    return ",".join(
        f"{x_m + radius_m * math.cos(2 * math.pi * k / corners):.2f},"
        f"{y_m + radius_m * math.sin(2 * math.pi * k / corners):.2f}"
        for k in range(corners)
    )


def _netconvert(args: list[str], out: Path, what: str) -> None:
    """Run netconvert writing `out` (atomically, without its date comment)."""
    env = dict(os.environ, PROJ_LIB=str(sumo_home() / "data" / "proj"))
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f".{out.name}.tmp-", dir=out.parent) as work:
        tmp = Path(work) / out.name
        proc = subprocess.run(
            [binary("netconvert"), *args, "-o", str(tmp)], capture_output=True, text=True, env=env
        )
        if proc.returncode != 0 or not tmp.is_file():
            lines = [ln for ln in (proc.stderr or proc.stdout).splitlines() if "rror" in ln]
            raise ConfigError(f"{what}: netconvert failed: {lines[0] if lines else '?'}")
        data = _HEADER.sub(b"", tmp.read_bytes(), count=1)
    atomic_write_bytes(out, data)


def import_osm(osm_path: Path, out: Path) -> Path:
    """Import an OpenStreetMap file with netconvert's standard type map; returns `out`."""
    if not Path(osm_path).is_file():
        raise ConfigError(f"{osm_path}: OpenStreetMap file not found")
    typemap = sumo_home() / "data" / "typemap" / "osmNetconvert.typ.xml"
    args = ["--osm-files", str(osm_path), "--type-files", str(typemap), *OSM_OPTIONS]
    _netconvert(args, out, str(osm_path))
    return out


def crop_network(net_path: Path, junction: Intersection, radius_m: float, out: Path) -> Path:
    """Crop `net_path` to a circle of `radius_m` around `junction`; returns `out`.

    `crop.json` beside it records what was cropped (source, junction, centre, radius); a
    crop whose record matches is not built again.
    """
    record = {
        "source": str(net_path),
        "junction": junction.junction_id,
        "x_m": junction.x_m,
        "y_m": junction.y_m,
        "radius_m": radius_m,
        "legs": junction.n_legs,
        "sumo_type": junction.sumo_type,
    }
    meta = out.with_name(CROP_RECORD)
    if out.is_file() and read_json(meta) == record:
        return out
    meta.unlink(missing_ok=True)
    boundary = _circle(junction.x_m, junction.y_m, radius_m)
    args = ["-s", str(net_path), "--keep-edges.in-boundary", boundary, *CROP_OPTIONS]
    _netconvert(args, out, f"{net_path}: crop around {junction.junction_id}")
    atomic_write_json(meta, record)
    return out


__all__ = [
    "CONTROLS",
    "CROP_RECORD",
    "OSM_OPTIONS",
    "SelectRule",
    "crop_id",
    "crop_junction_ids",
    "crop_network",
    "import_osm",
    "is_osm",
    "select_junctions",
]
