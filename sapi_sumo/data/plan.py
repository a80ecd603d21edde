"""Every simulation run of a dataset, with its split, before anything runs (deterministic).

Splits are by simulation run: within every (scenario, density) the runs are shuffled with the
dataset seed and cut by `split_fractions` (60/20/20 by default), so no vehicle of one run, and
no overlapping window, reaches two splits.
"""

from __future__ import annotations

import random
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sapi_sumo.config import ConfigError, replace
from sapi_sumo.data.config import DatasetConfig
from sapi_sumo.data.schema import SPLITS
from sapi_sumo.sumo.build import check_net_file
from sapi_sumo.sumo.runner import RunSpec
from sapi_sumo.sumo.scenario import Scenario, generic_scenario, load_scenario
from sapi_sumo.sumo.scenario import scenario_names as shipped_scenarios


@dataclass(frozen=True)
class Task:
    scenario: Scenario
    density: str
    run_index: int
    split: str
    root: Path
    config: DatasetConfig

    @property
    def spec(self) -> RunSpec:
        spec = RunSpec(self.scenario, self.density, self.run_index, self.root)
        return replace(spec, out_dir=self.root / "tracks" / spec.run_id)

    @property
    def shard_path(self) -> Path:
        return self.root / self.split / f"{self.spec.run_id}.parquet"


def plan(config: DatasetConfig, root: Path) -> list[Task]:
    """Every run of the dataset with its split (deterministic in the config)."""
    if config.net:
        check_net_file(Path(config.net))
        scenarios = [generic_scenario(Path(config.net))]
    else:
        names = shipped_scenarios() if list(config.scenarios) == ["all"] else list(config.scenarios)
        scenarios = [load_scenario(n) for n in names]
    tasks = []
    for s in scenarios:
        s = replace(
            s,
            warmup_s=config.warmup_s,
            duration_s=config.duration_s,
            runs_per_density=config.runs_per_density,
            seed=s.seed + config.seed - 1,
        )
        for density in config.densities:
            label, _factor = s.density_factor(density)
            order = list(range(config.runs_per_density))
            random.Random(f"{config.seed}/{s.name}/{label}").shuffle(order)
            for position, run_index in enumerate(order):
                tasks.append(
                    Task(
                        s, density, run_index, _split_of(position, len(order), config), root, config
                    )
                )
    for split, fraction in zip(SPLITS, config.split_fractions, strict=True):
        if fraction > 0 and not any(t.split == split for t in tasks):
            raise ConfigError(
                f"dataset.runs_per_density: {config.runs_per_density} run(s) per (scenario, "
                f"density) leave split {split!r} empty with split_fractions "
                f"{list(config.split_fractions)}; use more runs, or set its fraction to 0"
            )
    return sorted(tasks, key=lambda t: t.spec.run_id)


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


def _split_of(position: int, n_runs: int, config: DatasetConfig) -> str:
    """Position in the shuffled runs of one (scenario, density) -> split."""
    ends = np.cumsum(split_counts(n_runs, config.split_fractions))
    for split, end in zip(SPLITS, ends, strict=True):
        if position < end:
            return split
    return SPLITS[-1]


__all__ = ["Task", "plan", "split_counts"]
