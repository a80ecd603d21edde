"""How the simulated people drive and what a scene holds: behaviour presets, from TOML.

    preset = load_behaviour("calibrated")            # scenarios/behaviour/<name>.toml
    preset = behaviour_from("sumo_default")          # a name, a TOML path, or a table
    preset.netconvert_options()                      # () unless the turn-speed limit is set
    preset.sumo_options()                            # () unless the sublane model is on

A preset has five tables, every key optional; a key left out keeps SUMO's (and this tool's
former) behaviour, so the empty preset `sumo_default` gives today's runs byte for byte:

- `[drivers]`: the car-following model of every vehicle type (Krauss, IDM, EIDM) and the
  per-driver parameters: with `count = N` every vehicle type of the scenario's mix becomes N
  drivers (vTypes of one vTypeDistribution) whose accel, decel and minGap factors, tau,
  sigma, speedFactor, actionStepLength and model parameters are drawn from the distributions
  given (sumo/drivers.py writes them);
- `[junction]`: netconvert's `junctions.limit-turn-speed` (the comfortable lateral
  acceleration that sets the speed limit of every turn; it changes the network, see
  sumo/build.py) and the drivers' caution at junctions (jmSigmaMinor, jmTimegapMinor,
  impatience);
- `[lateral]`: SUMO's sublane model (`--lateral-resolution`) and the drivers' lateral
  behaviour in it (latAlignment, lcSigma, maxSpeedLat, minGapLat);
- `[scene]`: vehicle sizes drawn per vehicle class, and optional cyclists in the mix;
- `[perception]`: observation noise on the recorded tracks (data/perception.py).

A per-driver value is a number (fixed) or `{ mean = .., sd = .., min = .., max = .. }`: a normal
distribution clipped to [min, max]. `[calibration]` is what `sapi-sumo calibrate` recorded
about how the preset was made (score, reference, trials); it changes nothing in a run.
Scenarios and family files name their preset with `behaviour = "<name>"`, or carry a
`[behaviour]` table (`preset = "<name>"` plus any of the tables above, which override it).
"""

from __future__ import annotations

import math
import random
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any

from sapi_sumo.config import SCENARIOS_DIR, ConfigError, err, load_toml

BEHAVIOUR_DIR = SCENARIOS_DIR / "behaviour"
DEFAULT_PRESET = "sumo_default"
CAR_FOLLOWING_MODELS = ("Krauss", "IDM", "EIDM")
LAT_ALIGNMENTS = ("", "center", "right", "left", "arbitrary", "nice", "compact")
# Model parameters a preset may set under [drivers.params] (SUMO vType attribute names).
MODEL_PARAMS = {
    "Krauss": (),
    "IDM": ("delta", "stepping"),
    "EIDM": (
        *("delta", "stepping", "treaction", "tpreview", "tPersDrive", "tPersEstimate"),
        *("ccoolness", "sigmaleader", "sigmagap", "sigmaerror", "jerkmax", "epsilonacc"),
        *("taccmax", "Mflatness", "Mbegin"),
    ),
}


@dataclass(frozen=True)
class Spread:
    """One parameter across drivers: N(mean, sd) clipped to [lo, hi]; sd = 0 is fixed."""

    mean: float
    sd: float = 0.0
    lo: float | None = None  # None: unbounded
    hi: float | None = None

    def sample(self, rng: random.Random) -> float:
        if self.sd == 0:
            return self.mean
        value = rng.gauss(self.mean, self.sd)
        value = value if self.lo is None else max(value, self.lo)
        return value if self.hi is None else min(value, self.hi)

    @property
    def low(self) -> float:
        """The smallest value a driver can get."""
        return self.mean if self.sd == 0 else (-math.inf if self.lo is None else self.lo)

    @property
    def high(self) -> float:
        return self.mean if self.sd == 0 else (math.inf if self.hi is None else self.hi)


@dataclass(frozen=True)
class Drivers:
    """[drivers]: the car-following model and the parameters of each driver."""

    model: str = "Krauss"  # SUMO's carFollowModel; Krauss is SUMO's default
    count: int = 0  # drivers per vehicle type; 0: the scenario's types as they are
    accel_factor: Spread | None = None  # times the vehicle type's accel
    decel_factor: Spread | None = None  # times the vehicle type's decel
    min_gap_factor: Spread | None = None  # times the vehicle type's minGap
    tau_s: Spread | None = None  # desired time headway (SUMO's default 1 s)
    sigma: Spread | None = None  # Krauss imperfection (else the vehicle type's)
    speed_factor: Spread | None = None  # desired speed / speed limit (SUMO's default 1)
    speed_dev: float | None = None  # spread of speedFactor within a driver (today 0.1)
    action_step_s: Spread | None = None  # reaction time: decisions every this many s
    params: Mapping[str, Spread] = field(default_factory=dict)  # MODEL_PARAMS[model]


@dataclass(frozen=True)
class Junction:
    """[junction]: how fast people turn and how carefully they cross."""

    limit_turn_speed_mps2: float = 0.0  # netconvert's; 0: its default (5.5 m/s^2)
    sigma_minor: Spread | None = None  # jmSigmaMinor: imperfection on minor links
    timegap_minor_s: Spread | None = None  # jmTimegapMinor: accepted gap at minor links
    impatience: Spread | None = None  # willingness to force right of way after waiting


@dataclass(frozen=True)
class Lateral:
    """[lateral]: the sublane model (positions within and across lanes)."""

    resolution_m: float = 0.0  # sumo --lateral-resolution; 0: off (lanechange.duration)
    lat_alignment: str = ""  # "": SUMO's default (centre)
    lc_sigma: Spread | None = None  # lateral wandering (m)
    max_speed_lat_mps: Spread | None = None
    min_gap_lat_m: Spread | None = None

    @property
    def sublane(self) -> bool:
        return self.resolution_m > 0


@dataclass(frozen=True)
class Size:
    """The footprint of one vehicle class across vehicles."""

    length_m: Spread
    width_m: Spread


@dataclass(frozen=True)
class Scene:
    """[scene]: vehicle sizes per class, and cyclists."""

    sizes: Mapping[str, Size] = field(default_factory=dict)  # vClass -> size
    cyclists_share: float = 0.0  # share of each flow's vehicles that are bicycles


@dataclass(frozen=True)
class Perception:
    """[perception]: observation noise on the recorded tracks (0: exact SUMO states)."""

    position_sd_m: float = 0.0
    heading_sd_deg: float = 0.0
    correlation_s: float = 1.0  # the noise is an AR(1) process with this time constant

    @property
    def active(self) -> bool:
        return self.position_sd_m > 0 or self.heading_sd_deg > 0


@dataclass(frozen=True)
class Behaviour:
    """A behaviour preset (module docstring); `Behaviour()` is `sumo_default`."""

    name: str = DEFAULT_PRESET
    description: str = ""
    drivers: Drivers = field(default_factory=Drivers)
    junction: Junction = field(default_factory=Junction)
    lateral: Lateral = field(default_factory=Lateral)
    scene: Scene = field(default_factory=Scene)
    perception: Perception = field(default_factory=Perception)
    calibration: Mapping[str, Any] = field(default_factory=dict)

    def netconvert_options(self) -> tuple[str, ...]:
        """Options every network of a run with this behaviour is built with."""
        limit = self.junction.limit_turn_speed_mps2
        return ("--junctions.limit-turn-speed", f"{limit:g}") if limit > 0 else ()

    def sumo_options(self) -> tuple[str, ...]:
        """Options of the `sumo` run (the sublane model)."""
        res = self.lateral.resolution_m
        return ("--lateral-resolution", f"{res:g}") if res > 0 else ()


# --------------------------------------------------------------------------------------------
# Parsing


_TABLES = {"drivers": Drivers, "junction": Junction, "lateral": Lateral, "perception": Perception}


def _spread(value: Any, source: str, key: str) -> Spread:
    if _is_number(value):
        return Spread(float(value))
    if (
        not isinstance(value, Mapping)
        or "mean" not in value
        or set(value)
        - {
            "mean",
            "sd",
            "min",
            "max",
        }
    ):
        raise err(source, key, f"{value!r} is not a number or {{ mean, sd, min, max }}")
    parts = {k: value[k] for k in value}
    for k, v in parts.items():
        if not _is_number(v):
            raise err(source, f"{key}.{k}", f"{v!r} is not a number")
    lo, hi = parts.get("min"), parts.get("max")
    spread = Spread(
        float(parts["mean"]),
        float(parts.get("sd", 0.0)),
        None if lo is None else float(lo),
        None if hi is None else float(hi),
    )
    if (
        spread.sd < 0
        or not (lo is None or lo <= spread.mean)
        or not (hi is None or hi >= spread.mean)
    ):
        raise err(source, key, "needs sd >= 0 and min <= mean <= max")
    return spread


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _table(cls: type, data: Any, source: str, where: str) -> Any:
    """One of the plain tables: numbers, strings and Spreads, checked by name and type."""
    if not isinstance(data, Mapping):
        raise err(source, where, "must be a table")
    known = {f.name: f for f in fields(cls)}
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        f = known.get(key)
        if f is None:
            raise err(source, f"{where}.{key}", f"unknown key (allowed: {', '.join(known)})")
        kind = str(f.type)
        if "Spread" in kind and "Mapping" not in kind:
            kwargs[key] = _spread(value, source, f"{where}.{key}")
        elif "Mapping" in kind:
            if not isinstance(value, Mapping):
                raise err(source, f"{where}.{key}", "must be a table")
            kwargs[key] = {k: _spread(v, source, f"{where}.{key}.{k}") for k, v in value.items()}
        elif kind.startswith("str"):
            if not isinstance(value, str):
                raise err(source, f"{where}.{key}", f"{value!r} is not a string")
            kwargs[key] = value
        elif kind.startswith("int"):
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise err(source, f"{where}.{key}", f"{value!r} is not a whole number >= 0")
            kwargs[key] = value
        else:
            if not _is_number(value) or value < 0:
                raise err(source, f"{where}.{key}", f"{value!r} is not a number >= 0")
            kwargs[key] = float(value)
    return cls(**kwargs)


def _scene(data: Any, source: str) -> Scene:
    if not isinstance(data, Mapping):
        raise err(source, "scene", "must be a table")
    unknown = set(data) - {"sizes", "cyclists_share"}
    if unknown:
        raise err(
            source, f"scene.{sorted(unknown)[0]}", "unknown key (allowed: sizes, cyclists_share)"
        )
    sizes = {}
    for vclass, table in (data.get("sizes") or {}).items():
        where = f"scene.sizes.{vclass}"
        if not isinstance(table, Mapping) or set(table) != {"length_m", "width_m"}:
            raise err(source, where, "must be a table of length_m and width_m")
        sizes[vclass] = Size(
            _spread(table["length_m"], source, f"{where}.length_m"),
            _spread(table["width_m"], source, f"{where}.width_m"),
        )
    share = data.get("cyclists_share", 0.0)
    if not _is_number(share) or not 0 <= share < 1:
        raise err(source, "scene.cyclists_share", f"{share!r} must lie in [0, 1)")
    return Scene(sizes, float(share))


def _check(b: Behaviour, source: str) -> None:
    d = b.drivers
    if d.model not in CAR_FOLLOWING_MODELS:
        raise err(source, "drivers.model", f"{d.model!r} is not one of {CAR_FOLLOWING_MODELS}")
    for key in d.params:
        if key not in MODEL_PARAMS[d.model]:
            allowed = ", ".join(MODEL_PARAMS[d.model]) or "none"
            raise err(source, f"drivers.params.{key}", f"not a {d.model} parameter ({allowed})")
    if b.lateral.lat_alignment not in LAT_ALIGNMENTS:
        raise err(
            source, "lateral.lat_alignment", f"{b.lateral.lat_alignment!r} not in {LAT_ALIGNMENTS}"
        )
    positive = {
        "drivers.accel_factor": d.accel_factor,
        "drivers.decel_factor": d.decel_factor,
        "drivers.tau_s": d.tau_s,
        "drivers.speed_factor": d.speed_factor,
        "drivers.action_step_s": d.action_step_s,
        **{f"scene.sizes.{k}.length_m": s.length_m for k, s in b.scene.sizes.items()},
        **{f"scene.sizes.{k}.width_m": s.width_m for k, s in b.scene.sizes.items()},
    }
    for key, spread in positive.items():
        if spread is not None and spread.low <= 0:
            raise err(source, key, "must stay > 0 (give min > 0)")
    if d.sigma is not None and not (0 <= d.sigma.low and d.sigma.high <= 1):
        raise err(source, "drivers.sigma", "must stay within [0, 1] (give min and max)")
    if b.perception.correlation_s <= 0:
        raise err(source, "perception.correlation_s", "must be > 0")


def parse_behaviour(data: Mapping[str, Any], name: str, source: str) -> Behaviour:
    """A preset from its TOML table; errors name `source` and the dotted key."""
    allowed = {"description", "preset", "scene", "calibration", *_TABLES}
    for key in data:
        if key not in allowed:
            raise err(source, key, f"unknown key (allowed: {', '.join(sorted(allowed))})")
    kwargs: dict[str, Any] = {"name": name, "description": str(data.get("description", ""))}
    for key, cls in _TABLES.items():
        if key in data:
            kwargs[key] = _table(cls, data[key], source, key)
    if "scene" in data:
        kwargs["scene"] = _scene(data["scene"], source)
    if "calibration" in data:
        if not isinstance(data["calibration"], Mapping):
            raise err(source, "calibration", "must be a table")
        kwargs["calibration"] = dict(data["calibration"])
    behaviour = Behaviour(**kwargs)
    _check(behaviour, source)
    return behaviour


def preset_names() -> list[str]:
    return sorted(p.stem for p in BEHAVIOUR_DIR.glob("*.toml"))


def _preset_path(name_or_path: str | Path) -> Path:
    path = Path(name_or_path)
    if path.suffix == ".toml":
        return path
    path = BEHAVIOUR_DIR / f"{name_or_path}.toml"
    if not path.is_file():
        raise ConfigError(
            f"{path}: unknown behaviour preset {str(name_or_path)!r} "
            f"(known: {', '.join(preset_names())})"
        )
    return path


def load_behaviour(name_or_path: str | Path) -> Behaviour:
    """`scenarios/behaviour/<name>.toml` or a TOML path."""
    path = _preset_path(name_or_path)
    return parse_behaviour(load_toml(path), path.stem, str(path))


def default_behaviour() -> Behaviour:
    """The `sumo_default` preset: what a scenario without `behaviour` drives with."""
    return load_behaviour(DEFAULT_PRESET)


def behaviour_from(value: Any, source: str, key: str = "behaviour") -> Behaviour:
    """A scenario's or family's `behaviour`: a preset name or path, or a table with an
    optional `preset` (default sumo_default) whose tables override the preset's keys."""
    if isinstance(value, str) and value:
        return load_behaviour(value)
    if not isinstance(value, Mapping):
        raise err(source, key, "must name a preset or be a [behaviour] table")
    base_name = value.get("preset", DEFAULT_PRESET)
    if not isinstance(base_name, str) or not base_name:
        raise err(source, f"{key}.preset", "must name a preset")
    path = _preset_path(base_name)
    merged = _merge(load_toml(path), {k: v for k, v in value.items() if k != "preset"})
    return parse_behaviour(merged, f"{path.stem}+{Path(source).stem}", source)


def _merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping) and key != "sizes":
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def behaviour_table(b: Behaviour) -> dict[str, Any]:
    """The preset as a TOML-ready table (parse_behaviour's inverse)."""

    def plain(obj: Any) -> Any:
        if isinstance(obj, Spread):
            if obj.sd == 0:
                return obj.mean
            out = {"mean": obj.mean, "sd": obj.sd}
            out.update({k: v for k, v in (("min", obj.lo), ("max", obj.hi)) if v is not None})
            return out
        if is_dataclass(obj):
            return {
                f.name: plain(getattr(obj, f.name))
                for f in fields(obj)
                if getattr(obj, f.name) is not None and getattr(obj, f.name) != {}
            }
        if isinstance(obj, Mapping):
            return {k: plain(v) for k, v in obj.items()}
        return obj

    table = plain(b)
    table.pop("name", None)
    return {k: v for k, v in table.items() if v != {} and v != ""}


__all__ = [
    "BEHAVIOUR_DIR",
    "CAR_FOLLOWING_MODELS",
    "DEFAULT_PRESET",
    "MODEL_PARAMS",
    "Behaviour",
    "Drivers",
    "Junction",
    "Lateral",
    "Perception",
    "Scene",
    "Size",
    "Spread",
    "behaviour_from",
    "behaviour_table",
    "default_behaviour",
    "load_behaviour",
    "parse_behaviour",
    "preset_names",
]
