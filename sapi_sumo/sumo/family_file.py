"""The family file format: `scenarios/families/<name>.toml`, ranges and choices per key.

A family file has three tables, [geometry], [control] and [traffic]; every key is optional
(FAMILY_DEFAULTS holds the defaults) and a value is one of
- a number, string or boolean: fixed;
- `[lo, hi]`: uniform over the range (integers when both ends are integers, ends included);
- `{ choices = [...], weights = [...] }`: a weighted choice (weights optional);
- a key ending in `_share`: the probability (0..1) that a leg, road or member has the feature.
Unknown tables and keys, and values no member could be built from, are ConfigErrors naming
the file and the key. sumo/family.py samples members from a parsed Family. An optional
`behaviour = "<preset>"` (or a [behaviour] table, sumo/behaviour.py) sets how the members'
drivers drive; a dataset's `behaviour` overrides it.
"""

from __future__ import annotations

import math
import random
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sapi_sumo.config import SCENARIOS_DIR, ConfigError, err, load_toml
from sapi_sumo.sumo.behaviour import Behaviour
from sapi_sumo.sumo.behaviour_file import behaviour_from, default_behaviour

FAMILIES_DIR = SCENARIOS_DIR / "families"
CONTROL_KINDS = ("fixed", "actuated", "priority", "allway_stop", "right_before_left")
LEFT_MODES = ("protected", "permissive", "both")
"""Left turns at a signal: own phase only, with oncoming traffic only, or both (SUMO's default)."""
SUMO_NODE_TYPE = {
    "fixed": "traffic_light",
    "actuated": "traffic_light",
    "priority": "priority",
    "allway_stop": "allway_stop",
    "right_before_left": "right_before_left",
}

FAMILY_DEFAULTS: dict[str, dict[str, Any]] = {
    "geometry": {
        "legs": {"choices": [3, 4, 5], "weights": [0.35, 0.5, 0.15]},
        "rotation_deg": [0.0, 360.0],
        "skew_deg": [-35.0, 35.0],
        "offset_t_share": 0.3,
        "offset_t_bend_deg": [12.0, 35.0],
        "five_jitter_deg": [-12.0, 12.0],
        "approach_length_m": [160.0, 280.0],
        "lanes_in": {"choices": [1, 2, 3, 4], "weights": [0.3, 0.4, 0.2, 0.1]},
        "lanes_out": {"choices": [1, 2, 3], "weights": [0.45, 0.45, 0.1]},
        "left_pocket_share": 0.45,
        "right_pocket_share": 0.25,
        "pocket_length_m": [25.0, 80.0],
        "lane_width_m": [2.8, 3.75],
        "speed_kmh": [30.0, 70.0],
        "median_share": 0.2,
        "median_width_m": [2.0, 8.0],
        "solid_line_m": [20.0, 60.0],
        "curved_share": 0.3,
        "curve_deg": [-45.0, 45.0],
        "bus_lane_share": 0.12,
        # kerb parking (sumo/parking.py): approaches with a roadside parking strip; 0: none
        "parking_share": 0.0,
    },
    "control": {
        "kind": {"choices": list(CONTROL_KINDS), "weights": [0.35, 0.2, 0.25, 0.1, 0.1]},
        "left": {"choices": list(LEFT_MODES)},
        "cycle_s": [60, 120],
        "green_weight": [0.6, 1.6],
        "yellow_s": {"choices": [3, 4]},
        "allred_s": {"choices": [0, 1, 2]},
        "left_green_s": [6, 15],
    },
    "traffic": {
        "vehicles_per_hour_per_lane": [120.0, 380.0],
        "minor_demand": [0.3, 0.6],
        "allway_stop_demand": [0.35, 0.5],
        "right_before_left_demand": [0.4, 0.6],
        "left_share": [0.05, 0.35],
        "right_share": [0.05, 0.3],
        "peak_share": 0.5,
        "peak_gain": [0.3, 1.0],
        "peak_at": [0.3, 0.7],
        "peak_width_s": [20.0, 60.0],
        "vehicles": "four_leg_signalised",
        "parking_occupancy": [0.3, 0.8],  # share of a strip's spaces taken at the start
        "parking_mean_stay_s": 1800.0,  # stays are exponential: a few cars leave in a run
    },
}


@dataclass(frozen=True)
class Dist:
    """One sampled value: fixed, uniform over [lo, hi], or a weighted choice."""

    kind: str  # fixed | uniform | choice
    values: tuple[Any, ...]
    weights: tuple[float, ...] = ()

    def sample(self, rng: random.Random) -> Any:
        if self.kind == "fixed":
            return self.values[0]
        if self.kind == "uniform":
            lo, hi = self.values
            if isinstance(lo, int) and isinstance(hi, int):
                return rng.randint(lo, hi)
            return round(rng.uniform(lo, hi), 3)
        return rng.choices(self.values, weights=self.weights or None)[0]


def _dist(value: Any, source: str, key: str) -> Dist:
    if isinstance(value, bool | str) or _is_number(value):
        return Dist("fixed", (value,))
    if isinstance(value, list):
        if len(value) != 2 or not all(_is_number(v) for v in value) or value[0] > value[1]:
            raise err(source, key, f"{value!r} is not a range [lo, hi] of two numbers, lo <= hi")
        return Dist("uniform", tuple(value))
    if isinstance(value, Mapping) and set(value) <= {"choices", "weights"} and "choices" in value:
        choices, weights = value["choices"], value.get("weights", [])
        if not isinstance(choices, list) or not choices:
            raise err(source, f"{key}.choices", "must be a non-empty list")
        if weights and (
            len(weights) != len(choices) or not all(_is_number(w) and w >= 0 for w in weights)
        ):
            raise err(source, f"{key}.weights", "must be one number >= 0 per choice")
        return Dist("choice", tuple(choices), tuple(float(w) for w in weights))
    raise err(source, key, f"{value!r} is not a value, a [lo, hi] range or {{ choices = [...] }}")


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


@dataclass(frozen=True)
class Family:
    """A parsed family file: table -> key -> Dist."""

    name: str
    source: str
    tables: Mapping[str, Mapping[str, Dist]]
    description: str = ""
    behaviour: Behaviour = field(default_factory=default_behaviour)

    def dist(self, table: str, key: str) -> Dist:
        return self.tables[table][key]


def family_names() -> list[str]:
    return sorted(p.stem for p in FAMILIES_DIR.glob("*.toml"))


def load_family(name_or_path: str | Path) -> Family:
    """`scenarios/families/<name>.toml` or a TOML path; bad keys and values name the file."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = FAMILIES_DIR / f"{name_or_path}.toml"
        if not path.is_file():
            raise ConfigError(
                f"{path}: unknown family {str(name_or_path)!r} (known: {', '.join(family_names())})"
            )
    return parse_family(load_toml(path), path.stem, str(path))


def parse_family(data: Mapping[str, Any], name: str, source: str) -> Family:
    tables: dict[str, dict[str, Dist]] = {}
    for table, defaults in FAMILY_DEFAULTS.items():
        given = data.get(table, {})
        if not isinstance(given, Mapping):
            raise err(source, table, "must be a table")
        for key in given:
            if key not in defaults:
                raise err(source, f"{table}.{key}", f"unknown key (allowed: {', '.join(defaults)})")
        merged = {**defaults, **given}
        tables[table] = {k: _dist(v, source, f"{table}.{k}") for k, v in merged.items()}
        for key, dist in tables[table].items():
            if key.endswith("_share") and not all(
                _is_number(v) and 0 <= v <= 1 for v in dist.values
            ):
                raise err(source, f"{table}.{key}", "a share must lie in [0, 1]")
    for key in data:
        if key not in FAMILY_DEFAULTS and key not in ("description", "behaviour"):
            raise err(source, key, f"unknown table (allowed: {', '.join(FAMILY_DEFAULTS)})")
    _check(tables, source)
    behaviour = behaviour_from(data["behaviour"], source) if "behaviour" in data else None
    return Family(
        name,
        source,
        tables,
        str(data.get("description", "")),
        **({"behaviour": behaviour} if behaviour else {}),
    )


def _check(tables: Mapping[str, Mapping[str, Dist]], source: str) -> None:
    """Values that no member could be built from fail here, naming the key."""
    limits = {
        ("geometry", "legs"): (3, 5),
        ("geometry", "skew_deg"): (-35, 35),
        ("geometry", "lanes_in"): (1, 4),
        ("geometry", "lanes_out"): (1, 4),
        ("geometry", "lane_width_m"): (2.5, 4.5),
        ("geometry", "speed_kmh"): (10, 130),
        ("geometry", "approach_length_m"): (120, 2000),
        ("geometry", "pocket_length_m"): (15, 100),
        ("geometry", "solid_line_m"): (0, 100),
        ("control", "cycle_s"): (30, 240),
    }
    for (table, key), (lo, hi) in limits.items():
        values = tables[table][key].values
        if not all(_is_number(v) and lo <= v <= hi for v in values):
            raise err(source, f"{table}.{key}", f"{list(values)} must lie within [{lo}, {hi}]")
    for key, allowed in (("kind", CONTROL_KINDS), ("left", LEFT_MODES)):
        bad = [v for v in tables["control"][key].values if v not in allowed]
        if bad:
            raise err(source, f"control.{key}", f"{bad[0]!r} is not one of {allowed}")


__all__ = [
    "CONTROL_KINDS",
    "FAMILIES_DIR",
    "FAMILY_DEFAULTS",
    "LEFT_MODES",
    "SUMO_NODE_TYPE",
    "Dist",
    "Family",
    "family_names",
    "load_family",
    "parse_family",
]
