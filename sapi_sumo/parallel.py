"""Run independent tasks in worker processes, and stop them all at once when asked to.

libsumo allows one simulation per process, so simulations run in separate processes: a pool
of `workers` spawned Python processes, each running one task at a time (a worker may run
several tasks one after another; every task starts and closes its own simulation).

Stopping, which `concurrent.futures` does not give:
- Ctrl-C or SIGTERM in the parent (workers ignore SIGINT): the parent terminates every
  worker at once and re-raises; queued tasks never start, finished results are kept by the
  caller (each task writes its own output atomically).
- The parent killed outright (kill -9): each worker notices within a second that its parent
  is gone (Linux's parent-death signal, plus a watchdog thread polling the parent PID) and
  exits.

    for index, result in run_tasks(build_shard, tasks, workers=2):
        ...  # results in completion order

`backend="ray"` runs the same tasks as Ray tasks instead (one CPU each), on the cluster named
by `ray_address` or RAY_ADDRESS, else on a local Ray instance started for this call and shut
down after it. Ray workers are reused between tasks, as the pool's are (every task starts
and closes its own simulation; a fresh process per task would cost about 0.7 s each). A task
may run on another machine: its result, not a file, is what comes back. The Ray side lives
in `ray_backend.py` (`check_backend`, `ray_session`).
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from multiprocessing.connection import Connection, wait
from typing import Any

from sapi_sumo.config import ConfigError, user_os_error

log = logging.getLogger(__name__)
BACKENDS = ("local", "ray")
RAY_INSTALL = "pip install 'sapi-sumo[cluster]'"


class WorkerError(RuntimeError):
    """A task failed in a worker with an error that is a bug, not bad input; `details` holds
    the worker's traceback."""

    def __init__(self, message: str, details: str = "") -> None:
        super().__init__(message)
        self.details = details


def default_workers() -> int:
    """CPU cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def check_workers(workers: int | None, key: str = "--workers") -> int:
    """A worker count from the user (None = all cores); fewer than 1 is a ConfigError."""
    if workers is None:
        return default_workers()
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"{key}: {workers!r} must be a whole number >= 1")
    return workers


def run_tasks(
    fn: Callable[[Any], Any],
    tasks: Sequence[Any],
    workers: int | None,
    *,
    backend: str = "local",
    ray_address: str | None = None,
) -> Iterator[tuple[int, Any]]:
    """Yield (task index, fn(task)) as tasks finish, using up to `workers` processes.

    `fn` must be a module-level function and tasks picklable. With one worker (or one task)
    the local backend runs everything in this process; `workers=None` means all cores. On
    Ray, `workers` is the CPU count of a local instance and caps the tasks in flight (None:
    all cores locally, the whole cluster when joining one). A ConfigError raised by a task
    is re-raised as is; any other error stops the run and raises WorkerError with the
    worker's traceback. An OSError that is the machine's, not a bug (a full disk, no
    permission: config.user_os_error), is re-raised as an OSError naming the errno and file.
    """
    if not tasks:
        return
    if backend == "ray":
        from sapi_sumo.ray_backend import run_on_ray

        yield from run_on_ray(fn, tasks, workers, ray_address)
        return
    workers = workers or default_workers()
    if workers <= 1 or len(tasks) == 1:
        for index, task in enumerate(tasks):
            yield index, fn(task)
        return
    yield from _Pool(min(workers, len(tasks))).run(fn, tasks)


class _Pool:
    def __init__(self, size: int) -> None:
        self.size = size

    def run(self, fn: Callable[[Any], Any], tasks: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        ctx = multiprocessing.get_context("spawn")
        workers: list[tuple[Any, Connection]] = []
        try:
            for _ in range(self.size):
                parent_end, child_end = ctx.Pipe()
                proc = ctx.Process(target=_worker_main, args=(child_end, os.getpid()), daemon=True)
                proc.start()
                child_end.close()
                workers.append((proc, parent_end))
            pending = list(range(len(tasks)))[::-1]  # popped from the end: task order
            busy: dict[Connection, int] = {}
            idle = [conn for _, conn in workers]
            while pending or busy:
                while idle and pending:
                    conn, index = idle.pop(), pending.pop()
                    conn.send((index, fn, tasks[index]))
                    busy[conn] = index
                sentinels = {proc.sentinel: proc for proc, _ in workers}
                ready = wait([*busy, *sentinels])
                for item in [r for r in ready if isinstance(r, Connection) and r in busy]:
                    index = busy.pop(item)
                    try:
                        status, payload = item.recv()
                    except (EOFError, OSError):
                        raise WorkerError("a worker process died while running a task") from None
                    if status == "ok":
                        idle.append(item)
                        yield index, payload
                    elif status == "config":
                        raise ConfigError(payload)
                    elif status == "os":  # a full disk, no permission: the user's to fix
                        raise OSError(*payload)
                    else:
                        message, details = payload
                        raise WorkerError(message, details)
                for sentinel in [r for r in ready if isinstance(r, int)]:
                    dead = sentinels.get(sentinel)
                    if dead is not None and not dead.is_alive():
                        raise WorkerError(f"a worker process exited (code {dead.exitcode})")
            for _, conn in workers:
                conn.send(None)
        finally:
            _stop(workers)


def _stop(workers: list[tuple[Any, Connection]]) -> None:
    """Terminate workers that are still running (SIGTERM, then SIGKILL after 3 s)."""
    for proc, conn in workers:
        conn.close()
        if proc.is_alive():
            proc.terminate()
    deadline = time.monotonic() + 3.0
    for proc, _ in workers:
        proc.join(max(0.0, deadline - time.monotonic()))
        if proc.is_alive():
            proc.kill()
            proc.join(1.0)


def _worker_main(conn: Connection, parent_pid: int) -> None:
    """A worker: run tasks received on `conn` until None arrives or the parent dies."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    exit_with_parent(parent_pid)
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        index, fn, task = message
        try:
            reply = ("ok", fn(task))
        except ConfigError as exc:
            reply = ("config", str(exc))
        except OSError as exc:
            reply = _os_error_reply(exc)
        except BaseException as exc:  # noqa: BLE001 - reported to the parent, which decides
            reply = ("error", (f"{type(exc).__name__}: {exc}", traceback.format_exc()))
        try:
            conn.send(reply)
        except (BrokenPipeError, OSError):
            return


def _os_error_reply(exc: OSError) -> tuple[str, Any]:
    """A worker's OS error for the parent: the machine's or user's (a full disk, ...) is
    re-raised there as the same OSError, reported in one line; any other is a bug."""
    if user_os_error(exc):
        return "os", (exc.errno, exc.strerror, exc.filename)
    return "error", (f"{type(exc).__name__}: {exc}", traceback.format_exc())


def exit_with_parent(parent_pid: int, poll_s: float = 0.5) -> None:
    """Make this process exit when `parent_pid` dies (kill -9 included)."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass

    def watch() -> None:
        while True:
            if os.getppid() != parent_pid:
                os._exit(1)
            time.sleep(poll_s)

    if os.getppid() != parent_pid:
        os._exit(1)
    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


__all__ = [
    "BACKENDS",
    "RAY_INSTALL",
    "WorkerError",
    "check_workers",
    "default_workers",
    "exit_with_parent",
    "run_tasks",
]
