"""The one reader of SUMO networks: a `.net.xml[.gz]` into plain Python/numpy dataclasses.

Every part of the package that needs a network (intersections and legs, demand, the lane
graph of the LRA, drawings) reads it here, once per process and file. Nothing from sumolib
leaks out: a `LaneGraph` holds edges, lanes, connections (with their traffic-light link) and
junctions as frozen dataclasses with world coordinates in metres (the network's own frame).

sumolib 1.28 does not read the `changeLeft` / `changeRight` lane attributes, so they are parsed
here directly from the XML (absent attribute = every class may change).
"""

from __future__ import annotations

import gzip
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from sapi_sumo.config import ConfigError

# Classes that may change when a lane carries no changeLeft/changeRight attribute.
ALL_CLASSES: frozenset[str] | None = None


@dataclass(frozen=True, eq=False)
class Lane:
    """One lane of the network.

    shape_xy_m: (P, 2) float64 centre-line polyline in world metres, in driving direction.
    length_m: SUMO's lane length (lane positions run 0..length_m); it may differ from the
        shape's geometric length, positions map onto the shape proportionally.
    successors: ids of the lanes entered next: a connection's `via` internal lane when it has
        one, else its target lane (internal lanes list their own outgoing connections).
    left_id / right_id: neighbour lanes on the same edge (index + 1 / index - 1), or None.
    change_left / change_right: vClasses allowed to change to that neighbour; None = all.
    left_boundary_xy_m / right_boundary_xy_m: (P, 2) the lane's painted boundaries, vertex i
        paired with centre-line vertex i, for maps that draw them (Argoverse 2,
        scene/av2_lanes.py): the lane strip then follows them (scene/lanegraph.py). None for
        SUMO lanes, whose strip is the centre line offset by +- width / 2.
    """

    lane_id: str
    edge_id: str
    index: int
    is_internal: bool
    shape_xy_m: np.ndarray
    width_m: float
    length_m: float
    allowed: frozenset[str]
    successors: tuple[str, ...]
    left_id: str | None
    right_id: str | None
    change_left: frozenset[str] | None
    change_right: frozenset[str] | None
    left_boundary_xy_m: np.ndarray | None = None
    right_boundary_xy_m: np.ndarray | None = None

    def allows(self, vclass: str) -> bool:
        """Whether vehicles of `vclass` may drive on this lane."""
        return vclass in self.allowed

    def may_change(self, vclass: str, to_left: bool) -> bool:
        """Whether `vclass` may change from this lane to its left (or right) neighbour."""
        allowed = self.change_left if to_left else self.change_right
        return allowed is None or vclass in allowed


@dataclass(frozen=True)
class Connection:
    """A lane-to-lane link: from_lane -> (via_lane) -> to_lane, with SUMO's `dir` (s,l,r,t,L,R)."""

    from_lane: str
    to_lane: str
    via_lane: str | None
    direction: str
    tls_id: str | None = None  # the traffic light controlling it, if any
    link_index: int | None = None  # its index in that light's state string


@dataclass(frozen=True)
class Junction:
    """A (non-internal) junction (SUMO node); x_m/y_m its centre in world metres.

    incoming/outgoing: normal edge ids ending / starting here. Whether it is an intersection,
    and with which legs, is `sumo.intersections.find_intersections`' business.
    shape_xy_m: (P, 2) the junction's outline (SUMO's junction shape), world metres; may be
        empty.
    """

    junction_id: str
    type: str
    x_m: float
    y_m: float
    incoming: tuple[str, ...]
    outgoing: tuple[str, ...]
    shape_xy_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), compare=False)


@dataclass(frozen=True, eq=False)
class Edge:
    """One edge (a road in one direction, or a junction-internal piece).

    function: SUMO's edge function: "" for a normal edge, "internal", "connector", ...
    shape_xy_m: (P, 2) the edge's polyline in driving direction.
    incoming / outgoing: normal edges connected to it, each (edge id, SUMO dir) for outgoing,
        in the network file's order.
    """

    edge_id: str
    from_node: str
    to_node: str
    function: str
    lane_ids: tuple[str, ...]
    shape_xy_m: np.ndarray
    length_m: float
    incoming: tuple[str, ...]
    outgoing: tuple[tuple[str, str], ...]

    @property
    def is_special(self) -> bool:
        """Not a normal road edge (internal, connector, crossing, walking area)."""
        return self.function != ""


@dataclass(frozen=True, eq=False)
class LaneGraph:
    """Lanes, connections and junctions of one network, read once per process."""

    net_path: str
    lanes: dict[str, Lane]
    connections: tuple[Connection, ...]
    junctions: dict[str, Junction]
    # (from_lane, to_lane) -> dir, also (from_lane, via_lane) -> dir for connections with a via.
    directions: dict[tuple[str, str], str]
    edges: dict[str, Edge]

    def direction(self, from_lane: str, to_lane: str) -> str | None:
        """SUMO's connection direction between two lanes, or None if they are not connected."""
        return self.directions.get((from_lane, to_lane))

    def allows(self, edge_id: str, vclass: str) -> bool:
        """Whether any lane of the edge allows `vclass`."""
        return any(self.lanes[lane].allows(vclass) for lane in self.edges[edge_id].lane_ids)


def read_lane_graph(net_path: str | Path) -> LaneGraph:
    """Read `net_path` into a `LaneGraph` (cached per file path, size and modification time).

    Raises ConfigError (a ValueError) with a one-line message naming the file if it is missing
    or malformed.
    """
    path = Path(net_path).resolve()
    if not path.is_file():
        raise ConfigError(f"{path}: network file not found")
    stat = path.stat()
    return _read_cached(str(path), stat.st_mtime_ns, stat.st_size)


@lru_cache(maxsize=8)
def _read_cached(path: str, mtime_ns: int, size: int) -> LaneGraph:
    try:
        change = _read_change_permissions(path)
        net = _read_sumolib(path)
    except Exception as err:  # sumolib and expat raise many kinds; report one line
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise ConfigError(f"{path}: not a valid SUMO network ({reason})") from err
    graph = _convert(path, net, change)
    if not graph.lanes or not any(not e.is_special for e in graph.edges.values()):
        raise ConfigError(f"{path}: not a valid SUMO network (no lanes)")
    return graph


def _read_sumolib(path: str):  # -> sumolib.net.Net
    import sumolib

    return sumolib.net.readNet(path, withInternal=True)


def _parse_classes(value: str | None) -> frozenset[str] | None:
    if value is None or value.strip() == "all":
        return None
    return frozenset(value.split())


def _read_change_permissions(
    path: str,
) -> dict[str, tuple[frozenset[str] | None, frozenset[str] | None]]:
    """lane id -> (changeLeft classes, changeRight classes), None meaning all classes."""
    out: dict[str, tuple[frozenset[str] | None, frozenset[str] | None]] = {}
    opener = gzip.open if path.endswith(".gz") else open
    with opener(path, "rb") as fh:
        for _, elem in ET.iterparse(fh, events=("end",)):
            if elem.tag == "lane":
                left, right = elem.get("changeLeft"), elem.get("changeRight")
                if left is not None or right is not None:
                    out[elem.get("id", "")] = (_parse_classes(left), _parse_classes(right))
            elif elem.tag == "edge":
                elem.clear()
    return out


def _convert(path: str, net, change) -> LaneGraph:
    lanes: dict[str, Lane] = {}
    connections: list[Connection] = []
    directions: dict[tuple[str, str], str] = {}
    for edge in net.getEdges(withInternal=True):
        edge_lanes = edge.getLanes()
        for lane in edge_lanes:
            lane_id = lane.getID()
            successors: list[str] = []
            for con in lane.getOutgoing():
                to_id = con.getToLane().getID()
                via = con.getViaLaneID() or None
                direction = con.getDirection()
                tls = con.getTLSID() or None
                index = con.getTLLinkIndex() if tls else None
                link = None if index is None or index < 0 else int(index)
                connections.append(Connection(lane_id, to_id, via, direction, tls, link))
                directions[(lane_id, to_id)] = direction
                if via is not None:
                    directions[(lane_id, via)] = direction
                nxt = via if via is not None else to_id
                if nxt not in successors:
                    successors.append(nxt)
            index = lane.getIndex()
            left, right = change.get(lane_id, (ALL_CLASSES, ALL_CLASSES))
            lanes[lane_id] = Lane(
                lane_id=lane_id,
                edge_id=edge.getID(),
                index=index,
                is_internal=edge.getFunction() == "internal",
                shape_xy_m=np.asarray(lane.getShape(), dtype=np.float64)[:, :2],
                width_m=float(lane.getWidth()),
                length_m=float(lane.getLength()),
                allowed=frozenset(lane.getPermissions()),
                successors=tuple(successors),
                left_id=edge_lanes[index + 1].getID() if index + 1 < len(edge_lanes) else None,
                right_id=edge_lanes[index - 1].getID() if index > 0 else None,
                change_left=left,
                change_right=right,
            )
    junctions = {}
    for node in net.getNodes():
        x_m, y_m = node.getCoord()[:2]
        junctions[node.getID()] = Junction(
            junction_id=node.getID(),
            type=node.getType(),
            x_m=float(x_m),
            y_m=float(y_m),
            incoming=tuple(e.getID() for e in node.getIncoming() if not e.isSpecial()),
            outgoing=tuple(e.getID() for e in node.getOutgoing() if not e.isSpecial()),
            shape_xy_m=np.asarray(
                [point[:2] for point in node.getShape()], dtype=np.float64
            ).reshape(-1, 2),
        )
    edges = {}
    for edge in net.getEdges(withInternal=True):
        outgoing = [
            (to.getID(), con.getDirection())
            for to, cons in edge.getOutgoing().items()
            if not to.isSpecial()
            for con in cons
        ]
        edges[edge.getID()] = Edge(
            edge_id=edge.getID(),
            from_node=edge.getFromNode().getID(),
            to_node=edge.getToNode().getID(),
            function=edge.getFunction(),
            lane_ids=tuple(lane.getID() for lane in edge.getLanes()),
            shape_xy_m=np.asarray(edge.getShape(), dtype=np.float64)[:, :2],
            length_m=float(edge.getLength()),
            incoming=tuple(e.getID() for e in edge.getIncoming() if not e.isSpecial()),
            outgoing=tuple(outgoing),
        )
    return LaneGraph(path, lanes, tuple(connections), junctions, directions, edges)
