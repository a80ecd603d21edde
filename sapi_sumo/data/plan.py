"""Every simulation run of a dataset, with its split, before anything runs (deterministic).

Where the runs come from: the shipped scenarios; any network `net` (a `.net.xml[.gz]`, or an
OpenStreetMap `.osm`, imported with netconvert), whole or cropped to `crop_radius_m` around
each selected junction (sumo/citynet.py); or `members` members of a procedural `family`
(sumo/family.py). Networks a dataset makes (members, imports, crops) are built into
`DATA/networks/<name>/` by `prepare_networks`, once the folder is claimed.

Splits: `split_by = "run"` (the default): within every (scenario, density) the runs are
shuffled with the dataset seed and cut by `split_fractions` (60/20/20), so no vehicle, and
no overlapping window, reaches two splits. `split_by = "intersection"`: whole networks (a
member, a crop, a shipped network; crops that could share a junction go together) are
shuffled and cut by `split_fractions`, so validation and test hold intersections no model
trained on; `seen_test_runs` runs of each training network (per density) go to test as well,
for in-distribution numbers next to the held-out ones (`split_networks` says which is which).
"""

from __future__ import annotations

import random
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sapi_sumo.config import ConfigError, replace, to_dict
from sapi_sumo.data.config import DatasetConfig
from sapi_sumo.data.schema import SPLITS
from sapi_sumo.parallel import run_tasks
from sapi_sumo.sumo.behaviour_file import load_behaviour
from sapi_sumo.sumo.build import check_net_file, network_stem
from sapi_sumo.sumo.citynet import (
    SelectRule,
    crop_id,
    crop_junction_ids,
    crop_network,
    import_osm,
    is_osm,
    select_junctions,
)
from sapi_sumo.sumo.family import Member, load_family, member_scenario, sample_member
from sapi_sumo.sumo.family_net import build_member, member_net_path
from sapi_sumo.sumo.netreader import read_lane_graph
from sapi_sumo.sumo.runner import RunSpec
from sapi_sumo.sumo.scenario import Scenario, generic_scenario, load_scenario
from sapi_sumo.sumo.scenario import scenario_names as shipped_scenarios

NETWORKS = "networks"  # DATA/networks/<name>/: the networks a dataset builds


@dataclass(frozen=True)
class NetworkJob:
    """A network the dataset builds: a family member, an OSM import, or a crop."""

    kind: str  # member | import | crop
    out: Path  # the .net.xml to write
    member: Member | None = None
    source: str = ""  # import: the .osm; crop: the network cropped
    junction: Any = None  # crop: the sumo.intersections.Intersection at the centre
    radius_m: float = 0.0
    options: tuple[str, ...] = ()  # member: the behaviour's netconvert options

    def build(self) -> Path:
        if self.kind == "member":
            assert self.member is not None
            return build_member(self.member, self.out.parent, self.options)
        if self.kind == "import":  # deterministic: built once
            return self.out if self.out.is_file() else import_osm(Path(self.source), self.out)
        return crop_network(Path(self.source), self.junction, self.radius_m, self.out)


@dataclass(frozen=True)
class Task:
    scenario: Scenario
    density: str
    run_index: int
    split: str
    root: Path
    config: DatasetConfig
    network_job: NetworkJob | None = None  # None: a shipped or given network
    group: str = ""  # split_by intersection: networks of one group share a split

    @property
    def spec(self) -> RunSpec:
        spec = RunSpec(self.scenario, self.density, self.run_index, self.root)
        return replace(spec, out_dir=self.root / "tracks" / spec.run_id)

    @property
    def shard_path(self) -> Path:
        return self.root / self.split / f"{self.spec.run_id}.parquet"

    @property
    def network(self) -> str:
        return network_stem(self.scenario.network)


def plan(config: DatasetConfig, root: Path) -> list[Task]:
    """Every run of the dataset with its split (deterministic in the config)."""
    sources = _sources(config, Path(root))
    behaviour = load_behaviour(config.behaviour) if config.behaviour else None
    tasks = []
    for s, job, group in sources:
        s = replace(
            s,
            warmup_s=config.warmup_s,
            duration_s=config.duration_s,
            runs_per_density=config.runs_per_density,
            seed=s.seed + config.seed - 1,
            behaviour=behaviour or s.behaviour,
        )
        for density in config.densities:
            label, _factor = s.density_factor(density)
            order = list(range(config.runs_per_density))
            random.Random(f"{config.seed}/{s.name}/{label}").shuffle(order)
            for position, run_index in enumerate(order):
                split = _split_of(position, len(order), config.split_fractions)
                tasks.append(Task(s, density, run_index, split, root, config, job, group))
    if config.split_by == "intersection":
        tasks = _split_by_intersection(tasks, config)
    for split, fraction in zip(SPLITS, config.split_fractions, strict=True):
        if fraction > 0 and not any(t.split == split for t in tasks):
            what = (
                f"dataset.split_by: {len({t.group for t in tasks})} network group(s)"
                if config.split_by == "intersection"
                else f"dataset.runs_per_density: {config.runs_per_density} run(s) per "
                "(scenario, density)"
            )
            raise ConfigError(
                f"{what} leave split {split!r} empty with split_fractions "
                f"{list(config.split_fractions)}; use more, or set its fraction to 0"
            )
    return sorted(tasks, key=lambda t: t.spec.run_id)


Source = tuple[Scenario, "NetworkJob | None", str]  # scenario, the job building its net, group


def _sources(config: DatasetConfig, root: Path) -> list[Source]:
    """(scenario, the job that builds its network or None, split group) of every source."""
    if config.family:
        return _member_sources(config, root / NETWORKS)
    if config.net:
        return _net_sources(config, root / NETWORKS)
    names = shipped_scenarios() if list(config.scenarios) == ["all"] else list(config.scenarios)
    return [(s, None, s.network) for s in (load_scenario(n) for n in names)]


def _member_sources(config: DatasetConfig, nets: Path) -> list[Source]:
    family = load_family(config.family)
    behaviour = load_behaviour(config.behaviour) if config.behaviour else family.behaviour
    out: list[Source] = []
    for seed in range(config.first_member, config.first_member + config.members):
        member = sample_member(family, seed)
        path = member_net_path(nets / member.member_id, member)
        options = behaviour.netconvert_options()
        job = NetworkJob("member", path, member=member, options=options)
        out.append((member_scenario(member, path, behaviour), job, member.member_id))
    if not out:
        raise ConfigError(f"dataset.members: {config.members}: a family needs members >= 1")
    return out


def _osm_stem(path: Path) -> str:
    return network_stem(path.name.split(".osm")[0] + ".net.xml")


def _net_sources(config: DatasetConfig, nets: Path) -> list[Source]:
    """A whole network (an `.osm` imported first), or crops around its junctions."""
    net = Path(config.net)
    job: NetworkJob | None = None
    if is_osm(net):
        stem = _osm_stem(net)
        job = NetworkJob("import", nets / stem / f"{stem}.net.xml", source=str(net))
    else:
        check_net_file(net)
    built = job.out if job is not None else net
    if config.crop_radius_m <= 0:
        if config.junctions:
            raise ConfigError("dataset.junctions: a crop needs crop_radius_m > 0")
        return [(replace(generic_scenario(built), network=str(built)), job, network_stem(built))]
    with tempfile.TemporaryDirectory(prefix="sapi-osm-") as tmp:
        source = import_osm(net, Path(tmp) / built.name) if job is not None else net
        graph = read_lane_graph(source)
        rule = SelectRule(
            tuple(config.junctions),
            config.select_min_legs,
            config.select_control,
            config.select_max,
            config.crop_radius_m,
            config.seed,
        )
        picked = select_junctions(graph, rule)
        reach = {
            j.junction_id: crop_junction_ids(graph, j.x_m, j.y_m, config.crop_radius_m)
            for j in picked
        }
    groups = _overlap_groups(reach)
    out: list[Source] = []
    for j in picked:
        name = crop_id(network_stem(built), j.junction_id)
        path = nets / name / f"{name}.net.xml"
        crop = NetworkJob(
            "crop", path, source=str(built), junction=j, radius_m=config.crop_radius_m
        )
        scenario = replace(generic_scenario(path), name=name, network=str(path))
        out.append((scenario, crop, groups[j.junction_id]))
    return out


def _overlap_groups(reach: dict[str, set[str]]) -> dict[str, str]:
    """Crop centre -> the first centre of its group of crops that may share a junction."""
    ids = list(reach)
    group = {j: j for j in ids}

    def find(j: str) -> str:
        while group[j] != j:
            j = group[j]
        return j

    for a_index, a in enumerate(ids):
        for b in ids[a_index + 1 :]:
            if reach[a] & reach[b]:
                group[find(b)] = find(a)
    return {j: find(j) for j in ids}


def network_jobs(tasks: list[Task]) -> list[NetworkJob]:
    """Every network the tasks need built, each once: imports first (crops read them)."""
    jobs: dict[Path, NetworkJob] = {}
    for t in tasks:
        if t.network_job is not None:
            jobs.setdefault(t.network_job.out, t.network_job)
    return sorted(jobs.values(), key=lambda j: (j.kind != "import", str(j.out)))


def import_jobs(config: DatasetConfig, root: Path) -> list[NetworkJob]:
    """The OSM import a crop of an `.osm` needs before it (none otherwise)."""
    if not config.net or not is_osm(config.net):
        return []
    stem = _osm_stem(Path(config.net))
    return [NetworkJob("import", root / NETWORKS / stem / f"{stem}.net.xml", source=config.net)]


def _build(job: NetworkJob) -> str:
    return str(job.build())


def prepare_networks(tasks: list[Task], workers: int) -> int:
    """Build the networks the tasks need (members, imports, crops); returns how many."""
    config = tasks[0].config if tasks else None
    first = import_jobs(config, tasks[0].root) if config else []
    for job in first:
        job.build()
    jobs = [j for j in network_jobs(tasks) if j.out not in {f.out for f in first}]
    for _index, _path in run_tasks(_build, jobs, workers):
        pass
    return len(first) + len(jobs)


def _split_by_intersection(tasks: list[Task], config: DatasetConfig) -> list[Task]:
    """Whole network groups to splits; `seen_test_runs` runs of training networks to test."""
    groups = sorted({t.group for t in tasks})
    random.Random(f"{config.seed}/intersections").shuffle(groups)
    ends = np.cumsum(split_counts(len(groups), config.split_fractions))
    split_of = {
        g: SPLITS[int(np.searchsorted(ends, k, side="right"))] for k, g in enumerate(groups)
    }
    out = []
    for t in tasks:
        split = split_of[t.group]
        if split == "train":
            order = list(range(config.runs_per_density))
            label = t.scenario.density_factor(t.density)[0]
            random.Random(f"{config.seed}/{t.scenario.name}/{label}").shuffle(order)
            if order.index(t.run_index) >= config.runs_per_density - config.seen_test_runs:
                split = "test"
        out.append(replace(t, split=split))
    return out


def split_networks(tasks: list[Task]) -> dict[str, Any]:
    """What the manifest says about intersections: the networks of each split, and for
    split_by intersection which networks training saw (test runs of those are in-distribution)."""
    config = tasks[0].config
    by_split: dict[str, set[str]] = {s: set() for s in SPLITS}
    for t in tasks:
        by_split[t.split].add(t.network)
    out: dict[str, Any] = {"split_by": config.split_by}
    out["networks"] = {s: sorted(v) for s, v in by_split.items()}
    if config.split_by == "intersection":
        out["trained_on"] = sorted(by_split["train"])
        out["held_out"] = sorted((by_split["val"] | by_split["test"]) - by_split["train"])
    members = {
        t.network: to_dict(t.network_job.member)
        for t in tasks
        if t.network_job is not None and t.network_job.member is not None
    }
    if members:
        out["members"] = dict(sorted(members.items()))
    crops = {
        t.network: {
            "source": t.network_job.source,
            "junction": t.network_job.junction.junction_id,
            "radius_m": t.network_job.radius_m,
            "group": t.group,
        }
        for t in tasks
        if t.network_job is not None and t.network_job.kind == "crop"
    }
    if crops:
        out["crops"] = dict(sorted(crops.items()))
    return out


def behaviours(tasks: list[Task]) -> dict[str, Any]:
    """What the manifest says about behaviour: each preset's settings, by name, and the
    preset of every scenario (family members: of the whole family)."""
    presets = {t.scenario.behaviour.name: t.scenario.behaviour for t in tasks}
    by_scenario = {
        (
            t.network_job.member.family
            if t.network_job and t.network_job.member
            else t.scenario.name
        ): t.scenario.behaviour.name
        for t in tasks
    }
    return {
        "presets": {name: to_dict(b) for name, b in sorted(presets.items())},
        "scenarios": dict(sorted(by_scenario.items())),
    }


def split_counts(n_runs: int, fractions: tuple[float, ...]) -> list[int]:
    """Runs per split for `n_runs` runs: cumulative fractions rounded (5 runs at 60/20/20:
    3/1/1); a split with a positive fraction that would get no run takes one from the
    largest split while the runs allow it (3 runs: 1/1/1 instead of 2/0/1)."""
    cuts = [round(c) for c in np.cumsum(fractions) * n_runs]
    counts = [b - a for a, b in zip([0, *cuts[:-1]], cuts, strict=True)]
    counts[-1] += n_runs - sum(counts)
    for i, fraction in enumerate(fractions):
        if fraction > 0 and counts[i] == 0:
            donor = max(range(len(counts)), key=lambda j: counts[j])
            if counts[donor] > 1:
                counts[donor] -= 1
                counts[i] += 1
    return counts


def _split_of(position: int, n_runs: int, fractions: tuple[float, ...]) -> str:
    """Position in the shuffled runs of one (scenario, density) -> split."""
    ends = np.cumsum(split_counts(n_runs, fractions))
    for split, end in zip(SPLITS, ends, strict=True):
        if position < end:
            return split
    return SPLITS[-1]


__all__ = [
    "NETWORKS",
    "NetworkJob",
    "Task",
    "behaviours",
    "network_jobs",
    "plan",
    "prepare_networks",
    "split_counts",
    "split_networks",
]
