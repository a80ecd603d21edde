"""Intersection networks: build the shipped ones with netconvert, read any `.net.xml`.

A shipped network lives in `networks/<name>/` as plain XML (`<name>.nod.xml`, `<name>.edg.xml`,
optionally `<name>.con.xml` / `<name>.tll.xml`) plus `network.toml`, which says what the network
claims to be (junction kind, control, legs, movements). `build_network` turns the XML into
`networks/<name>/<name>.net.xml`; the build is deterministic (the date comment netconvert
writes is stripped) and skipped when the sources have not changed.

For any other network (hand-made or imported from OpenStreetMap) `find_intersections` finds
the junctions with three or more legs and `approaches_of` the ways into and out of them.
"""

from __future__ import annotations

import gzip
import hashlib
import math
import os
import re
import subprocess
import tempfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from sapi_sumo.config import NETWORKS_DIR, ConfigError, load_toml
from sapi_sumo.sumo.binaries import binary

# Options shared by every shipped network. Node coordinates stay as written (the
# intersection centre is the origin); no U-turns; lanes 3.5 m wide come from the edge XML.
NETCONVERT_OPTIONS = (
    "--offset.disable-normalization",
    "--no-turnarounds",
    "--junctions.corner-detail",
    "5",
    "--tls.default-type",
    "static",
    "--tls.cycle.time",
    "90",
    "--no-warnings",
)
_SOURCE_SUFFIXES = {".nod.xml": "-n", ".edg.xml": "-e", ".con.xml": "-x", ".tll.xml": "-i"}
_HEADER = re.compile(rb"<!-- generated on .*?-->\s*", re.DOTALL)


@dataclass(frozen=True)
class NetworkInfo:
    """What a shipped network claims (from `network.toml`)."""

    name: str
    junction_id: str
    junction_kind: str  # four_leg | t
    control: str  # signalised | priority | allway_stop | right_before_left
    sumo_junction_type: str
    legs: int
    approaches: tuple[str, ...]
    movements: dict[str, tuple[str, ...]]


def network_names() -> list[str]:
    return sorted(p.name for p in NETWORKS_DIR.iterdir() if (p / "network.toml").is_file())


def network_info(name: str) -> NetworkInfo:
    path = NETWORKS_DIR / name / "network.toml"
    if not path.is_file():
        raise ConfigError(f"{path}: unknown network {name!r} (known: {', '.join(network_names())})")
    data = load_toml(path)
    return NetworkInfo(
        name=name,
        junction_id=data["junction_id"],
        junction_kind=data["junction_kind"],
        control=data["control"],
        sumo_junction_type=data["sumo_junction_type"],
        legs=int(data["legs"]),
        approaches=tuple(data["approaches"]),
        movements={k: tuple(v) for k, v in data["movements"].items()},
    )


def _sources(name: str) -> list[Path]:
    folder = NETWORKS_DIR / name
    return [
        folder / f"{name}{suffix}"
        for suffix in _SOURCE_SUFFIXES
        if (folder / f"{name}{suffix}").is_file()
    ]


def _sources_digest(sources: list[Path]) -> str:
    h = hashlib.sha256()
    for path in sources:
        h.update(path.name.encode())
        h.update(path.read_bytes())
    h.update(" ".join(NETCONVERT_OPTIONS).encode())
    return h.hexdigest()


def build_network(name: str, *, force: bool = False) -> Path:
    """Build `networks/<name>/<name>.net.xml` from its plain XML; returns the net path."""
    network_info(name)  # unknown names fail here, with the list of known ones
    sources = _sources(name)
    out = NETWORKS_DIR / name / f"{name}.net.xml"
    stamp = out.with_suffix(".sha256")
    digest = _sources_digest(sources)
    if not force and out.is_file() and stamp.is_file() and stamp.read_text().strip() == digest:
        return out
    if out.exists() and not stamp.is_file():
        raise ConfigError(
            f"{out}: exists but was not built by sapi-sumo (no {stamp.name}); not replacing it"
        )
    args = [binary("netconvert")]
    for path in sources:
        args += [_SOURCE_SUFFIXES[path.name[len(name) :]], str(path)]
    fd, tmp = tempfile.mkstemp(suffix=".net.xml", dir=out.parent)
    os.close(fd)
    try:
        proc = subprocess.run(
            args + ["-o", tmp, *NETCONVERT_OPTIONS], capture_output=True, text=True
        )
        if proc.returncode != 0:
            first = (proc.stderr or proc.stdout).strip().splitlines()
            raise ConfigError(
                f"{sources[0].parent}: netconvert failed: {first[0] if first else '?'}"
            )
        data = Path(tmp).read_bytes()
        Path(tmp).write_bytes(_HEADER.sub(b"", data, count=1))
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    stamp.write_text(digest + "\n")
    return out


NET_SUFFIXES = (".net.xml.gz", ".net.xml", ".xml.gz", ".xml")


def network_stem(network: str | Path) -> str:
    """The name of a network: a shipped name as is, a file's name without `.net.xml[.gz]`."""
    name = Path(network).name
    for suffix in NET_SUFFIXES:
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return name


def remove_built_networks() -> int:
    """Delete every `networks/<name>/<name>.net.xml` this tool built (it has its stamp)."""
    count = 0
    for name in network_names():
        out = NETWORKS_DIR / name / f"{name}.net.xml"
        stamp = out.with_suffix(".sha256")
        if out.is_file() and stamp.is_file():
            out.unlink()
            stamp.unlink()
            count += 1
    return count


def resolve_network(network: str) -> Path:
    """A shipped network name (built on demand) or a path to an existing `.net.xml[.gz]`."""
    if network.endswith(NET_SUFFIXES) or os.sep in network:
        path = Path(network)
        check_net_file(path)
        return path
    return build_network(network)


def check_net_file(path: Path) -> None:
    """Fail with one line naming the file if it is missing or not a readable SUMO network."""
    if not path.is_file():
        raise ConfigError(f"{path}: network file not found")
    try:
        _read_net(str(path.resolve()), path.stat().st_mtime_ns)
    except ConfigError:
        raise
    except Exception as exc:  # sumolib raises SAX errors, KeyErrors, ... on broken files
        text = str(exc).strip().splitlines()
        raise ConfigError(
            f"{path}: not a valid SUMO network ({text[0] if text else type(exc).__name__})"
        ) from None


@lru_cache(maxsize=8)
def _read_net(path: str, _mtime_ns: int):
    import sumolib

    net = sumolib.net.readNet(path, withInternal=True)
    if not net.getEdges():
        raise ConfigError(f"{path}: not a valid SUMO network (no edges)")
    return net


def read_net(path: Path):
    """The sumolib network (cached per file and modification time)."""
    check_net_file(path)
    return _read_net(str(path.resolve()), path.stat().st_mtime_ns)


# --------------------------------------------------------------------------------------------
# Intersections and their approaches, on any network


@dataclass(frozen=True)
class Leg:
    """One leg of an intersection: the edge into it, the edge out of it, and their sources."""

    name: str  # compass name (N, E, S, W, or NE...) of the leg seen from the junction
    in_edge: str | None  # edge entering the junction
    source_edge: str | None  # furthest upstream edge that leads only to in_edge (demand origin)
    exit_edge: str | None  # edge leaving the junction on this leg
    sink_edge: str | None  # furthest downstream edge reached from exit_edge only
    exits_by_movement: dict[str, str]  # from in_edge: movement -> exit edge on another leg


@dataclass(frozen=True)
class Intersection:
    junction_id: str
    x_m: float
    y_m: float
    sumo_type: str
    legs: tuple[Leg, ...]


# SUMO connection `dir` -> movement label (also used to label dataset samples)
DIRECTION_TO_MOVEMENT = {
    "l": "left",
    "L": "left",
    "s": "straight",
    "r": "right",
    "R": "right",
    "t": "u_turn",
}
_COMPASS = ("E", "NE", "N", "NW", "W", "SW", "S", "SE")


def movement_of_direction(direction: str) -> str:
    """SUMO connection `dir` (s, l, L, r, R, t) -> movement label."""
    return DIRECTION_TO_MOVEMENT.get(direction, "straight")


def _compass(dx: float, dy: float, four: bool) -> str:
    angle = math.atan2(dy, dx)
    if four:
        return ("E", "N", "W", "S")[round(angle / (math.pi / 2)) % 4]
    return _COMPASS[round(angle / (math.pi / 4)) % 8]


def find_intersections(net_path: Path, min_legs: int = 3) -> list[Intersection]:
    """Junctions with at least `min_legs` legs.

    A leg is a direction out of the junction: incoming and outgoing edges whose first 20 m
    point the same way (within 35 degrees) belong to one leg, so two one-way edges of a road
    count once even where they end at different nodes (as at our edge splits).
    """
    net = read_net(net_path)
    found = []
    for node in net.getNodes():
        if node.getType() in ("internal", "dead_end"):
            continue
        legs = _group_legs(node)
        if len(legs) >= min_legs:
            found.append(_intersection(net, node, legs))
    return found


def _bearing(edge, node, probe_m: float = 20.0) -> float:
    """Angle (rad) from the junction towards the edge, measured `probe_m` along it."""
    shape = edge.getShape()
    if edge.getToNode() is node:
        shape = shape[::-1]
    x0, y0 = node.getCoord()
    walked = 0.0
    px, py = shape[-1]
    for (ax, ay), (bx, by) in zip(shape, shape[1:], strict=False):
        seg = math.hypot(bx - ax, by - ay)
        if walked + seg >= probe_m and seg > 0:
            f = (probe_m - walked) / seg
            px, py = ax + f * (bx - ax), ay + f * (by - ay)
            break
        walked += seg
    return math.atan2(py - y0, px - x0)


def _group_legs(node) -> list[dict]:
    items = [("in", e, _bearing(e, node)) for e in node.getIncoming() if not e.isSpecial()]
    items += [("out", e, _bearing(e, node)) for e in node.getOutgoing() if not e.isSpecial()]
    legs: list[dict] = []
    for kind, edge, angle in sorted(items, key=lambda t: t[2]):
        for leg in legs:
            diff = abs((angle - leg["angle"] + math.pi) % (2 * math.pi) - math.pi)
            if diff < math.radians(35) and kind not in leg:
                leg[kind] = edge
                break
        else:
            legs.append({"angle": angle, kind: edge})
    return legs


def _intersection(net, node, legs_found: list[dict]) -> Intersection:
    cx, cy = node.getCoord()
    four = len(legs_found) == 4
    legs = []
    names_used: set[str] = set()
    for pair in sorted(legs_found, key=lambda d: d["angle"]):
        name = _compass(math.cos(pair["angle"]), math.sin(pair["angle"]), four)
        while name in names_used:
            name += "'"
        names_used.add(name)
        in_edge, out_edge = pair.get("in"), pair.get("out")
        exits = {}
        if in_edge is not None:
            for to_edge, conns in in_edge.getOutgoing().items():
                for conn in conns:
                    exits.setdefault(movement_of_direction(conn.getDirection()), to_edge.getID())
        legs.append(
            Leg(
                name=name,
                in_edge=in_edge.getID() if in_edge else None,
                source_edge=_walk(in_edge, upstream=True).getID() if in_edge else None,
                exit_edge=out_edge.getID() if out_edge else None,
                sink_edge=_walk(out_edge, upstream=False).getID() if out_edge else None,
                exits_by_movement=exits,
            )
        )
    return Intersection(node.getID(), cx, cy, node.getType(), tuple(legs))


def _neighbours(node) -> set[str]:
    ids = {e.getFromNode().getID() for e in node.getIncoming() if not e.isSpecial()}
    return ids | {e.getToNode().getID() for e in node.getOutgoing() if not e.isSpecial()}


def _walk(edge, upstream: bool, max_edges: int = 50):
    """Follow a chain of edges through pass-through nodes (at most two neighbours, e.g. an
    edge split) to its end: upstream to where demand should start, downstream to where it
    should end. The opposite direction of a two-way road is never taken."""
    for _ in range(max_edges):
        node = edge.getFromNode() if upstream else edge.getToNode()
        if len(_neighbours(node)) > 2:
            return edge
        here = _bearing(edge, node)
        pool = node.getIncoming() if upstream else node.getOutgoing()
        # Never take a way that points back along the edge we came by (a U-turn onto the
        # other carriageway, which at a fringe node would walk around the leg).
        ways = [
            e
            for e in pool
            if not e.isSpecial()
            and e is not edge
            and abs((_bearing(e, node) - here + math.pi) % (2 * math.pi) - math.pi)
            > math.radians(35)
        ]
        if len(ways) != 1:
            return edge
        edge = ways[0]
    return edge


@dataclass(frozen=True)
class LaneShape:
    lane_id: str
    shape_xy_m: tuple[tuple[float, float], ...]
    width_m: float
    internal: bool
    no_change: bool  # lane changes banned for every simulated class (solid lines)


def lane_shapes(net_path: Path) -> list[LaneShape]:
    """Every lane's centre line and width (for drawing)."""
    import xml.etree.ElementTree as ET

    banned = set()
    opener = gzip.open if str(net_path).endswith(".gz") else open
    with opener(net_path, "rb") as fh:
        events = [elem for _event, elem in ET.iterparse(fh) if elem.tag == "lane"]
    for elem in events:
        if elem.tag == "lane" and elem.get("changeLeft") and elem.get("changeRight"):
            left, right = elem.get("changeLeft", ""), elem.get("changeRight", "")
            if "passenger" not in left and "passenger" not in right and left != "all":
                banned.add(elem.get("id"))
    net = read_net(net_path)
    out = []
    for edge in net.getEdges(withInternal=True):
        for lane in edge.getLanes():
            out.append(
                LaneShape(
                    lane.getID(),
                    tuple(map(tuple, lane.getShape())),
                    lane.getWidth(),
                    edge.isSpecial(),
                    lane.getID() in banned,
                )
            )
    return out
