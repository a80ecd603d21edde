"""SUMO's vehicle pose -> ours, converted once, here.

SUMO reports a vehicle's position as the middle of its FRONT bumper and its angle in
navigational degrees (0 = north, clockwise). We use the vehicle CENTRE and a math heading
(radians, counter-clockwise from +x, in (-pi, pi]).
"""

from __future__ import annotations

import numpy as np


def nav_deg_to_heading_rad(angle_deg: np.ndarray | float) -> np.ndarray:
    """Navigational degrees (0 = north, clockwise) -> math heading in radians, (-pi, pi]."""
    heading = np.radians(90.0 - np.asarray(angle_deg, dtype=np.float64))
    # wrap to (-pi, pi]
    return np.pi - np.mod(np.pi - heading, 2.0 * np.pi)


def front_bumper_to_centre(
    x_m: np.ndarray | float,
    y_m: np.ndarray | float,
    heading_rad: np.ndarray | float,
    length_m: np.ndarray | float,
) -> tuple[np.ndarray, np.ndarray]:
    """Front-bumper middle -> vehicle centre: step back half a length along the heading."""
    half = 0.5 * np.asarray(length_m, dtype=np.float64)
    h = np.asarray(heading_rad, dtype=np.float64)
    return (
        np.asarray(x_m, dtype=np.float64) - half * np.cos(h),
        np.asarray(y_m, dtype=np.float64) - half * np.sin(h),
    )


def sumo_pose_to_centre(
    x_m: np.ndarray | float,
    y_m: np.ndarray | float,
    angle_deg: np.ndarray | float,
    length_m: np.ndarray | float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """SUMO (front-bumper x, y, navigational angle) -> (centre x, centre y, math heading)."""
    heading = nav_deg_to_heading_rad(angle_deg)
    cx, cy = front_bumper_to_centre(x_m, y_m, heading, length_m)
    return cx, cy, heading
