"""`sapi-sumo simulate`: run scenarios at densities, write one tracks folder per run."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from tqdm import tqdm

from sapi_sumo.config import (
    ConfigError,
    Interrupted,
    Scenario,
    Terminated,
    load_scenario,
    replace,
    scenario_names,
)
from sapi_sumo.io import claim_folder
from sapi_sumo.parallel import check_workers
from sapi_sumo.sumo.networks import check_net_file, network_stem, resolve_network
from sapi_sumo.sumo.runner import TRACKS_FOLDER, RunSpec, run_many

log = logging.getLogger(__name__)


def scenarios_from_args(names: list[str] | None, net: str | None) -> list[Scenario]:
    """The scenarios a command acts on: named ones, all shipped ones, or one for `--net`."""
    if net:
        check_net_file(Path(net))
        return [generic_scenario(Path(net))]
    if not names or names == ["all"]:
        names = scenario_names()
    return [load_scenario(n) for n in names]


def generic_scenario(net_path: Path) -> Scenario:
    """A scenario for any network: the signalised scenario's timing, mix and density levels,
    with demand generated on the network's own fringe edges (see sumo/demand.py)."""
    base = load_scenario("four_leg_signalised")
    name = network_stem(net_path)
    return replace(
        base,
        name=name,
        network=str(net_path),
        approaches=(),
        source=str(net_path),
        source_vehicles_per_hour=base.mean_approach_vph(),
    )


def run_specs(
    scenarios: list[Scenario],
    densities: list[str] | None,
    runs: int | None,
    duration_s: float | None,
    out: Path,
) -> list[RunSpec]:
    specs = []
    for s in scenarios:
        if duration_s is not None:
            if duration_s <= 0:
                raise ConfigError(f"--duration-s: {duration_s} must be positive")
            s = replace(s, duration_s=duration_s)
        if runs is not None and runs <= 0:
            raise ConfigError(f"--runs: {runs} must be positive")
        for density in densities or list(s.densities):
            s.density_factor(density)  # validate before anything runs
            for k in range(runs or s.runs_per_density):
                spec = RunSpec(s, density, k, out)
                specs.append(replace(spec, out_dir=out / spec.run_id))
    return specs


def main(args: argparse.Namespace) -> int:
    specs = run_specs(
        scenarios_from_args(args.scenario, args.net),
        args.density,
        args.runs,
        args.duration_s,
        args.out,
    )
    workers = check_workers(args.workers)
    for network in sorted({s.scenario.network for s in specs}):
        resolve_network(network)  # a broken network fails before anything is written
    with claim_folder(args.out, TRACKS_FOLDER) as claim:
        bar = tqdm(total=len(specs), desc="simulate", unit="run")

        def done(result):
            bar.update(1)
            if not result.skipped:
                bar.set_postfix_str(
                    f"{result.run_id}: {result.vehicle_steps} veh-steps, {result.teleports} teleports"
                )

        try:
            results = run_many(specs, workers, overwrite=args.overwrite, on_done=done)
        except KeyboardInterrupt as exc:
            claim.remove_temp_files()
            finished = sum((args.out / s.run_id / "run.json").is_file() for s in specs)
            stop = Terminated if isinstance(exc, Terminated) else Interrupted
            raise stop(
                f"{args.out}: {finished} of {len(specs)} runs finished and kept; "
                "run the same command again to finish"
            ) from exc
        finally:
            bar.close()
    for r in results:
        state = (
            "kept (already finished)"
            if r.skipped
            else (
                f"{r.vehicle_steps} vehicle-steps, {r.teleports} teleports, {r.collisions} collisions, "
                f"{r.wall_s:.1f} s"
            )
        )
        log.info("%s: %s", r.run_id, state)
    log.info("tracks in %s", args.out)
    return 0
