"""Typed, frozen configuration loaded from TOML, with validation that names the file and key.

Every stage gets only its own section. A config error is a `ConfigError` whose message is one
line: ``<file>: <key>: <problem>``; the CLI prints it and exits non-zero.
"""

from __future__ import annotations

import dataclasses
import math
import re
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomllib

REPO_ROOT = Path(__file__).resolve().parent.parent
NETWORKS_DIR = REPO_ROOT / "networks"
SCENARIOS_DIR = REPO_ROOT / "scenarios"

MOVEMENTS = ("left", "straight", "right")
# Vehicle classes that SUMO knows and our networks allow; others are rejected at load time.
VEHICLE_CLASSES = ("passenger", "delivery", "truck", "bus", "motorcycle", "coach", "trailer")


class ConfigError(ValueError):
    """Bad input from the user: a configuration value, a file, a folder. The message is one
    line and names the file and the key; the CLI prints it and exits with status 2."""


class FieldError(ValueError):
    """A bad field of a config dataclass, raised by its `__post_init__`;
    `dataclass_from_table` turns it into a ConfigError naming the file and `section.key`."""

    def __init__(self, key: str, value: Any, problem: str) -> None:
        super().__init__(f"{key}: {value!r} {problem}")
        self.key, self.value, self.problem = key, value, problem


def require(ok: bool, key: str, value: Any, problem: str) -> None:
    """Raise FieldError(key, value, problem) unless `ok`."""
    if not ok:
        raise FieldError(key, value, problem)


class Interrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM while a command works; the message says what was kept."""


class Terminated(Interrupted):
    """SIGTERM (what `timeout`, Docker and Slurm send), handled like Ctrl-C."""


def _err(source: str | Path, key: str, problem: str) -> ConfigError:
    return ConfigError(f"{source}: {key}: {problem}")


# --------------------------------------------------------------------------------------------
# Scenario


@dataclass(frozen=True)
class VehicleType:
    """One vehicle type of the traffic mix. Sizes are SUMO's length/width (metres)."""

    name: str
    vclass: str
    share: float
    length_m: float
    width_m: float
    max_speed_mps: float = 16.0
    accel_mps2: float = 2.6
    decel_mps2: float = 4.5
    sigma: float = 0.5  # Krauss driver imperfection
    min_gap_m: float = 2.5


@dataclass(frozen=True)
class Approach:
    """Demand entering the intersection on one leg (named by compass direction)."""

    name: str
    vehicles_per_hour: float  # at density factor 1.0
    turns: Mapping[str, float]  # movement -> share of this approach, sums to 1


@dataclass(frozen=True)
class Scenario:
    """A traffic scenario on one network, at several named density levels."""

    name: str
    network: str  # name of a shipped network (networks/<name>/) or a path to a .net.xml
    duration_s: float  # recorded time after warm-up
    warmup_s: float
    step_length_s: float
    record_period_s: float
    lanechange_duration_s: float
    time_to_teleport_s: float
    runs_per_density: int
    seed: int
    approaches: tuple[Approach, ...]
    vehicles: tuple[VehicleType, ...]
    densities: Mapping[str, float]  # level name -> demand multiplier
    source: str = ""
    # Networks that are not shipped have no named approaches: each fringe edge leading in
    # gets this demand (veh/h at factor 1.0) instead, see sumo/demand.py.
    source_vehicles_per_hour: float = 0.0

    @property
    def record_every_steps(self) -> int:
        return round(self.record_period_s / self.step_length_s)

    def mean_approach_vph(self) -> float:
        """Mean demand per approach (veh/h at factor 1); per source edge without approaches."""
        if not self.approaches:
            return self.source_vehicles_per_hour
        return sum(a.vehicles_per_hour for a in self.approaches) / len(self.approaches)

    def density_factor(self, density: str | float) -> tuple[str, float]:
        """Resolve a density level name or a numeric mean demand (veh/h per approach).

        Returns (label, multiplier of the base demand). A number means: scale the demand so
        that the mean approach carries that many vehicles per hour.
        """
        text = str(density).strip()
        if text in self.densities:
            return text, float(self.densities[text])
        try:
            vph = float(text)
        except ValueError:
            names = ", ".join(self.densities)
            raise _err(
                self.source, "density", f"{text!r} is neither a level ({names}) nor a number"
            ) from None
        if not math.isfinite(vph) or vph <= 0:
            raise _err(self.source, "density", f"{text!r} must be a positive number of veh/h")
        return f"{vph:g}vph", vph / self.mean_approach_vph()

    def run_seed(self, density_label: str, run_index: int) -> int:
        """Seed of one simulation run, derived from the scenario seed (stable across Pythons)."""
        key = f"{self.name}/{density_label}/{run_index}".encode()
        return (self.seed * 1_000_003 + zlib.crc32(key)) % (2**31 - 1)


_SCENARIO_KEYS = {
    "network",
    "duration_s",
    "warmup_s",
    "step_length_s",
    "record_period_s",
    "lanechange_duration_s",
    "time_to_teleport_s",
    "runs_per_density",
    "seed",
    "approach",
    "vehicle",
    "densities",
    "description",
}
_VEHICLE_KEYS = {f.name for f in dataclasses.fields(VehicleType)} - {"name"}
_APPROACH_KEYS = {"vehicles_per_hour", "turns"}


def _number(
    data: Mapping[str, Any],
    key: str,
    source: str,
    where: str,
    *,
    positive=True,
    default: float | None = None,
    integer: bool = False,
) -> Any:
    if key not in data:
        if default is None:
            raise _err(source, f"{where}{key}", "missing")
        return default
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _err(source, f"{where}{key}", f"{value!r} is not a number")
    if integer and not isinstance(value, int):
        raise _err(source, f"{where}{key}", f"{value!r} is not an integer")
    if not math.isfinite(value) or (positive and value <= 0) or value < 0:
        raise _err(
            source, f"{where}{key}", f"{value!r} must be {'positive' if positive else '>= 0'}"
        )
    return value


def _check_keys(data: Mapping[str, Any], allowed: set[str], source: str, where: str) -> None:
    for key in data:
        if key not in allowed:
            raise _err(
                source, f"{where}{key}", f"unknown key (allowed: {', '.join(sorted(allowed))})"
            )


def parse_scenario(data: Mapping[str, Any], name: str, source: str) -> Scenario:
    """Validate a scenario table; errors name `source` and the dotted key."""
    _check_keys(data, _SCENARIO_KEYS, source, "")
    network = data.get("network")
    if not isinstance(network, str) or not network:
        raise _err(source, "network", "missing or not a string")
    step = _number(data, "step_length_s", source, "", default=0.1)
    record = _number(data, "record_period_s", source, "", default=0.4)
    if abs(record / step - round(record / step)) > 1e-9:
        raise _err(source, "record_period_s", f"{record} is not a multiple of step_length_s {step}")

    approaches = []
    for aname, adata in (data.get("approach") or {}).items():
        where = f"approach.{aname}."
        if not isinstance(adata, Mapping):
            raise _err(source, where[:-1], "must be a table")
        _check_keys(adata, _APPROACH_KEYS, source, where)
        vph = _number(adata, "vehicles_per_hour", source, where, positive=False)
        turns = adata.get("turns", {})
        if not isinstance(turns, Mapping) or not turns:
            raise _err(source, f"{where}turns", "missing or empty table of movement shares")
        for movement in turns:
            if movement not in MOVEMENTS:
                raise _err(
                    source, f"{where}turns.{movement}", f"unknown movement (use {MOVEMENTS})"
                )
            _number(turns, movement, source, f"{where}turns.", positive=False)
        total = sum(turns.values())
        if abs(total - 1.0) > 1e-6:
            raise _err(source, f"{where}turns", f"shares sum to {total:g}, not 1")
        approaches.append(Approach(aname, float(vph), dict(turns)))

    vehicles = []
    for vname, vdata in (data.get("vehicle") or {}).items():
        where = f"vehicle.{vname}."
        if not isinstance(vdata, Mapping):
            raise _err(source, where[:-1], "must be a table")
        _check_keys(vdata, _VEHICLE_KEYS, source, where)
        vclass = vdata.get("vclass")
        if vclass not in VEHICLE_CLASSES:
            raise _err(source, f"{where}vclass", f"{vclass!r} is not one of {VEHICLE_CLASSES}")
        defaults = VehicleType(vname, vclass, 1.0, 1.0, 1.0)
        kwargs: dict[str, Any] = {"name": vname, "vclass": vclass}
        for f in dataclasses.fields(VehicleType):
            if f.name in ("name", "vclass"):
                continue
            required = f.name in ("share", "length_m", "width_m")
            kwargs[f.name] = float(
                _number(
                    vdata,
                    f.name,
                    source,
                    where,
                    positive=f.name != "sigma",
                    default=None if required else getattr(defaults, f.name),
                )
            )
        vehicles.append(VehicleType(**kwargs))
    if not vehicles:
        raise _err(source, "vehicle", "at least one [vehicle.<name>] table is needed")
    share_total = sum(v.share for v in vehicles)
    if abs(share_total - 1.0) > 1e-6:
        raise _err(source, "vehicle", f"shares sum to {share_total:g}, not 1")

    densities = data.get("densities") or {}
    if not isinstance(densities, Mapping) or not densities:
        raise _err(source, "densities", "missing table of level = demand multiplier")
    for level in densities:
        if not re.fullmatch(r"[a-z][a-z0-9_]*", level):
            raise _err(source, f"densities.{level}", "level names are lower-case identifiers")
        _number(densities, level, source, "densities.")

    scenario = Scenario(
        name=name,
        network=network,
        duration_s=float(_number(data, "duration_s", source, "")),
        warmup_s=float(_number(data, "warmup_s", source, "", positive=False, default=120.0)),
        step_length_s=float(step),
        record_period_s=float(record),
        lanechange_duration_s=float(
            _number(data, "lanechange_duration_s", source, "", positive=False, default=3.0)
        ),
        time_to_teleport_s=float(_number(data, "time_to_teleport_s", source, "", default=300.0)),
        runs_per_density=int(
            _number(data, "runs_per_density", source, "", default=1, integer=True)
        ),
        seed=int(_number(data, "seed", source, "", positive=False, default=0, integer=True)),
        approaches=tuple(approaches),
        vehicles=tuple(vehicles),
        densities={k: float(v) for k, v in densities.items()},
        source=str(source),
    )
    return scenario


def load_toml(path: Path) -> dict[str, Any]:
    """Read a TOML file; a missing file or a syntax error is a ConfigError naming it."""
    if not path.is_file():
        raise ConfigError(f"{path}: file not found")
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML: {exc}") from None


def scenario_names() -> list[str]:
    return sorted(p.stem for p in SCENARIOS_DIR.glob("*.toml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load `scenarios/<name>.toml` or a TOML file path."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = SCENARIOS_DIR / f"{name_or_path}.toml"
        if not path.is_file():
            raise ConfigError(
                f"{path}: unknown scenario {str(name_or_path)!r} "
                f"(known: {', '.join(scenario_names())})"
            )
    return parse_scenario(load_toml(path), path.stem, str(path))


# --------------------------------------------------------------------------------------------
# Profiles: sapi_sumo/profiles/<name>.toml, one table per stage ([dataset], [train], [eval]).

PROFILES_DIR = Path(__file__).resolve().parent / "profiles"


def profile_names() -> list[str]:
    return sorted(p.stem for p in PROFILES_DIR.glob("*.toml"))


def load_profile(name_or_path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> dict:
    """A profile's tables with `section.key=value` overrides applied (values parsed as TOML)."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = PROFILES_DIR / f"{name_or_path}.toml"
        if not path.is_file():
            raise ConfigError(
                f"{path}: unknown profile {str(name_or_path)!r} (known: {', '.join(profile_names())})"
            )
    data = load_toml(path)
    for section, table in data.items():
        if section not in PROFILE_SECTIONS or not isinstance(table, dict):
            raise ConfigError(
                f"{path}: {section}: unknown section (sections: {', '.join(PROFILE_SECTIONS)})"
            )
    apply_overrides(data, overrides, str(path))
    data["_source"] = str(path)
    return data


PROFILE_SECTIONS = ("dataset", "train", "model", "per_model")


def apply_overrides(data: dict, overrides: list[str] | tuple[str, ...], source: str) -> dict:
    """Apply `a.b.c=value` strings in place; the value is TOML (`3`, `0.1`, `"x"`, `[1, 2]`,
    `true`), and a bare word that is not TOML is taken as a string."""
    for item in overrides:
        key, sep, text = item.lstrip("-").partition("=")
        if not sep or not key:
            raise ConfigError(f"{source}: override {item!r}: expected section.key=value")
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text
        *parents, leaf = key.split(".")
        if not parents or parents[0] not in PROFILE_SECTIONS:
            raise ConfigError(
                f"{source}: override {key}: unknown section {key.split('.')[0]!r} "
                f"(sections: {', '.join(PROFILE_SECTIONS)})"
            )
        node = data
        for part in parents:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"{source}: override {key}: {part!r} is not a section")
            node = child
        # A key the file leaves at its default may be set too; the stage's dataclass then
        # rejects keys it does not know, naming the file and the key.
        node[leaf] = value
    return data


def dataclass_from_table(cls: type, table: Mapping[str, Any], source: str, section: str) -> Any:
    """Build a frozen dataclass from a TOML table, rejecting unknown keys and wrong types."""
    known = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in table.items():
        if key not in known:
            raise _err(
                source, f"{section}.{key}", f"unknown key (allowed: {', '.join(sorted(known))})"
            )
        default = (
            getattr(cls, key, None) if not isinstance(getattr(cls, key, None), property) else None
        )
        if isinstance(default, bool) and not isinstance(value, bool):
            raise _err(source, f"{section}.{key}", f"{value!r} is not true/false")
        if isinstance(default, int | float) and not isinstance(default, bool):
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise _err(source, f"{section}.{key}", f"{value!r} is not a number")
            if not math.isfinite(value):
                raise _err(source, f"{section}.{key}", f"{value!r} is not a finite number")
            if (
                isinstance(default, int)
                and not isinstance(default, bool)
                and not isinstance(value, int)
            ):
                raise _err(source, f"{section}.{key}", f"{value!r} is not an integer")
        if isinstance(default, str) and not isinstance(value, str):
            raise _err(source, f"{section}.{key}", f"{value!r} is not a string")
        if isinstance(default, tuple) and isinstance(value, list):
            value = tuple(value)
        kwargs[key] = value
    try:
        return cls(**kwargs)
    except FieldError as exc:
        raise _err(source, f"{section}.{exc.key}", f"{exc.value!r} {exc.problem}") from None
    except (TypeError, ValueError) as exc:
        raise _err(source, section, str(exc)) from None


def replace(obj: Any, **changes: Any) -> Any:
    """dataclasses.replace, re-exported so callers need not import dataclasses."""
    return dataclasses.replace(obj, **changes)


def to_dict(obj: Any) -> Any:
    """A JSON-ready view of a (nested) config dataclass."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {str(k): to_dict(v) for k, v in obj.items()}
    if isinstance(obj, tuple | list):
        return [to_dict(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    return obj


__all__ = [
    "Approach",
    "ConfigError",
    "FieldError",
    "Interrupted",
    "Terminated",
    "require",
    "Scenario",
    "VehicleType",
    "apply_overrides",
    "dataclass_from_table",
    "load_profile",
    "load_scenario",
    "load_toml",
    "parse_scenario",
    "scenario_names",
    "to_dict",
]
