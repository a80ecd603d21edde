"""Procedural intersection families: a TOML file of ranges and choices; a seed picks a member.

    family = load_family("urban")                      # scenarios/families/urban.toml (family_file.py)
    member = sample_member(family, seed=17)            # deterministic per (family, seed)
    member.legs[0].angle_deg, member.control.kind      # what sumo/family_net.py builds

Legs and roads: a leg is one arm of the junction (`angle_deg` its outward bearing, math
degrees counter-clockwise from +x, at the junction). Legs on one road (the two arms of a
straight crossing) share speed, lane width and median; the `major` road has priority where the
control is `priority`. Four legs are two straight roads crossing at 90 deg + skew; three legs
are a T (its through road straight, or bent by `offset_t_bend_deg`: an offset T) with a stem
skewed off the perpendicular; five legs sit 72 deg apart with `five_jitter_deg` each.
"""

from __future__ import annotations

import math
import random
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from sapi_sumo.config import to_dict
from sapi_sumo.sumo.behaviour import Behaviour
from sapi_sumo.sumo.family_file import (
    CONTROL_KINDS,
    LEFT_MODES,
    SUMO_NODE_TYPE,
    Family,
    family_names,
    load_family,
)
from sapi_sumo.sumo.scenario import Scenario, load_scenario

# --------------------------------------------------------------------------------------------
# Members


@dataclass(frozen=True)
class LegSpec:
    """One arm of a member. Lane counts exclude pockets and the bus lane; lengths in metres
    from the junction centre; `angle_deg` is the outward bearing (math degrees) at the centre."""

    index: int
    angle_deg: float
    road: int
    major: bool
    length_m: float
    lanes_in: int
    lanes_out: int
    left_pocket_m: float  # 0: no exclusive left pocket
    right_pocket_m: float  # 0: no exclusive right pocket
    bus_lane: bool  # the rightmost approach lane allows buses only
    lane_width_m: float
    speed_mps: float
    median_m: float  # 0: undivided; else the carriageways are this far apart
    solid_m: float  # solid-line zone before the stop line (no lane changes)
    curve_deg: float  # the far part of the approach bends by this much (0: straight)
    curve_start_m: float
    vehicles_per_hour: float  # demand entering on this leg at density factor 1 (all lanes)
    turns: Mapping[str, float]  # left / straight / right shares of that demand


@dataclass(frozen=True)
class ControlSpec:
    kind: str  # one of CONTROL_KINDS
    left: str  # one of LEFT_MODES ("" when unsignalised)
    cycle_s: int
    green_weights: tuple[float, ...]  # fixed-time splits: green phase k gets its share
    yellow_s: int
    allred_s: int
    left_green_s: int

    @property
    def sumo_type(self) -> str:
        return SUMO_NODE_TYPE[self.kind]


@dataclass(frozen=True)
class Member:
    """One intersection of a family; `params()` is what run.json and the manifest record."""

    family: str
    seed: int
    member_id: str
    layout: str  # t | offset_t | cross | five
    legs: tuple[LegSpec, ...]
    control: ControlSpec
    peak: Mapping[str, float]  # {} or gain, at (share of the recorded time), width_s
    vehicles: str  # scenario whose vehicle mix and timing the member's runs use
    # {} or {"legs": {leg index: occupancy}, "mean_stay_s": ...}: kerb parking (parking.py)
    parking: Mapping[str, Any] = field(default_factory=dict)


def member_id(family: str, seed: int) -> str:
    return f"{family}-{seed:04d}"


def sample_member(family: Family, seed: int) -> Member:
    """The member of `family` for `seed` (the same pair gives the same member everywhere)."""
    rng = random.Random(f"{family.name}/{seed}")

    def geo(key: str) -> Any:
        return family.dist("geometry", key).sample(rng)

    def has(table: str, key: str) -> bool:
        return rng.random() < float(family.dist(table, key).sample(rng))

    n_legs = int(geo("legs"))
    angles, roads, layout = _angles(n_legs, geo, lambda: has("geometry", "offset_t_share"))
    major = _major_road(n_legs, layout, rng)
    road_params = {
        r: {
            "speed_mps": round(float(geo("speed_kmh")) / 3.6, 3),
            "lane_width_m": float(geo("lane_width_m")),
            "median_m": float(geo("median_width_m")) if has("geometry", "median_share") else 0.0,
        }
        for r in sorted(set(roads))
    }
    traffic = family.tables["traffic"]
    legs = []
    for i, (angle, road) in enumerate(zip(angles, roads, strict=True)):
        length = float(geo("approach_length_m"))
        bus = has("geometry", "bus_lane_share")
        left = float(geo("pocket_length_m")) if has("geometry", "left_pocket_share") else 0.0
        right = (
            float(geo("pocket_length_m"))
            if has("geometry", "right_pocket_share") and not bus
            else 0.0
        )
        solid = float(geo("solid_line_m"))
        curved = has("geometry", "curved_share")
        curve = float(geo("curve_deg")) if curved else 0.0
        left_share = float(traffic["left_share"].sample(rng))
        right_share = float(traffic["right_share"].sample(rng))
        legs.append(
            LegSpec(
                index=i,
                angle_deg=round(angle % 360.0, 3),
                road=road,
                major=road == major,
                length_m=length,
                lanes_in=int(geo("lanes_in")),
                lanes_out=int(geo("lanes_out")),
                left_pocket_m=left,
                right_pocket_m=right,
                bus_lane=bus,
                solid_m=solid,
                curve_deg=curve,
                curve_start_m=round(max(left, right, solid) + 15.0 + rng.uniform(0, 40), 3),
                vehicles_per_hour=float(traffic["vehicles_per_hour_per_lane"].sample(rng)),
                turns={
                    "left": left_share,
                    "straight": round(1.0 - left_share - right_share, 3),
                    "right": right_share,
                },
                **road_params[road],
            )
        )
    legs = _fit(_through_lanes(legs))
    control = _control(family, rng, n_legs)
    legs = _demand(legs, control.kind, traffic, rng)
    peak: dict[str, float] = {}
    if has("traffic", "peak_share"):
        peak = {k: float(traffic[f"peak_{k}"].sample(rng)) for k in ("gain", "at", "width_s")}
    return Member(
        family=family.name,
        seed=seed,
        member_id=member_id(family.name, seed),
        layout=layout,
        legs=tuple(legs),
        control=control,
        peak=peak,
        vehicles=str(traffic["vehicles"].sample(rng)),
        parking=_parking(family, seed, legs),
    )


def _parking(family: Family, seed: int, legs: Sequence[LegSpec]) -> dict[str, Any]:
    """Which approaches have a kerb parking strip and how full it is. Drawn from a random
    stream of its own, so that members of a family without parking are what they were."""
    rng = random.Random(f"{family.name}/{seed}/parking")
    share = float(family.dist("geometry", "parking_share").sample(rng))
    if share <= 0:
        return {}
    occupancy = family.dist("traffic", "parking_occupancy")
    chosen = {
        str(leg.index): float(occupancy.sample(rng))
        for leg in legs
        if rng.random() < share and not leg.bus_lane
    }
    if not chosen:
        return {}
    stay = float(family.dist("traffic", "parking_mean_stay_s").sample(rng))
    return {"legs": chosen, "mean_stay_s": stay}


def _angles(n_legs: int, geo, offset_t) -> tuple[list[float], list[int], str]:
    """Outward bearings of the legs (math degrees), the road of each leg and the layout."""
    rotation = float(geo("rotation_deg"))
    if n_legs == 4:
        skew = float(geo("skew_deg"))
        angles = [0.0, 90.0 + skew, 180.0, 270.0 + skew]
        return [rotation + a for a in angles], [0, 1, 0, 1], "cross"
    if n_legs == 3:
        bend = float(geo("offset_t_bend_deg")) if offset_t() else 0.0
        skew = float(geo("skew_deg"))
        angles = [0.0, 180.0 - bend, 270.0 - bend / 2.0 + skew]  # the stem in the wider gap
        return [rotation + a for a in angles], [0, 0, 1], "offset_t" if bend else "t"
    angles = [72.0 * k + float(geo("five_jitter_deg")) for k in range(5)]
    return [rotation + a for a in angles], [0, 1, 2, 3, 4], "five"


def _demand(legs: list[LegSpec], kind: str, traffic: Mapping[str, Any], rng) -> list[LegSpec]:
    """A leg's demand: its sampled rate per lane times its through lanes, scaled where the
    control lets fewer through (minor roads at a priority junction, all-way stops, right
    before left), so that members do not start out jammed."""
    scale = {
        "allway_stop": float(traffic["allway_stop_demand"].sample(rng)),
        "right_before_left": float(traffic["right_before_left_demand"].sample(rng)),
    }.get(kind, 1.0)
    minor = float(traffic["minor_demand"].sample(rng)) if kind == "priority" else 1.0
    return [
        replace(
            leg,
            vehicles_per_hour=round(
                leg.vehicles_per_hour * leg.lanes_in * scale * (1.0 if leg.major else minor), 3
            ),
        )
        for leg in legs
    ]


def _through_lanes(legs: list[LegSpec]) -> list[LegSpec]:
    """On a road of two legs, the lanes leaving by one leg are the through lanes arriving
    by the other (lanes do not end inside the junction); a leg alone keeps its sample."""
    by_road: dict[int, list[LegSpec]] = {}
    for leg in legs:
        by_road.setdefault(leg.road, []).append(leg)
    out = list(legs)
    for pair in by_road.values():
        if len(pair) == 2:
            a, b = pair
            out[a.index] = replace(a, lanes_out=b.lanes_in)
            out[b.index] = replace(b, lanes_out=a.lanes_in)
    return out


def _turn_deg(legs: Sequence[LegSpec], i: int, j: int) -> float:
    """Turn from approach i into exit j: > 0 left, < 0 right (degrees)."""
    return (legs[j].angle_deg - legs[i].angle_deg - 180.0 + 180.0) % 360.0 - 180.0


def exit_movements(legs: Sequence[LegSpec], i: int) -> dict[int, str]:
    """Exit leg -> left | straight | right, for approach leg i (the straightest exit within
    60 degrees is straight; the others turn by their sign)."""
    turns = {j: _turn_deg(legs, i, j) for j in range(len(legs)) if j != i}
    straight = min(turns, key=lambda j: abs(turns[j]))
    out = {j: ("left" if t > 0 else "right") for j, t in turns.items()}
    if abs(turns[straight]) <= 60.0:
        out[straight] = "straight"
    return out


MIN_GAP_M = 8.0
"""Pocket starts and the solid-line start closer than this are merged into one node."""


def _fit(legs: list[LegSpec]) -> list[LegSpec]:
    """Make sampled lengths buildable: every node of an approach lies clear of the junction
    (whose size follows from the widest road and the sharpest angle between legs), nodes
    closer than MIN_GAP_M merge, and the curve starts beyond them. The member records the
    fitted values, so its parameters are what the network has."""
    angles = sorted(leg.angle_deg for leg in legs)
    gaps = [(b - a) % 360.0 for a, b in zip(angles, angles[1:] + angles[:1], strict=True)]
    widest = max(
        (leg.bus_lane + leg.lanes_in + (leg.left_pocket_m > 0) + (leg.right_pocket_m > 0))
        * leg.lane_width_m
        + leg.lanes_out * leg.lane_width_m
        + leg.median_m
        for leg in legs
    )
    sharpest = math.radians(min(min(gaps), 90.0))
    clear_m = round(widest / 2.0 / math.sin(sharpest) + 15.0, 3)
    out = []
    for leg in legs:
        turns = set(exit_movements(legs, leg.index).values())  # pockets only for turns there are
        left = max(leg.left_pocket_m, clear_m) if leg.left_pocket_m and "left" in turns else 0.0
        right = max(leg.right_pocket_m, clear_m) if leg.right_pocket_m and "right" in turns else 0.0
        if left and right and abs(left - right) < MIN_GAP_M:
            right = left
        solid = max(leg.solid_m, clear_m)
        for pocket in (left, right):
            if pocket and abs(solid - pocket) < MIN_GAP_M:
                solid = pocket
        curve_start = max(leg.curve_start_m, max(left, right, solid) + 15.0)
        out.append(
            replace(
                leg,
                left_pocket_m=left,
                right_pocket_m=right,
                solid_m=solid,
                curve_start_m=round(curve_start, 3),
                length_m=round(max(leg.length_m, curve_start + 40.0), 3),
            )
        )
    return out


def _major_road(n_legs: int, layout: str, rng: random.Random) -> int:
    """Which road has priority: the through road of a T mostly, either road of a cross."""
    if n_legs == 3:
        return 0 if rng.random() < 0.8 else 1
    return rng.randrange(2)


def _control(family: Family, rng: random.Random, n_legs: int) -> ControlSpec:
    c = family.tables["control"]
    kind = str(c["kind"].sample(rng))
    signalised = SUMO_NODE_TYPE[kind] == "traffic_light"
    return ControlSpec(
        kind=kind,
        left=str(c["left"].sample(rng)) if signalised else "",
        cycle_s=int(round(float(c["cycle_s"].sample(rng)))),
        green_weights=tuple(float(c["green_weight"].sample(rng)) for _ in range(2 * n_legs)),
        yellow_s=int(c["yellow_s"].sample(rng)),
        allred_s=int(c["allred_s"].sample(rng)),
        left_green_s=int(round(float(c["left_green_s"].sample(rng)))),
    )


def member_scenario(member: Member, net_path: Path, behaviour: Behaviour | None = None) -> Scenario:
    """The scenario of a member's runs: the timing, vehicle mix and density levels of
    scenario `member.vehicles`, the member's demand per leg (its approach edge `L<i>_in0`),
    turning shares and peak, and its parameters (recorded in run.json); `behaviour` (the
    family's or the dataset's) replaces that scenario's."""
    base = load_scenario(member.vehicles)
    if behaviour is not None:
        base = replace(base, behaviour=behaviour)
    sources = {
        f"L{leg.index}_in0": {"vehicles_per_hour": leg.vehicles_per_hour, "turns": dict(leg.turns)}
        for leg in member.legs
    }
    return replace(
        base,
        name=member.member_id,
        network=str(net_path),
        approaches=(),
        source=f"{member.family} seed {member.seed}",
        source_vehicles_per_hour=sum(leg.vehicles_per_hour for leg in member.legs)
        / len(member.legs),
        sources=sources,
        peak=dict(member.peak),
        member=to_dict(member),
    )


__all__ = [
    "CONTROL_KINDS",
    "LEFT_MODES",
    "ControlSpec",
    "Family",
    "LegSpec",
    "Member",
    "family_names",
    "load_family",
    "member_id",
    "exit_movements",
    "member_scenario",
    "sample_member",
]
