"""Any SUMO network works: a netgenerate grid (not shipped) gets intersections, demand, tracks
and a dataset, through the same code as the shipped networks."""

import subprocess

import pyarrow.parquet as pq
import pytest

from sapi_sumo.cli import main as cli
from sapi_sumo.config import replace
from sapi_sumo.data.builder import build_dataset
from sapi_sumo.data.config import DatasetConfig
from sapi_sumo.sumo.binaries import binary
from sapi_sumo.sumo.intersections import find_intersections
from sapi_sumo.sumo.netreader import read_lane_graph


@pytest.fixture(scope="module")
def grid_net(tmp_path_factory):
    path = tmp_path_factory.mktemp("grid") / "grid.net.xml"
    subprocess.run(
        [
            binary("netgenerate"),
            "--grid",
            "--grid.number",
            "3",
            "--grid.length",
            "150",
            "--default.lanenumber",
            "2",
            "--grid.attach-length",
            "100",
            "--no-turnarounds",
            "-o",
            str(path),
        ],
        check=True,
        capture_output=True,
    )
    return path


def test_intersections_are_found(grid_net):
    found = find_intersections(read_lane_graph(grid_net))
    assert len(found) == 9  # every grid node has 4 legs with the attached fringe edges
    assert all(len(i.legs) == 4 for i in found)


def test_simulate_any_network(grid_net, tmp_path):
    out = tmp_path / "tracks"
    assert (
        cli(
            [
                "simulate",
                "--net",
                str(grid_net),
                "--density",
                "medium",
                "--runs",
                "1",
                "--duration-s",
                "30",
                "--out",
                str(out),
                "--workers",
                "1",
            ]
        )
        == 0
    )
    (run,) = [p for p in out.iterdir() if not p.name.startswith(".")]
    table = pq.read_table(run / "tracks.parquet")
    assert table.num_rows > 100


def test_dataset_from_any_network(grid_net, tmp_path):
    config = replace(
        DatasetConfig(),
        net=str(grid_net),
        densities=("medium",),
        runs_per_density=3,
        warmup_s=60.0,
        duration_s=20.0,
    )
    manifest = build_dataset(config, tmp_path / "d", workers=1, profile="tests")
    assert manifest["counts"]["total"] > 0
    assert set(manifest["counts"]["junction_kind"]) == {"four_leg"}
    assert (
        manifest["counts"]["movement"].get("left", 0)
        + manifest["counts"]["movement"].get("right", 0)
        > 0
    )
