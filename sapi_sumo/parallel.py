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
may run on another machine: its result, not a file, is what comes back. Ctrl-C or SIGTERM
stops every running task and re-raises: on a cluster by cancelling them (force); on the local
instance this module started by shutting it down, which ends its workers (a forced cancel
racing a task's reply can abort Ray's core worker, "Tried to complete task that was not
pending", and the process would exit 1 instead of 130/143).
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import shutil
import signal
import socket
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from multiprocessing.connection import Connection, wait
from types import ModuleType
from typing import Any

from sapi_sumo.config import ConfigError, Terminated, user_os_error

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
        yield from _run_on_ray(fn, tasks, workers, ray_address)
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


# --------------------------------------------------------------------------------------------
# Ray


def check_backend(backend: str, ray_address: str | None = None) -> None:
    """A known backend whose engine is installed and, for Ray, a cluster address (given, or
    RAY_ADDRESS) where something listens; otherwise a one-line ConfigError."""
    if backend not in BACKENDS:
        raise ConfigError(f"--backend: {backend!r} must be one of {', '.join(BACKENDS)}")
    if backend == "ray":
        _import_ray()
        if ray_address:
            _check_reachable(ray_address, "--ray-address")
        elif os.environ.get("RAY_ADDRESS"):
            _check_reachable(os.environ["RAY_ADDRESS"], "RAY_ADDRESS")


def _check_reachable(address: str, key: str) -> None:
    """Fail at once on a host:port nobody listens at (ray.init would retry for minutes)."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit():
        return  # "auto", "local" or another form that Ray resolves itself
    try:
        with socket.create_connection((host, int(port)), timeout=5.0):
            pass
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ConfigError(f"{key}: no Ray cluster answers at {address} ({reason})") from None


def _import_ray() -> ModuleType:
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no usage report from a tool run
    try:
        import ray
    except ImportError:
        raise ConfigError(f"--backend ray: Ray is not installed; {RAY_INSTALL}") from None
    return ray


def _run_on_ray(
    fn: Callable[[Any], Any], tasks: Sequence[Any], workers: int | None, address: str | None
) -> Iterator[tuple[int, Any]]:
    ray = _import_ray()
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    started, scratch = _start_ray(ray, address, workers)
    signalled: list[int] = []

    def on_sigterm(signum: int, _frame: object) -> None:
        signalled.append(signum)
        raise Terminated("terminated (SIGTERM)")

    main_thread = threading.current_thread() is threading.main_thread()
    if main_thread:
        signal.signal(signal.SIGTERM, on_sigterm)  # after ray.init, which installs its own
    remote = ray.remote(num_cpus=1)(fn)
    queue = list(range(len(tasks)))[::-1]  # popped from the end: task order
    running: dict[Any, int] = {}
    limit = workers or len(tasks)
    try:
        while queue or running:
            while queue and len(running) < limit:
                index = queue.pop()
                running[remote.remote(tasks[index])] = index
            # a short timeout keeps the loop responsive to signals; while Ray blocks, an
            # exception from a signal handler reaches us as a plain KeyboardInterrupt
            done, _ = ray.wait(list(running), num_returns=1, timeout=0.5)
            for ref in done:
                index = running.pop(ref)
                yield index, _ray_result(ray, ref)
    except KeyboardInterrupt as exc:
        if signalled and not isinstance(exc, Terminated):
            raise Terminated("terminated (SIGTERM)") from None
        raise
    finally:
        for ref in running if not _LOCAL_RAY else ():  # a local Ray ends with its shutdown
            try:
                ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001 - a task that ended meanwhile; shutdown follows
                pass
        if started:
            _shutdown(ray)
        if main_thread:
            for signum, handler in handlers.items():
                signal.signal(signum, handler)
        if scratch:
            shutil.rmtree(scratch, ignore_errors=True)


@contextmanager
def ray_session(workers: int | None, address: str | None = None) -> Iterator[None]:
    """One Ray instance (or cluster connection) for several `run_tasks(..., backend="ray")`
    calls: each call inside finds Ray initialised and leaves it running, so a build of two
    passes (data/presize.py) pays Ray's start once; this shuts down what it started."""
    ray = _import_ray()
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    started, scratch = _start_ray(ray, address, workers)
    try:
        yield
    finally:
        if started:
            _shutdown(ray)
        if threading.current_thread() is threading.main_thread():
            for signum, handler in handlers.items():  # as they were before ray.init
                signal.signal(signum, handler)
        if scratch:
            shutil.rmtree(scratch, ignore_errors=True)


_LOCAL_RAY = False  # whether the Ray instance this process runs on is a local one it started


def _shutdown(ray: ModuleType) -> None:
    global _LOCAL_RAY
    _LOCAL_RAY = False
    ray.shutdown()


def _start_ray(ray: ModuleType, address: str | None, workers: int | None) -> tuple[bool, str]:
    """Join the cluster at `address` (or RAY_ADDRESS), else start a local instance with
    `workers` CPUs (default all cores) whose session files live in a short-lived folder.
    Returns (whether this call connected, that folder or "")."""
    if ray.is_initialized():
        return False, ""
    address = address or os.environ.get("RAY_ADDRESS") or None
    quiet = {"logging_level": logging.WARNING, "log_to_driver": False}
    scratch = ""
    try:
        if address:
            ray.init(address=address, **quiet)
        else:
            # a short path: Ray's sockets live there (AF_UNIX paths stop at 107 bytes)
            scratch = tempfile.mkdtemp(prefix="sapi-ray-", dir="/tmp")
            ray.init(
                address="local",
                num_cpus=workers or default_workers(),
                include_dashboard=False,
                _temp_dir=scratch,
                **quiet,
            )
    except (ConnectionError, RuntimeError, ValueError) as exc:
        if scratch:
            shutil.rmtree(scratch, ignore_errors=True)
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:200]
        where = f"--ray-address {address}" if address else "--backend ray"
        raise ConfigError(f"{where}: cannot start or join a Ray cluster ({first})") from None
    global _LOCAL_RAY
    _LOCAL_RAY = not address
    cpus = int(ray.cluster_resources().get("CPU", 0))
    log.info("Ray: %s with %d CPUs", f"cluster {address}" if address else "local", cpus)
    return True, scratch


def _ray_result(ray: ModuleType, ref: Any) -> Any:
    """The task's return value; its failure as the pool reports one."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as exc:
        cause = exc.cause
        if isinstance(cause, ConfigError):
            raise ConfigError(str(cause)) from None
        if isinstance(cause, OSError) and user_os_error(cause):
            raise OSError(cause.errno, cause.strerror, cause.filename) from None
        if isinstance(cause, KeyboardInterrupt):  # Ctrl-C reached the worker first
            raise KeyboardInterrupt() from None
        raise WorkerError(f"{type(cause).__name__}: {cause}", str(exc)) from None
    except ray.exceptions.RayError as exc:  # a worker or node lost after Ray's retries
        first = (str(exc).strip().splitlines() or [""])[0][:200]
        raise WorkerError(f"a Ray task failed: {type(exc).__name__}: {first}", str(exc)) from None


__all__ = [
    "BACKENDS",
    "RAY_INSTALL",
    "WorkerError",
    "check_backend",
    "check_workers",
    "default_workers",
    "exit_with_parent",
    "ray_session",
    "run_tasks",
]
