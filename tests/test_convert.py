"""SUMO pose -> centre and math heading, on exact numbers."""

import math

import numpy as np
import pytest

from sapi_sumo.sumo.convert import (
    front_bumper_to_centre,
    nav_deg_to_heading_rad,
    sumo_pose_to_centre,
)


@pytest.mark.parametrize(
    "angle_deg, heading_rad",
    [
        pytest.param(0.0, math.pi / 2, id="north"),
        pytest.param(90.0, 0.0, id="east"),
        pytest.param(180.0, -math.pi / 2, id="south"),
        pytest.param(270.0, math.pi, id="west"),
        pytest.param(45.0, math.pi / 4, id="north-east"),
        pytest.param(-90.0, math.pi, id="negative-west"),
        pytest.param(360.0 + 135.0, -math.pi / 4, id="wrapped-south-east"),
    ],
)
def test_nav_deg_to_heading(angle_deg, heading_rad):
    assert nav_deg_to_heading_rad(angle_deg) == pytest.approx(heading_rad, abs=1e-12)


def test_heading_range_is_half_open():
    h = nav_deg_to_heading_rad(np.linspace(-720, 720, 1441))
    assert np.all(h > -math.pi) and np.all(h <= math.pi)


@pytest.mark.parametrize(
    "front, heading, length, centre",
    [
        pytest.param((10.0, 0.0), 0.0, 4.0, (8.0, 0.0), id="east"),
        pytest.param((0.0, 10.0), math.pi / 2, 5.0, (0.0, 7.5), id="north"),
        pytest.param((3.0, 4.0), math.pi, 2.0, (4.0, 4.0), id="west"),
        pytest.param((0.0, 0.0), math.pi / 4, 2 * math.sqrt(2), (-1.0, -1.0), id="diagonal"),
    ],
)
def test_front_bumper_to_centre(front, heading, length, centre):
    cx, cy = front_bumper_to_centre(front[0], front[1], heading, length)
    assert (float(cx), float(cy)) == pytest.approx(centre, abs=1e-12)


def test_sumo_pose_to_centre_combines_both():
    # A 4.6 m car whose front bumper is at (20, 5), heading navigational 270 (west).
    cx, cy, h = sumo_pose_to_centre(
        np.array([20.0]), np.array([5.0]), np.array([270.0]), np.array([4.6])
    )
    assert (
        cx[0] == pytest.approx(22.3)
        and cy[0] == pytest.approx(5.0)
        and h[0] == pytest.approx(math.pi)
    )
