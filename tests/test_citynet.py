"""City networks: OSM import of a hand-made .osm, crops around junctions (also from .gz),
junction selection and its one-line error, plausible route demand (turning shares, no U-turn
unless needed, a demand peak), and the `networks --family / --net` command."""

from __future__ import annotations

import gzip
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from sapi_sumo.cli import main as cli
from sapi_sumo.config import ConfigError, replace
from sapi_sumo.sumo.binaries import binary
from sapi_sumo.sumo.citynet import (
    SelectRule,
    crop_id,
    crop_junction_ids,
    crop_network,
    import_osm,
    select_junctions,
)
from sapi_sumo.sumo.demand import generic_flows, write_routes
from sapi_sumo.sumo.intersections import find_intersections
from sapi_sumo.sumo.netreader import read_lane_graph
from sapi_sumo.sumo.scenario import generic_scenario

# A signalised crossing of two streets and a T further east, drawn by hand (lat/lon).
OSM = """<?xml version="1.0" encoding="UTF-8"?>
<osm version="0.6" generator="hand">
  <bounds minlat="52.5180" minlon="13.4030" maxlat="52.5220" maxlon="13.4110"/>
  <node id="1" lat="52.5200" lon="13.4055"><tag k="highway" v="traffic_signals"/></node>
  <node id="2" lat="52.5200" lon="13.4035"/>
  <node id="3" lat="52.5200" lon="13.4085"/>
  <node id="4" lat="52.5185" lon="13.4055"/>
  <node id="5" lat="52.5215" lon="13.4055"/>
  <node id="6" lat="52.5200" lon="13.4105"/>
  <node id="7" lat="52.5215" lon="13.4085"/>
  <way id="10"><nd ref="2"/><nd ref="1"/><nd ref="3"/><nd ref="6"/>
    <tag k="highway" v="secondary"/><tag k="name" v="East-West Street"/><tag k="lanes" v="2"/></way>
  <way id="11"><nd ref="4"/><nd ref="1"/><nd ref="5"/>
    <tag k="highway" v="residential"/><tag k="name" v="North-South Street"/><tag k="maxspeed" v="30"/></way>
  <way id="12"><nd ref="3"/><nd ref="7"/><tag k="highway" v="residential"/></way>
  <way id="13"><nd ref="5"/><nd ref="7"/><tag k="highway" v="footway"/></way>
</osm>
"""


@pytest.fixture(scope="module")
def grid(tmp_path_factory) -> Path:
    """A 4 x 4 grid, 150 m apart, two lanes, fringe roads attached: 16 four-leg junctions."""
    path = tmp_path_factory.mktemp("city") / "grid.net.xml"
    subprocess.run(
        [
            binary("netgenerate"),
            "--grid",
            "--grid.number",
            "4",
            "--grid.length",
            "150",
            "--default.lanenumber",
            "2",
            "--grid.attach-length",
            "100",
            "--tls.guess",
            "-o",
            str(path),
        ],
        check=True,
        capture_output=True,
    )
    return path


def test_osm_import_finds_the_signalised_crossing(tmp_path):
    osm = tmp_path / "hand.osm"
    osm.write_text(OSM)
    net = import_osm(osm, tmp_path / "hand.net.xml")
    again = import_osm(osm, tmp_path / "again.net.xml")
    assert net.read_bytes() == again.read_bytes() and b"generated on" not in net.read_bytes()
    graph = read_lane_graph(net)
    found = {j.n_legs: j for j in find_intersections(graph, 3, "passenger")}
    assert set(found) == {3, 4}  # the crossing and the T; the footway is no car's leg
    assert found[4].sumo_type == "traffic_light"
    assert not any("footway" in e.edge_id for e in graph.edges.values())
    with pytest.raises(ConfigError, match="OpenStreetMap file not found"):
        import_osm(tmp_path / "missing.osm", tmp_path / "x.net.xml")


def test_crop_keeps_the_junction_its_ids_and_coordinates(grid, tmp_path):
    graph = read_lane_graph(grid)
    centre = next(j for j in find_intersections(graph) if j.junction_id == "B1")
    gz = tmp_path / "grid.net.xml.gz"  # a gzipped city network crops just the same
    with open(grid, "rb") as src, gzip.open(gz, "wb") as dst:
        shutil.copyfileobj(src, dst)
    out = crop_network(gz, centre, 120.0, tmp_path / "crop.net.xml")
    crop = read_lane_graph(out)
    assert crop.junctions["B1"].x_m == pytest.approx(centre.x_m)
    assert crop.junctions["B1"].y_m == pytest.approx(centre.y_m)
    kept = {j.junction_id for j in find_intersections(crop)}
    assert "B1" in kept and len(crop.junctions) < len(graph.junctions)
    assert set(crop.junctions) <= crop_junction_ids(graph, centre.x_m, centre.y_m, 120.0)
    far = [j for j in graph.junctions.values() if abs(j.x_m - centre.x_m) > 300]
    assert far and not any(j.junction_id in crop.junctions for j in far)
    assert crop_network(gz, centre, 120.0, tmp_path / "b.net.xml").read_bytes() == out.read_bytes()


def test_selection_rule_ids_and_the_one_line_error(grid, tmp_path):
    graph = read_lane_graph(grid)
    picked = select_junctions(graph, SelectRule(radius_m=150.0, max_count=3))
    assert len(picked) == 3
    for a in picked:  # crops do not overlap: centres two radii apart
        assert all(
            ((a.x_m - b.x_m) ** 2 + (a.y_m - b.y_m) ** 2) ** 0.5 >= 300
            for b in picked
            if b is not a
        )
    assert picked == select_junctions(graph, SelectRule(radius_m=150.0, max_count=3))
    assert [j.junction_id for j in select_junctions(graph, SelectRule(("C2", "A0")))] == [
        "C2",
        "A0",
    ]
    with pytest.raises(ConfigError, match="junction 'nope' not found"):
        select_junctions(graph, SelectRule(("nope",)))
    with pytest.raises(
        ConfigError, match=r"grid\.net\.xml: no unsignalised junction with 3 or more"
    ):
        select_junctions(graph, SelectRule(control="unsignalised"))  # every one has a light
    assert crop_id("berlin", "cluster_1#2:3") == "berlin-cluster_1_2_3"


def _edges_dir(graph, route):
    return [
        next(d for to, d in graph.edges[a].outgoing if to == b)
        for a, b in zip(route[:-1], route[1:], strict=True)
    ]


def test_route_demand_follows_turning_shares_without_u_turns(grid, tmp_path):
    graph = read_lane_graph(grid)
    scenario = replace(generic_scenario(grid), turns={"left": 0.0, "straight": 1.0, "right": 0.0})
    flows = generic_flows(scenario, grid, 1.0, seed=1)
    assert flows and all(f.route for f in flows)
    for f in flows:  # straight ahead only: every route crosses the grid in a line
        assert set(_edges_dir(graph, f.route)) == {"s"}
    per_source = {}
    for f in flows:
        per_source[f.from_edge] = per_source.get(f.from_edge, 0.0) + f.vehicles_per_hour
    assert all(v == pytest.approx(scenario.source_vehicles_per_hour) for v in per_source.values())
    mixed = generic_flows(
        replace(scenario, turns={"left": 0.3, "straight": 0.4, "right": 0.3}), grid, 1.0, 1
    )
    dirs = [d for f in mixed for d in _edges_dir(graph, f.route)]
    assert {"l", "r", "s"} <= set(dirs) and "t" not in dirs  # no U-turn: never the only way


def test_a_demand_peak_varies_the_rate_and_sorts_the_route_file(grid, tmp_path):
    scenario = replace(
        generic_scenario(grid),
        warmup_s=60.0,
        duration_s=120.0,
        peak={"gain": 1.0, "at": 0.5, "width_s": 20.0},
    )
    flows = generic_flows(scenario, grid, 1.0, seed=1)
    route = flows[0].route
    rates = [f.vehicles_per_hour for f in flows if f.route == route]
    assert len(rates) == 12 and max(rates) > 1.8 * min(rates)  # 15 s blocks, peak at 120 s
    peak_block = max((f for f in flows if f.route == route), key=lambda f: f.vehicles_per_hour)
    assert peak_block.begin_s <= 120.0 <= peak_block.end_s
    write_routes(tmp_path / "r.rou.xml", scenario, flows, 180.0)
    begins = [
        float(b)
        for b in re.findall(r'<flow [^>]*begin="([0-9.]+)"', (tmp_path / "r.rou.xml").read_text())
    ]
    assert begins == sorted(begins)  # SUMO reads route files incrementally


def test_networks_command_writes_members_and_crops(grid, tmp_path, capsys):
    out = tmp_path / "fam"
    assert cli(["networks", "--family", "urban", "--count", "2", "--out", str(out), "--png"]) == 0
    for name in ("urban-0000", "urban-0001"):
        for suffix in (".nod.xml", ".edg.xml", ".con.xml", ".net.xml", ".png"):
            assert (out / name / f"{name}{suffix}").is_file()
        assert (out / name / "member.json").is_file()
    (out / "notes.txt").write_text("mine\n")  # a file of the user's in our folder stays
    assert cli(["networks", "--family", "urban", "--count", "3", "--out", str(out)]) == 0
    assert (out / "notes.txt").read_text() == "mine\n" and (out / "urban-0002").is_dir()
    theirs = tmp_path / "theirs"
    theirs.mkdir()
    (theirs / "notes.txt").write_text("mine\n")  # a folder sapi-sumo did not write: refused
    assert cli(["networks", "--family", "urban", "--out", str(theirs)]) == 2
    assert "not written by sapi-sumo" in capsys.readouterr().err
    assert [p.name for p in theirs.iterdir()] == ["notes.txt"]
    crops = tmp_path / "crops"
    argv = ["networks", "--net", str(grid), "--junction", "B1", "--radius-m", "120"]
    assert cli(argv + ["--out", str(crops), "--png"]) == 0
    assert (crops / "grid-B1" / "grid-B1.net.xml").is_file() and (
        crops / "grid-B1" / "grid-B1.png"
    ).is_file()


def test_a_net_without_a_selectable_junction_is_one_line(tmp_path, capsys):
    (tmp_path / "n.nod.xml").write_text(
        '<nodes><node id="a" x="0" y="0"/><node id="b" x="200" y="0"/><node id="c" x="400" y="0"/></nodes>'
    )
    (tmp_path / "n.edg.xml").write_text(
        '<edges><edge id="ab" from="a" to="b"/><edge id="bc" from="b" to="c"/></edges>'
    )
    net = tmp_path / "road.net.xml"
    subprocess.run(
        [
            binary("netconvert"),
            "-n",
            str(tmp_path / "n.nod.xml"),
            "-e",
            str(tmp_path / "n.edg.xml"),
            "-o",
            str(net),
        ],
        check=True,
        capture_output=True,
    )
    assert cli(["networks", "--net", str(net), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "road.net.xml: no junction with 3 or more legs to select" in err[0]
    assert not (tmp_path / "o").exists()
    assert (
        cli(
            [
                "dataset",
                "--profile",
                "tiny",
                "--net",
                str(net),
                "--junction",
                "b",
                "--data",
                str(tmp_path / "d"),
            ]
        )
        == 2
    )
    assert "junction 'b' has 2 leg(s), not an intersection" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


def test_a_dataset_from_an_osm_file_cropped_around_its_junctions(tmp_path):
    from sapi_sumo.data.builder import build_dataset
    from sapi_sumo.data.config import DatasetConfig

    osm = tmp_path / "hand.osm"
    osm.write_text(OSM)
    config = DatasetConfig(
        net=str(osm),
        crop_radius_m=150.0,
        select_control="signalised",
        densities=("medium",),
        runs_per_density=1,
        split_fractions=(0.0, 0.0, 1.0),
        warmup_s=30.0,
        duration_s=16.0,
    )
    manifest = build_dataset(config, tmp_path / "d", workers=1, profile="tests")
    (name,) = manifest["intersections"]["crops"]
    assert name.startswith("hand-") and manifest["counts"]["total"] > 0
    assert (tmp_path / "d" / "networks" / "hand" / "hand.net.xml").is_file()  # the import
    assert (tmp_path / "d" / "networks" / name / f"{name}.net.xml").is_file()
    assert "u_turn" not in manifest["counts"]["movement"]
