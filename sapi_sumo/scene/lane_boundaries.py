"""Lane strips of maps that draw their lanes' boundaries (Argoverse 2): the polygon of a piece
of a lane between two lane positions, following its painted left and right boundary.

    polygon = boundary_polygon(lane, s_start_m, s_end_m, inset_m)   # (P, 2) world metres

`lanegraph.segment_polygon` hands every lane with `Lane.left_boundary_xy_m` here, so the
rasteriser draws AV2 lanes by their boundaries; SUMO lanes (no boundaries) never come here and
keep their bytes. The boundaries are vertex-paired with the centre line (scene/av2_lanes.py):
the strip between two positions takes the boundary vertices in between and, at each end,
the points where the line square to the centre meets each boundary. For boundaries that are
the mitred offsets of the centre line (our own export) this is exactly SUMO's strip, except
at bends sharper than 120 degrees, where SUMO clips the mitre.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from sapi_sumo.sumo.netreader import Lane


@dataclass(frozen=True)
class BoundaryGeometry:
    """A lane with painted boundaries: centre vertices (P, 2) paired with left / right
    boundary vertices, distance along the centre cum_m (P,), and per vertex the half width
    perpendicular to the centre (left_half_m, right_half_m: the boundary's offset projected
    on the normal of an adjacent centre piece), which the inset shrinks."""

    centre: np.ndarray
    left: np.ndarray
    right: np.ndarray
    cum_m: np.ndarray
    left_half_m: np.ndarray
    right_half_m: np.ndarray
    shape_per_lane_m: float


@cache
def boundary_geometry(lane: Lane) -> BoundaryGeometry | None:
    """Geometry of a lane with boundaries (cached per lane object); None without length."""
    centre = np.asarray(lane.shape_xy_m, dtype=np.float64)
    left = np.asarray(lane.left_boundary_xy_m, dtype=np.float64)
    right = np.asarray(lane.right_boundary_xy_m, dtype=np.float64)
    if len(centre) < 2 or left.shape != centre.shape or right.shape != centre.shape:
        return None
    piece = np.diff(centre, axis=0)
    length = np.linalg.norm(piece, axis=1)
    if not (length > 1e-9).all():
        return None
    normal = np.stack([-piece[:, 1], piece[:, 0]], axis=1) / length[:, None]
    at_vertex = np.vstack([normal, normal[-1:]])  # vertex i: the normal of piece i
    left_half = np.maximum(np.einsum("ij,ij->i", left - centre, at_vertex), 1e-3)
    right_half = np.maximum(np.einsum("ij,ij->i", centre - right, at_vertex), 1e-3)
    cum = np.concatenate([[0.0], np.cumsum(length)])
    ratio = cum[-1] / lane.length_m if lane.length_m > 0 else 0.0
    return BoundaryGeometry(centre, left, right, cum, left_half, right_half, ratio)


def boundary_polygon(
    lane: Lane, s_start_m: float, s_end_m: float, inset_m: float = 0.0
) -> np.ndarray:
    """`segment_polygon` of a lane with painted boundaries: the piece between two lane
    positions of the strip between its left and right boundary (vertex-paired with the
    centre line, interpolated along each centre piece), left side forward then right side
    back. inset_m shortens both ends along the centre and moves each boundary that far
    towards the centre (never closer than 1 mm). For boundaries that are the mitred offsets
    of the centre line this is exactly the SUMO strip of the same centre and width."""
    geom = boundary_geometry(lane)
    if geom is None or s_end_m <= s_start_m:
        return np.zeros((0, 2))
    cum = geom.cum_m
    t0 = max(s_start_m * geom.shape_per_lane_m, 0.0) + inset_m
    t1 = min(s_end_m * geom.shape_per_lane_m, float(cum[-1])) - inset_m
    if t1 - t0 <= 1e-9:
        return np.zeros((0, 2))
    last = len(cum) - 2
    i0 = min(int(np.searchsorted(cum, t0, side="right")) - 1, last)
    i1 = max(min(int(np.searchsorted(cum, t1, side="left")) - 1, last), 0)
    inner = np.arange(i0 + 1, i1 + 1)  # centre vertices strictly inside the piece
    ends = [_cut(geom, i0, t0), _cut(geom, i1, t1)]  # (centre, left, right) at t0, t1
    centre = np.vstack([ends[0][0], geom.centre[inner], ends[1][0]])
    sides = []
    for k, (boundary, half) in enumerate(
        ((geom.left, geom.left_half_m), (geom.right, geom.right_half_m))
    ):
        points = np.vstack([ends[0][k + 1], boundary[inner], ends[1][k + 1]])
        offset = points - centre
        h = np.concatenate([[ends[0][k + 3]], half[inner], [ends[1][k + 3]]])
        sides.append(centre + offset * (np.maximum(h - inset_m, 1e-3) / h)[:, None])
    return np.vstack([sides[0], sides[1][::-1]])


def _cut(geom: BoundaryGeometry, piece: int, t_m: float) -> tuple:
    """(centre point, left point, right point, left half width, right half width) where the
    line across the centre at distance t_m (on centre piece `piece`) meets each boundary's
    piece; a boundary piece that runs across it falls back to the same fraction."""
    c0, c1 = geom.centre[piece], geom.centre[piece + 1]
    frac = (t_m - geom.cum_m[piece]) / (geom.cum_m[piece + 1] - geom.cum_m[piece])
    centre = c0 + (c1 - c0) * frac
    d = (c1 - c0) / np.linalg.norm(c1 - c0)
    normal = np.array([-d[1], d[0]])
    out: list = [centre]
    halves = []
    for boundary in (geom.left, geom.right):
        b0, b1 = boundary[piece], boundary[piece + 1]
        run = float(np.dot(b1 - b0, d))
        u = float(np.dot(centre - b0, d)) / run if abs(run) > 1e-9 else frac
        point = b0 + (b1 - b0) * (u if 0.0 <= u <= 1.0 else frac)
        out.append(point)
        halves.append(max(abs(float(np.dot(point - centre, normal))), 1e-3))
    return (*out, *halves)


__all__ = ["BoundaryGeometry", "boundary_geometry", "boundary_polygon"]
