"""The raster rules the docs state (docs/concepts.md, docs/right-of-way.md), on real rasters of
the shipped signalised network: how a shape becomes pixels, and which pixels channel 2 paints."""

import cv2
import numpy as np
import pytest

from sapi_sumo.scene.frames import world_to_pixel_affine
from sapi_sumo.scene.lanegraph import reachable_segments
from sapi_sumo.scene.raster import RasterConfig, Rasteriser, box_corners
from sapi_sumo.sumo.build import build_network
from sapi_sumo.sumo.netreader import read_lane_graph

CFG = RasterConfig()
WE_GREEN = "rrrrGGGgrrrrGGGg"  # netconvert's programme: W-E through green, W-E lefts yield
W_LEFT_AMBER = "rrrrrrrrrrrrrrry"  # link 15: W_in_2 -> :C_15_0 -> :C_19_0 -> N_out_1
# Documented worst cases (px from the true edge) where the fill disagrees with "a pixel is
# filled when its centre is inside": boxes at any angle; lane strips filled outside an
# oblique edge, and left empty inside (at the seam between two side-by-side lanes).
BOX_PX, STRIP_OUT_PX, STRIP_IN_PX = 0.4, 0.8, 1.1


@pytest.fixture(scope="module")
def graph():
    return read_lane_graph(build_network("four_leg_signalised"))


def pose_on(graph, lane, pos_m):
    """Centre (2,) and heading of a 4.6 m car whose front bumper is at `pos_m` on `lane`."""
    shape = graph.lanes[lane].shape_xy_m
    direction = (shape[-1] - shape[0]) / np.linalg.norm(shape[-1] - shape[0])
    return shape[0] + direction * (pos_m - 2.3), float(np.arctan2(direction[1], direction[0]))


def signed_distance_px(polygons_px, shape_hw):
    """Per pixel centre (H, W): signed distance in px to the union of polygons (> 0 inside)."""
    h, w = shape_hw
    out = np.full((h, w), -np.inf)
    for poly in polygons_px:
        contour = poly.astype(np.float32).reshape(-1, 1, 2)
        lo = np.floor(poly.min(axis=0)).astype(int) - 2
        hi = np.ceil(poly.max(axis=0)).astype(int) + 2
        for j in range(max(lo[1], 0), min(hi[1], h)):
            for i in range(max(lo[0], 0), min(hi[0], w)):
                d = cv2.pointPolygonTest(contour, (i + 0.5, j + 0.5), True)
                out[j, i] = max(out[j, i], d)
    return out


def fill_errors_px(filled, dist, columns=slice(None)):
    """Where the fill disagrees with the centre rule: how far (px) outside the true shape a
    filled pixel's centre lies at most, how far inside an empty one's, and the share of
    near-edge pixels (within 1.5 px) that disagree; `columns` picks the columns looked at."""
    filled, dist = filled[:, columns], dist[:, columns]
    extra, missed = filled & (dist <= 0), ~filled & (dist > 0)
    outside = float(-dist[extra].min()) if extra.any() else 0.0
    inside = float(dist[missed].max()) if missed.any() else 0.0
    near = np.abs(dist) < 1.5
    return outside, inside, float((extra | missed).sum() / max(near.sum(), 1))


def test_boxes_follow_the_centre_rule_exactly_when_axis_parallel_and_within_bound_else(graph):
    centre, heading = pose_on(graph, "W_in_up_1", 100.0)
    raster = Rasteriser(graph, CFG)
    affine = world_to_pixel_affine(centre[None], np.array([heading]), CFG)[0]
    shares = []
    for turn_deg in (0.0, 90.0, 7.0, 20.0, 33.0, 45.0, 61.0):
        other = centre + np.array([np.cos(heading), np.sin(heading)]) * 25.0 + [0.37, 0.81]
        other_heading = heading + np.radians(turn_deg)
        x, y = np.array([centre[0], other[0]]), np.array([centre[1], other[1]])
        frame = raster.render(
            np.array([0]), x, y, np.array([heading, other_heading]), np.array([0.0, 8.0]),
            np.array([4.6, 12.0]), np.array([1.8, 2.5]), ["W_in_up_1", "W_in_up_1"],
            np.array([100.0, 125.0]), ["passenger", "bus"],
        )[0]  # fmt: skip
        corners = box_corners(
            other[:1], other[1:], np.array([other_heading]), np.array([12.0]), np.array([2.5])
        )[0]
        box_px = corners @ affine[:, :2].T + affine[:, 2]
        dist = signed_distance_px([box_px], frame.shape[1:])
        outside, inside, share = fill_errors_px(frame[1] > 0, dist)
        if turn_deg in (0.0, 90.0):  # exact but for the vertices' fixed-point rounding
            assert max(outside, inside) <= 1 / 16, (turn_deg, outside, inside)
        else:
            assert max(outside, inside) <= BOX_PX, (turn_deg, outside, inside)
            shares.append(share)
    assert max(shares) < 0.15  # a few per cent of the pixels along an oblique edge


def strip_frame(graph, lane, pos_m, turn_deg):
    """Channel 0 of a lone car on `lane` with the frame turned by `turn_deg` (so the lane
    edges are oblique), and the signed distance of every pixel centre to its true strips."""
    exact = Rasteriser(graph, RasterConfig(anti_alias=True))  # no inset: the true strips
    centre, heading = pose_on(graph, lane, pos_m)
    h = heading + np.radians(turn_deg)
    frame = Rasteriser(graph, CFG).render(
        np.array([0]), centre[:1], centre[1:], np.array([h]), np.zeros(1), np.array([4.6]),
        np.array([1.8]), [lane], np.array([pos_m]), ["passenger"],
    )[0]  # fmt: skip
    verts, bounds = exact.lra_polygons(lane, pos_m, "passenger", 4.6)
    affine = world_to_pixel_affine(centre[None], np.array([h]), CFG)[0]
    px = verts @ affine[:, :2].T + affine[:, 2]
    return frame[0] > 0, signed_distance_px([px[a:b] for a, b in bounds], frame.shape[1:])


@pytest.mark.parametrize(
    "lane, pos_m, turn_deg",
    [("W_in_up_1", 150.0, 0.0), ("W_in_up_1", 150.0, 12.0), ("W_in_up_1", 150.0, 30.0),
     ("N_in_up_2", 100.0, 37.5), ("S_in_up_1", 160.0, 52.5)],
)  # fmt: skip
def test_lane_strips_stay_within_the_documented_bounds(graph, lane, pos_m, turn_deg):
    filled, dist = strip_frame(graph, lane, pos_m, turn_deg)
    outside, inside, _ = fill_errors_px(filled, dist, slice(1, CFG.width_px - 1))
    assert outside <= STRIP_OUT_PX and inside <= STRIP_IN_PX, (outside, inside)


def test_as_implemented_seams_and_border_columns(graph):
    """Two properties of cv2.fillPoly on the inset strips that docs/concepts.md states; a
    change of either changes every dataset's bytes (a reason is needed, and new hashes)."""
    # Side-by-side lanes are each inset by half a pixel: at an oblique angle a dotted line
    # of empty pixels can stay between them, up to about a pixel inside the LRA.
    filled, dist = strip_frame(graph, "N_in_up_2", 100.0, 37.5)
    assert (~filled & (dist > STRIP_OUT_PX)).sum() >= 5
    # The part of a strip beyond the left or right edge is clamped into the border column:
    # columns 0 and W-1 can hold LRA pixels far from any lane; no other column does.
    filled, dist = strip_frame(graph, "W_in_up_1", 150.0, 30.0)
    far = filled & (dist < -STRIP_OUT_PX)
    assert far[:, [0, -1]].sum() >= 5 and not far[:, 1:-1].any()


def painted_lanes(raster, lane, pos_m, states):
    """The lanes whose whole strip channel 2 paints (a full lane is drawn as its strip)."""
    _, (verts, bounds, _) = raster.lra.polygons(lane, pos_m, "passenger", 4.6, {"C": states})
    pieces = [verts[a:b] for a, b in bounds]
    return {
        lane_id
        for lane_id, strip in raster.lane_strips.items()
        if any(p.shape == strip.shape and np.array_equal(p, strip) for p in pieces)
    }


def test_channel_2_paints_a_connections_first_internal_lane_only(graph):
    raster = Rasteriser(graph, RasterConfig(lra="signal_channel"))
    static = {lane for lane, _, _ in reachable_segments(graph, "W_in_2", 20.0, "passenger")}
    assert {":C_15_0", ":C_19_0", "N_out_1"} <= static  # the whole left turn is in channel 0
    painted = painted_lanes(raster, "W_in_2", 20.0, WE_GREEN)
    assert ":C_15_0" in painted  # up to the mid-junction waiting point
    assert ":C_19_0" not in painted  # after it: 0 in channel 2


def test_a_vehicle_inside_the_junction_gets_no_channel_2(graph):
    raster = Rasteriser(graph, RasterConfig(lra="signal_channel"))
    assert painted_lanes(raster, "W_in_2", 20.0, W_LEFT_AMBER) == {":C_15_0"}
    # the same car past the stop line, on that connection's own internal lane, still amber
    _, (_, bounds, _) = raster.lra.polygons(":C_15_0", 4.0, "passenger", 4.6, {"C": W_LEFT_AMBER})
    assert bounds == ()
