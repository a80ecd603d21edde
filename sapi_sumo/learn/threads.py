"""How many torch CPU threads a run uses when the config leaves it open (`num_threads = 0`).

torch's own default is the machine's core count: in a container or a CPU set that allows
fewer cores it oversubscribes them, and on a shared machine two threads that each wait for
the other's share of a busy core ran 2.7x slower per epoch than one. So the default is taken
from the cores this process may use (`os.sched_getaffinity`), split among the ranks torchrun
started on this machine, less the cores other work keeps busy (the 1-minute load average
above this process's own one), and never below one:

    threads = max(1, cores // local_ranks - round(max(0, load_1min - local_ranks)))

The choice and its reason go into the log and the run summary; `train.num_threads = N`
fixes it (Table I does: the thread count changes floating-point sums, README).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ThreadChoice:
    """The torch thread count of a run and why: "set" (train.num_threads) or "chosen"."""

    threads: int
    reason: str


def usable_cores() -> int:
    """CPU cores this process may run on (its affinity mask; all cores where there is none)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def choose_threads(
    requested: int = 0,
    *,
    local_ranks: int | None = None,
    cores: int | None = None,
    load_1min: float | None = None,
) -> ThreadChoice:
    """The thread count for `requested` (0 = choose; see the module docstring).

    local_ranks: processes of this run on this machine (default LOCAL_WORLD_SIZE, else 1);
    cores and load_1min default to this machine's (given here only by tests).
    """
    if requested > 0:
        return ThreadChoice(requested, f"train.num_threads = {requested}")
    ranks = local_ranks or int(os.environ.get("LOCAL_WORLD_SIZE", "1") or 1)
    cores = cores if cores is not None else usable_cores()
    load = load_1min if load_1min is not None else os.getloadavg()[0]
    share = max(1, cores // max(1, ranks))
    busy = round(max(0.0, load - ranks))
    threads = max(1, share - busy)
    reason = (
        f"{cores} usable core(s), {ranks} process(es) of this run, "
        f"load average {load:.1f}: {threads}"
    )
    return ThreadChoice(threads, reason)


def use_threads(requested: int = 0) -> ThreadChoice:
    """Set torch's CPU thread count to `choose_threads(requested)`; logs the choice."""
    import torch

    choice = choose_threads(requested)
    torch.set_num_threads(choice.threads)
    log.info("torch CPU threads: %s", choice.reason)
    return choice


__all__ = ["ThreadChoice", "choose_threads", "usable_cores", "use_threads"]
