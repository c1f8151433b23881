"""One execution layer for everything that runs many independent jobs (sweep points, seeds
of a training study, a PSO swarm's evaluations): map a picklable function over a list of
picklable jobs, serially, on local worker processes or on Ray.

    for done in run_jobs(fn, jobs, Executor.local(2)):    # or Executor.serial(), Executor.ray(address)
        done.index, done.result, done.error                # in the order the jobs finish

Local workers are processes started with "spawn" (a clean interpreter: no FMU handle,
lock or thread inherited from the parent) in a process group of their own, so that a
Ctrl-C at the terminal reaches only the parent, which decides: the first one stops
handing out jobs and waits for those running (their results are kept), a second one (or
SIGTERM) stops at once.  A worker dies with its parent (worker_process.py says how).  Ray
(optional: `pip install 'robofish-cosim[ray]'`) runs the same function as Ray tasks, on a
local Ray started for the run (on 127.0.0.1 only, ray_setup.py) or on an existing cluster
(`address`); at most four times as many tasks as CPUs are in flight, so an interrupt loses
little.

FMUs are never pickled: a job carries data (a scenario as a dict, a seed), and the
function builds what it needs inside its worker, reusing it across the jobs that worker
runs with `worker_resource(key, build)` (e.g. one PikeSystem per system configuration).
A job that raises gives a `Done` with `error` (type, message) and `traceback`; the others
go on.
"""
from __future__ import annotations

import contextlib
import multiprocessing
import os
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Sequence

from .interrupts import SigintGuard
from .ray_setup import check_ray_address, local_ray, require_ray, single_node_ray_environment
from .worker_process import Done, call_job, init_worker, close_worker_resources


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
                                             initializer=init_worker, initargs=(os.getpid(),))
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
            self._remote = ray.remote(num_cpus=1, max_retries=0)(call_job)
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
                    pending[pool.submit(call_job, fn, jobs[next_job], next_job)] = next_job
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
            done = call_job(fn, job, i)
        yield done
