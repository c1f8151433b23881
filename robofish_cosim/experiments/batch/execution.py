"""One execution layer for everything that runs many independent jobs (sweep points, seeds
of a training study, a PSO swarm's evaluations): map a picklable function over a list of
picklable jobs, serially, on local worker processes or on Ray.

    for done in run_jobs(fn, jobs, Executor.local(2)):    # or Executor.serial(), Executor.ray(address)
        done.index, done.result, done.error                # in the order the jobs finish

Local workers are processes started with "spawn" (a clean interpreter: no FMU handle,
lock or thread inherited from the parent) in a process group of their own, so that a
Ctrl-C at the terminal reaches only the parent, which decides: the first one stops
handing out jobs and waits for those running (their results are kept), a second one (or
SIGTERM) stops at once.  A worker dies with its parent, even one killed with SIGKILL (which
gives the parent no chance to end them): on Linux the kernel sends it SIGKILL when the
parent ends (prctl PR_SET_PDEATHSIG), elsewhere a thread of the worker watches the
parent's pid and ends the worker once it has changed.  Ray (optional: `pip install 'robofish-cosim[ray]'`) runs the same
function as Ray tasks, on a local Ray started for the run or on an existing cluster
(`address`); at most four times as many tasks as CPUs are in flight, so an interrupt loses
little.  A local Ray listens on 127.0.0.1 only (`local_ray`: Ray turns a node address of
127.0.0.1 into the machine's network address unless told it is a single-node Ray) and
authenticates with a token of this process's own (Ray's token authentication, without
writing ~/.ray/auth_token).

FMUs are never pickled: a job carries data (a scenario as a dict, a seed), and the
function builds what it needs inside its worker, reusing it across the jobs that worker
runs with `worker_resource(key, build)` (e.g. one PikeSystem per system configuration).
A job that raises gives a `Done` with `error` (type, message) and `traceback`; the others
go on.
"""
from __future__ import annotations

import atexit
import contextlib
import multiprocessing
import os
import secrets
import signal
import sys
import threading
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any, Callable, Hashable, Iterator, Sequence

from ...errors import InputError
from ..single_run.interrupts import SigintGuard

RAY_MISSING = ("--ray: Ray is not installed in this Python environment ({python}); install the optional "
               "extra with `pip install 'robofish-cosim[ray]'` (or `pip install ray`), or run without --ray "
               "(local worker processes)")


@dataclass(frozen=True)
class Executor:
    """Where jobs run: "serial" (this process), "local" (`workers` processes) or "ray"
    (`address`: None starts a local Ray with `workers` CPUs; "auto" or "host:port" joins a
    running cluster, which brings its own CPUs)."""

    kind: str = "serial"
    workers: int = 1
    address: str | None = None

    @classmethod
    def serial(cls) -> "Executor":
        return cls("serial", 1)

    @classmethod
    def local(cls, workers: int | None = None) -> "Executor":
        n = workers if workers is not None else default_workers()
        return cls("serial", 1) if n <= 1 else cls("local", n)

    @classmethod
    def ray(cls, address: str | None = None, workers: int | None = None) -> "Executor":
        return cls("ray", workers if workers is not None else default_workers(), address)

    def describe(self) -> str:
        if self.kind == "ray":
            return f"Ray ({'a local Ray with ' + str(self.workers) + ' CPUs' if self.address is None else self.address})"
        return "serial (this process)" if self.kind == "serial" else f"{self.workers} local worker processes"


def default_workers() -> int:
    """The CPUs this process may use (its affinity mask where the OS has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def executor_for(workers: int | None, ray: str | None) -> Executor:
    """--workers N / --ray [ADDRESS] ("local": a Ray started for the run) as an Executor;
    InputError if Ray is asked for and not installed."""
    if ray is not None:
        require_ray()
        if ray != "local":
            check_ray_address(ray)
        return Executor.ray(None if ray == "local" else ray, workers)
    return Executor.local(workers)


def check_ray_address(address: str, timeout: float = 5.0) -> None:
    """InputError unless something accepts a TCP connection at --ray's HOST:PORT within
    `timeout` s (ray.init would otherwise retry a dead address for minutes).  "auto" and
    "ray://..." addresses are left to Ray."""
    import socket
    if address == "auto" or "://" in address:
        return
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise InputError(f"--ray {address!r}: expected 'auto' or a cluster's HOST:PORT (e.g. 10.0.0.5:6379)")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as e:
        raise InputError(f"--ray {address}: no Ray cluster answers there ({e.strerror or e}); start one with "
                         "`ray start --head` (docs/ray.md) or give its address") from None


#: Ray's token for the local Rays this process starts (one per process: Ray's driver keeps
#: the first token it reads); a token of the user's own (RAY_AUTH_TOKEN) is used instead.
_LOCAL_RAY_TOKEN = secrets.token_hex(32)
#: What makes Ray keep a node on 127.0.0.1: Ray reads it at import (ray_constants) and
#: then gives a node the localhost address instead of the machine's network address.
_SINGLE_NODE_VARIABLE = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


@contextlib.contextmanager
def single_node_ray_environment(ray):
    """While a local Ray runs: its processes (which inherit the environment; Ray starts
    workers as it needs them) and this driver take 127.0.0.1 as the node address and a
    token of this process's own."""
    saved = {k: os.environ.get(k) for k in (_SINGLE_NODE_VARIABLE, "RAY_AUTH_TOKEN")}
    os.environ[_SINGLE_NODE_VARIABLE] = "0"
    os.environ.setdefault("RAY_AUTH_TOKEN", _LOCAL_RAY_TOKEN)
    constants = getattr(getattr(ray, "_private", None), "ray_constants", None)
    had = getattr(constants, "ENABLE_RAY_CLUSTER", None)
    if had is not None:  # ray imported before the variable was set: tell this driver too
        constants.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        if had is not None:
            constants.ENABLE_RAY_CLUSTER = had
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def local_ray(ray, workers: int) -> None:
    """ray.init for a Ray of this run only (inside `single_node_ray_environment`, until
    ray.shutdown): `workers` CPUs, a small object store (jobs and results are small), no
    dashboard, every process on 127.0.0.1."""
    ray.init(num_cpus=workers, object_store_memory=80 * 1024 ** 2, include_dashboard=False,
             _node_ip_address="127.0.0.1", log_to_driver=False, configure_logging=False)


def require_ray():
    """The `ray` module, or InputError saying how to install it."""
    try:
        import ray
    except ImportError:
        import sys
        raise InputError(RAY_MISSING.format(python=sys.executable)) from None
    return ray


@dataclass
class Done:
    """A finished job: its position in the list, its result or its error."""

    index: int
    result: Any = None
    error: str | None = None
    traceback: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


# ---------------------------------------------------------------------- what a worker keeps

_RESOURCES: dict[Hashable, Any] = {}  # this process's reusable objects (one worker's systems)


def worker_resource(key: Hashable, build: Callable[[], Any], limit: int = 4) -> Any:
    """The object this process built for `key`, or `build()` kept for the next jobs (at most
    `limit` kept: the oldest is closed when a new one comes).  Objects with a `close()` are
    closed at exit."""
    if key in _RESOURCES:
        return _RESOURCES[key]
    while len(_RESOURCES) >= limit:
        _close(_RESOURCES.pop(next(iter(_RESOURCES))))
    _RESOURCES[key] = obj = build()
    return obj


def drop_worker_resource(key: Hashable) -> None:
    """Close and forget `key`'s object (after a job left it in a state not worth reusing)."""
    if key in _RESOURCES:
        _close(_RESOURCES.pop(key))


def _close(obj) -> None:
    close = getattr(obj, "close", None)
    if close is not None:
        try:
            close()
        except Exception:
            pass


@atexit.register
def _close_all() -> None:
    while _RESOURCES:
        _close(_RESOURCES.pop(next(iter(_RESOURCES))))


def close_worker_resources(hold: float) -> int:
    """Close what this worker keeps (its FMUs and their extracted folders) after `hold`
    seconds (so that one such job lands on each worker); the number closed.  Ray ends its
    workers without running their atexit hooks, so `Workers.close` sends this first."""
    import time
    time.sleep(hold)
    n = len(_RESOURCES)
    _close_all()
    return n


def worker_identity(hold: float = 0.0) -> dict:
    """Where a job ran: host, process id and, on Ray, the node's id (a job function for
    checks); `hold`: seconds to keep the worker busy first (so that jobs spread out)."""
    import socket
    import time
    time.sleep(hold)
    node = None
    try:
        import ray
        if ray.is_initialized():
            node = ray.get_runtime_context().get_node_id()
    except ImportError:
        pass
    return {"host": socket.gethostname(), "pid": os.getpid(), "ray_node": node}


def _call(fn: Callable, job: Any, index: int) -> Done:
    """`fn(job)` as a Done (runs in the worker)."""
    try:
        return Done(index, fn(job))
    except Exception as e:
        return Done(index, error=f"{type(e).__name__}: {e}", traceback=traceback.format_exc())


PARENT_WATCH_SECONDS = 0.5  # how often a worker without PR_SET_PDEATHSIG looks for its parent
_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _worker_init(parent: int | None = None) -> None:
    """A local worker: in a process group of its own (a terminal's Ctrl-C goes to the parent
    only), and ended when its parent `parent` (a pid) ends."""
    try:
        os.setpgrp()
    except (AttributeError, OSError):
        pass
    if parent is not None:
        die_with_parent(parent)


def die_with_parent(parent: int) -> None:
    """End this process when the process `parent` ends (the module docstring says how)."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes
            libc = ctypes.CDLL(None, use_errno=True)
            if libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0:
                if os.getppid() != parent:  # the parent ended before the prctl call
                    os._exit(1)
                return
        except (OSError, AttributeError):
            pass
    threading.Thread(target=_watch_parent, args=(parent,), name="parent-watch", daemon=True).start()


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(PARENT_WATCH_SECONDS)
    os._exit(1)


# ---------------------------------------------------------------------- running

class Workers:
    """An executor's workers kept for several batches of jobs (a PSO's iterations): the
    local process pool or the Ray connection is opened on entry and closed on exit.

        with Workers(Executor.local(2)) as w:
            for batch in ...:
                values = w.map(fn, batch)
    """

    def __init__(self, executor: Executor = Executor()):
        self.executor = executor
        self._pool: ProcessPoolExecutor | None = None
        self._ray = None
        self._ray_started = False
        self._local_ray_env: contextlib.ExitStack | None = None  # single_node_ray_environment while a local Ray runs
        self._remote = None

    def describe(self) -> str:
        return self.executor.describe()

    def __enter__(self) -> "Workers":
        ex = self.executor
        if ex.kind == "local":
            self._pool = ProcessPoolExecutor(max_workers=ex.workers, mp_context=multiprocessing.get_context("spawn"),
                                             initializer=_worker_init, initargs=(os.getpid(),))
        elif ex.kind == "ray":
            ray = self._ray = require_ray()
            if not ray.is_initialized():
                if ex.address is None:
                    self._local_ray_env = contextlib.ExitStack()
                    self._local_ray_env.enter_context(single_node_ray_environment(ray))
                    try:
                        local_ray(ray, ex.workers)
                    except BaseException:
                        self._local_ray_env.close()
                        raise
                else:
                    ray.init(address=ex.address, include_dashboard=False, log_to_driver=False,
                             configure_logging=False)
                self._ray_started = True
            self._remote = ray.remote(num_cpus=1, max_retries=0)(_call)
        elif ex.kind != "serial":
            raise ValueError(f"executor kind {ex.kind!r}: expected serial, local or ray")
        return self

    def __exit__(self, *exc) -> None:
        self.close(wait=exc[0] is None)

    def close(self, wait: bool = True) -> None:
        if self._pool is not None:
            if not wait:  # interrupted or failed: the workers are ended, what they were running is lost
                for p in list((getattr(self._pool, "_processes", None) or {}).values()):
                    p.terminate()
            self._pool.shutdown(wait=wait, cancel_futures=True)
            self._pool = None
        if self._ray is not None and self._remote is not None and wait:
            # Ray ends its workers without their atexit hooks: close what they keep first
            close = self._ray.remote(num_cpus=1, max_retries=0)(close_worker_resources)
            try:
                self._ray.get([close.remote(0.2) for _ in range(self.executor.workers)], timeout=60)
            except Exception:
                pass  # a worker that cannot be reached keeps its folders; nothing else depends on it
            self._remote = None
        if self._ray_started:
            self._ray.shutdown()
            self._ray_started = False
        if self._local_ray_env is not None:
            self._local_ray_env.close()
            self._local_ray_env = None

    def run(self, fn: Callable[[Any], Any], jobs: Sequence[Any], sigint: SigintGuard | None = None) -> Iterator[Done]:
        """`fn(job)` for every job, yielded as each finishes (see run_jobs)."""
        own = sigint is None
        guard = SigintGuard().install() if own else sigint
        try:
            if self._pool is not None:
                yield from self._local(fn, jobs, guard)
            elif self._remote is not None:
                yield from self._on_ray(fn, jobs, guard)
            else:
                yield from _serial(fn, jobs, guard)
        finally:
            if own:
                guard.uninstall()

    def map(self, fn: Callable[[Any], Any], jobs: Sequence[Any]) -> list[Any]:
        """The results of `fn` over `jobs` in their order; the first job that failed raises
        RuntimeError with its error and traceback (for callers that need every result)."""
        results: list[Any] = [None] * len(jobs)
        for done in self.run(fn, jobs):
            if not done.ok:
                raise RuntimeError(f"job {done.index} failed: {done.error}\n{done.traceback}")
            results[done.index] = done.result
        return results

    def _local(self, fn, jobs, guard: SigintGuard) -> Iterator[Done]:
        pool, window = self._pool, 4 * self.executor.workers
        pending: dict[Future, int] = {}
        next_job = 0
        try:
            while True:
                while not guard.count and next_job < len(jobs) and len(pending) < window:
                    pending[pool.submit(_call, fn, jobs[next_job], next_job)] = next_job
                    next_job += 1
                if not pending:
                    break
                with guard.interruptible(2):
                    done, _ = wait(list(pending), timeout=0.2, return_when=FIRST_COMPLETED)
                for fut in done:
                    i = pending.pop(fut)
                    try:
                        result = fut.result()
                    except Exception as e:  # the worker died (killed, out of memory): this job failed
                        result = Done(i, error=f"{type(e).__name__}: {e} (the worker process running it ended)")
                    yield result
            if guard.count:
                raise KeyboardInterrupt
        except BaseException:
            self.close(wait=False)
            raise

    def _on_ray(self, fn, jobs, guard: SigintGuard) -> Iterator[Done]:
        ray = self._ray
        cpus = max(1, int(ray.cluster_resources().get("CPU", self.executor.workers)))
        fn_ref = ray.put(fn)
        pending: dict[Any, int] = {}
        next_job = 0
        try:
            while True:
                while not guard.count and next_job < len(jobs) and len(pending) < 4 * cpus:
                    pending[self._remote.remote(fn_ref, jobs[next_job], next_job)] = next_job
                    next_job += 1
                if not pending:
                    break
                with guard.interruptible(2):
                    ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.2)
                for ref in ready:
                    i = pending.pop(ref)
                    try:
                        result = ray.get(ref)
                    except Exception as e:  # the task's worker died
                        result = Done(i, error=f"{type(e).__name__}: {e}")
                    yield result
            if guard.count:
                raise KeyboardInterrupt
        except KeyboardInterrupt:
            for ref in pending:
                try:
                    ray.cancel(ref, force=True)
                except Exception:
                    pass
            raise


def run_jobs(fn: Callable[[Any], Any], jobs: Sequence[Any], executor: Executor = Executor(),
             sigint: SigintGuard | None = None) -> Iterator[Done]:
    """`fn(job)` for every job on `executor` (its workers started for these jobs), yielded
    as each finishes.  Ctrl-C (counted by `sigint`, installed here if not given): the first
    stops handing out jobs, the running ones finish and are yielded, then KeyboardInterrupt
    is raised; a second (or SIGTERM) raises at once.  `fn` must be importable by name (a
    module-level function) for the local and Ray executors."""
    if executor.kind == "local" and len(jobs) < executor.workers:
        executor = Executor.local(len(jobs))
    with Workers(executor if jobs else Executor.serial()) as w:
        yield from w.run(fn, jobs, sigint)


def map_jobs(fn: Callable[[Any], Any], jobs: Sequence[Any], executor: Executor = Executor()) -> list[Any]:
    """The results of `fn` over `jobs` in their order (Workers.map)."""
    with Workers(executor) as w:
        return w.map(fn, jobs)


def _serial(fn, jobs, guard: SigintGuard) -> Iterator[Done]:
    for i, job in enumerate(jobs):
        if guard.count:
            raise KeyboardInterrupt
        with guard.interruptible(2):  # a second Ctrl-C cuts the job short
            done = _call(fn, job, i)
        yield done
