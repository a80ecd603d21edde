"""Tiny hand-made SUMO networks with known answers for the scene tests.

Each builder writes plain node/edge(/connection) XML into a folder and runs netconvert with
`--offset.disable-normalization` (coordinates stay as written) and `--no-turnarounds`.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

from sapi_sumo.sumo.binaries import binary

BAN = 'changeLeft="custom1" changeRight="custom1"'


def build_net(
    folder: Path, name: str, nodes_xml: str, edges_xml: str, connections_xml: str = ""
) -> Path:
    """Write the plain XML files into `folder` and netconvert them; return the .net.xml path."""
    folder.mkdir(parents=True, exist_ok=True)
    nod = folder / f"{name}.nod.xml"
    edg = folder / f"{name}.edg.xml"
    nod.write_text(f"<nodes>\n{nodes_xml}\n</nodes>\n")
    edg.write_text(f"<edges>\n{edges_xml}\n</edges>\n")
    net = folder / f"{name}.net.xml"
    cmd = [
        binary("netconvert"),
        f"--node-files={nod}",
        f"--edge-files={edg}",
        f"--output-file={net}",
        "--offset.disable-normalization",
        "--no-turnarounds",
        "--no-warnings",
    ]
    if connections_xml:
        con = folder / f"{name}.con.xml"
        con.write_text(f"<connections>\n{connections_xml}\n</connections>\n")
        cmd.append(f"--connection-files={con}")
    subprocess.run(cmd, check=True, capture_output=True)
    return net


def four_leg_net(folder: Path) -> Path:
    """Priority four-leg junction C at (0, 0); only the west approach is detailed.

    West approach: `W_in_up` (W -> Ws, x -250 .. -50, 3 lanes, changes allowed) then `W_in`
    (Ws -> C, x -50 .. 0, 3 lanes, changes banned with the never-simulated class custom1).
    Lane use on `W_in`: lane 2 (leftmost) turns left only to `N_out`, lane 1 goes straight
    only to `E_out` lane 1, lane 0 goes straight (`E_out` lane 0) and right (`S_out`).
    Exits `N_out`, `E_out`, `S_out` are 2 lanes, 250 m long. Other approaches have 1 lane.
    """
    nodes = "\n".join(
        [
            '<node id="C" x="0" y="0" type="priority"/>',
            '<node id="W" x="-250" y="0" type="priority"/>',
            '<node id="Ws" x="-50" y="0" type="priority"/>',
            '<node id="E" x="250" y="0" type="priority"/>',
            '<node id="N" x="0" y="250" type="priority"/>',
            '<node id="S" x="0" y="-250" type="priority"/>',
        ]
    )
    lanes_ban = "".join(f'<lane index="{i}" {BAN}/>' for i in range(3))
    edges = "\n".join(
        [
            '<edge id="W_in_up" from="W" to="Ws" numLanes="3" speed="13.9"/>',
            f'<edge id="W_in" from="Ws" to="C" numLanes="3" speed="13.9">{lanes_ban}</edge>',
            '<edge id="E_out" from="C" to="E" numLanes="2" speed="13.9"/>',
            '<edge id="N_out" from="C" to="N" numLanes="2" speed="13.9"/>',
            '<edge id="S_out" from="C" to="S" numLanes="2" speed="13.9"/>',
            '<edge id="E_in" from="E" to="C" numLanes="1" speed="13.9"/>',
            '<edge id="N_in" from="N" to="C" numLanes="1" speed="13.9"/>',
            '<edge id="S_in" from="S" to="C" numLanes="1" speed="13.9"/>',
        ]
    )
    connections = "\n".join(
        [
            '<connection from="W_in_up" to="W_in" fromLane="0" toLane="0"/>',
            '<connection from="W_in_up" to="W_in" fromLane="1" toLane="1"/>',
            '<connection from="W_in_up" to="W_in" fromLane="2" toLane="2"/>',
            '<connection from="W_in" to="N_out" fromLane="2" toLane="1"/>',
            '<connection from="W_in" to="E_out" fromLane="1" toLane="1"/>',
            '<connection from="W_in" to="E_out" fromLane="0" toLane="0"/>',
            '<connection from="W_in" to="S_out" fromLane="0" toLane="0"/>',
        ]
    )
    return build_net(folder, "four_leg", nodes, edges, connections)


def straight_net(folder: Path, length_m: float = 300.0) -> Path:
    """One straight 1-lane edge `A_B` from (0, 0) to (length_m, 0), heading east."""
    nodes = (
        '<node id="A" x="0" y="0" type="priority"/>\n'
        f'<node id="B" x="{length_m:g}" y="0" type="priority"/>'
    )
    edges = '<edge id="A_B" from="A" to="B" numLanes="1" speed="13.9"/>'
    return build_net(folder, "straight", nodes, edges)


def busy_four_leg_net(folder: Path) -> Path:
    """Signalised four-leg junction C at (0, 0) shaped like the shipped networks.

    Each leg X in W, E, N, S: `X_in_up` (250 m .. 50 m out, 3 lanes, changes allowed),
    `X_in` (last 50 m, 3 lanes, changes banned with custom1), `X_out` (2 lanes). netconvert
    picks the lane-to-lane connections.
    """
    legs = {"W": (-1, 0), "E": (1, 0), "N": (0, 1), "S": (0, -1)}
    nodes = ['<node id="C" x="0" y="0" type="traffic_light"/>']
    edges = []
    lanes_ban = "".join(f'<lane index="{i}" {BAN}/>' for i in range(3))
    for leg, (dx, dy) in legs.items():
        nodes.append(f'<node id="{leg}" x="{250 * dx}" y="{250 * dy}" type="priority"/>')
        nodes.append(f'<node id="{leg}s" x="{50 * dx}" y="{50 * dy}" type="priority"/>')
        edges += [
            f'<edge id="{leg}_in_up" from="{leg}" to="{leg}s" numLanes="3" speed="13.9"/>',
            f'<edge id="{leg}_in" from="{leg}s" to="C" numLanes="3" speed="13.9">'
            f"{lanes_ban}</edge>",
            f'<edge id="{leg}_out" from="C" to="{leg}" numLanes="2" speed="13.9"/>',
        ]
    return build_net(folder, "busy_four_leg", "\n".join(nodes), "\n".join(edges))


def split_carriageway_net(folder: Path) -> Path:
    """A signalised crossing of a two-lane road (west-east) with a divided road (north-south).

    The divided road's two one-way carriageways run 16 m apart (a median) from separate end
    nodes, N1/N2 and S1/S2, into the one junction C: eight neighbouring nodes, four legs.
    """
    nodes = "\n".join(
        [
            '<node id="C" x="0" y="0" type="traffic_light"/>',
            '<node id="W" x="-200" y="0" type="priority"/>',
            '<node id="E" x="200" y="0" type="priority"/>',
            '<node id="N1" x="-8" y="200" type="priority"/>',
            '<node id="N2" x="8" y="200" type="priority"/>',
            '<node id="S1" x="8" y="-200" type="priority"/>',
            '<node id="S2" x="-8" y="-200" type="priority"/>',
        ]
    )
    edges = "\n".join(
        [
            '<edge id="WC" from="W" to="C" numLanes="1" speed="13.9"/>',
            '<edge id="CW" from="C" to="W" numLanes="1" speed="13.9"/>',
            '<edge id="EC" from="E" to="C" numLanes="1" speed="13.9"/>',
            '<edge id="CE" from="C" to="E" numLanes="1" speed="13.9"/>',
            # southbound carriageway on the west side of the median, northbound on the east
            '<edge id="NC" from="N1" to="C" numLanes="2" speed="13.9" shape="-8,200 -8,12"/>',
            '<edge id="CN" from="C" to="N2" numLanes="2" speed="13.9" shape="8,12 8,200"/>',
            '<edge id="SC" from="S1" to="C" numLanes="2" speed="13.9" shape="8,-200 8,-12"/>',
            '<edge id="CS" from="C" to="S2" numLanes="2" speed="13.9" shape="-8,-12 -8,-200"/>',
        ]
    )
    return build_net(folder, "split", nodes, edges)
