"""Tasks for machines that share no file system with the driver (the Ray backend).

A `ShippedTask` carries what a run reads from DATA besides the package: the bytes of its
network file when that is a file (a family member, a crop, an import, any `--net`: kilobytes;
a shipped network's name is built from the package on every machine), the rows its shard
keeps when the split sizes were decided first (presize.py), and the run's tracks files when
an earlier pass recorded them already. `scratch_task` unpacks it into a scratch folder of the
machine it runs on and yields the task rooted there; the run records the network paths as
planned, so the bytes equal the local backend's.
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from sapi_sumo.config import replace
from sapi_sumo.data.plan import Task
from sapi_sumo.sumo.build import names_a_file, network_copies


@dataclass(frozen=True)
class ShippedTask:
    """A task with the files it needs ({path: bytes}) and the rows its shard keeps."""

    task: Task
    networks: dict[str, bytes] = field(default_factory=dict)  # path as planned -> bytes
    keep: int | None = None  # rows the shard keeps (a trim decided before drawing)
    tracks: dict[str, bytes] = field(default_factory=dict)  # path relative to DATA -> bytes


def ship(
    task: Task, keep: int | None = None, tracks: dict[str, bytes] | None = None
) -> ShippedTask:
    """The task with its network file, when that is a file, and the given tracks files."""
    network = task.scenario.network
    networks = {network: Path(network).read_bytes()} if names_a_file(network) else {}
    return ShippedTask(task, networks, keep, dict(tracks or {}))


@contextmanager
def scratch_task(job: ShippedTask) -> Iterator[Task]:
    """The job's task rooted in a fresh scratch folder holding its files; the network paths
    it plans resolve to the shipped copies inside the block."""
    with tempfile.TemporaryDirectory(prefix="sapi-task-") as scratch:
        root = Path(scratch)
        copies = {}
        for index, (network, data) in enumerate(sorted(job.networks.items())):
            copy = root / "shipped-networks" / str(index) / Path(network).name
            copy.parent.mkdir(parents=True)
            copy.write_bytes(data)
            copies[network] = copy
        for rel, data in job.tracks.items():
            (root / rel).parent.mkdir(parents=True, exist_ok=True)
            (root / rel).write_bytes(data)
        with network_copies(copies):
            yield replace(job.task, root=root)


__all__ = ["ShippedTask", "scratch_task", "ship"]
