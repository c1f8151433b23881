"""Stepping several systems together: each `SwimRequest` (a PikeSystem, a number of
steps, whether to record them) in one call of the compiled kernel where every system can
take it (a batched env's N fish), else one system after the other; and their measured
windows' metrics (`MetricsRequest`) in one vectorised pass.

The same steps as each system's own `run(steps=..., record=...)`, bit for bit: the C
kernel runs each system's stretch exactly as its master's `step` would, and the masters'
bookkeeping (inputs flushed, counters, end of a run) is theirs (`Master.stretch_begin`,
`Master.stretch_end`).  A system with a hook due inside its stretch (a disturbance sets
the current every step) or without the compiled kernel runs on its own.  With
`threads` > 1 the batched fish are split into that many shares, each stepped by one C
call on its own thread: ctypes releases the GIL, and the project's FMUs hold no global
state, so their instances on different threads do not interfere (`project_fmus_only`:
a user's FMU may not be written so, FMI 2.0 does not require it); the results are the
same as on one thread.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any, Generator, Sequence

import numpy as np

from .. import paths
from .fish import PikeSystem, Swim, metrics_of_windows, recorded_swim
from .hooks import next_stop
from .native_kernel import CHUNK, RfFailure, step_systems


@dataclass(frozen=True)
class SwimRequest:
    """`system.run(steps=steps, record=record)`, to be done with others."""

    system: PikeSystem
    steps: int
    record: bool = True


@dataclass(frozen=True, eq=False)
class MetricsRequest:
    """`system.window_metrics(t, rows, imu_distance)`, to be computed with others'
    (`fish.metrics_of_windows`: one pass for all)."""

    system: PikeSystem
    t: np.ndarray
    rows: np.ndarray
    imu_distance: float


def _answer(request):
    if isinstance(request, MetricsRequest):
        return request.system.window_metrics(request.t, request.rows, request.imu_distance)
    return request.system.run(steps=request.steps, record=request.record)


def _batchable(r: SwimRequest) -> bool:
    m = r.system.master
    return m.native_kernel is not None and r.steps > 0 and \
        next_stop(m._hooks, m.step_index, m.step_index + r.steps) == m.step_index + r.steps


def project_fmus_only(systems: Sequence[PikeSystem]) -> bool:
    """Whether every FMU of these systems is one this project built (in `paths.fmu_dir()`):
    those keep no global state, so that their instances may step on different threads;
    an FMU of a user's may not be written so (FMI 2.0 does not require it)."""
    home = paths.fmu_dir().resolve()
    return all(f.path.resolve().is_relative_to(home) for s in systems for f in s.master.fmus)


def _step_in_threads(kernels: list, stretches: list, threads: int) -> tuple[list, BaseException | None]:
    """`step_systems` of the stretches split into `threads` shares, each share's C call
    on its own thread (ctypes releases the GIL).  The calls always run to their end; the
    failure records are written into arrays allocated before any call, so that they are
    whole whatever is raised meanwhile.  Returns them (in the stretches' order) and the
    exception to raise once the masters have counted their steps (a Ctrl-C, or a
    thread's), or None."""
    threads = max(1, min(threads, len(kernels)))
    shares = [list(range(i, len(kernels), threads)) for i in range(threads)]
    records = [(RfFailure * len(share))() for share in shares]
    raised: list[BaseException | None] = [None] * threads

    def work(j: int) -> None:
        try:
            step_systems([kernels[i] for i in shares[j]], [stretches[i] for i in shares[j]], records[j])
        except BaseException as e:  # noqa: BLE001 - handed to the caller
            raised[j] = e
    workers = [threading.Thread(target=work, args=(j,)) for j in range(1, threads)]
    interrupt: BaseException | None = None
    try:
        for w in workers:
            w.start()
        work(0)
    except BaseException as e:  # a Ctrl-C here: the threads started still run
        interrupt = e
    for w in workers:
        while w.is_alive():
            try:
                w.join()
            except BaseException as e:  # the threads write into the masters' signals and records
                interrupt = interrupt or e
    failures: list = [None] * len(kernels)
    for share, record in zip(shares, records):
        for n, i in enumerate(share):
            failures[i] = record[n]
    return failures, interrupt or next((e for e in raised if e is not None), None)


def run_requests(requests: Sequence[SwimRequest], threads: int = 1) -> list[Swim | None]:
    """Each request done; the compiled ones (two or more) together, in rounds of at most
    `CHUNK` steps each, one kernel call per round (one per thread with `threads` > 1).
    A Ctrl-C or an FMU's failure is raised after the round: every master has then counted
    the steps its FMUs took (a failed one is cut off as its own `step` leaves it)."""
    together = [i for i, r in enumerate(requests) if _batchable(r)]
    if len(together) < 2:
        together = []
    out: list[Swim | None] = [None] * len(requests)
    for i, r in enumerate(requests):
        if i not in together:
            out[i] = r.system.run(steps=r.steps, record=r.record)
    masters = {i: requests[i].system.master for i in together}
    rows = {i: np.empty((requests[i].steps, len(m.signals))) if requests[i].record else None
            for i, m in masters.items()}
    k0s = {i: m.step_index for i, m in masters.items()}
    done = dict.fromkeys(together, 0)
    active = list(together)
    while active:
        chunk = {i: min(CHUNK, requests[i].steps - done[i]) for i in active}
        part = {i: rows[i][done[i]:done[i] + chunk[i]] if rows[i] is not None else None for i in active}
        stretches = [masters[i].stretch_begin(chunk[i], part[i]) for i in active]
        failures, interrupt = _step_in_threads([masters[i].native_kernel for i in active], stretches, threads)
        errors = []
        for i, failure in zip(list(active), failures):
            try:
                n = masters[i].stretch_end(chunk[i], part[i], failure)
            except BaseException as e:  # noqa: BLE001 - the others are counted first
                errors.append(e)
                n = 0
            done[i] += n
            if n < chunk[i] or done[i] == requests[i].steps:
                active.remove(i)
        if interrupt is not None:
            raise interrupt
        if errors:
            raise errors[0]
    for i, m in masters.items():
        if rows[i] is not None:
            out[i] = recorded_swim(m, k0s[i], rows[i][:done[i]])
    return out


def drive(gen: Generator[SwimRequest | MetricsRequest, Any, Any]) -> Any:
    """Run a generator of swim and metrics requests alone (each a system's own run or
    window_metrics); returns its value."""
    try:
        request = next(gen)
        while True:
            request = gen.send(_answer(request))
    except StopIteration as stop:
        return stop.value


def drive_together(gens: Sequence[Generator[SwimRequest | MetricsRequest, Any, Any]], threads: int = 1) -> list[Any]:
    """Run generators of requests in lockstep: each round's swims through `run_requests`
    (on `threads` threads), its measured windows through one `metrics_of_windows`;
    returns their values in order."""
    values: list[Any] = [None] * len(gens)
    pending: dict[int, SwimRequest] = {}

    def advance(i: int, sent: Any, first: bool = False) -> None:
        try:
            pending[i] = next(gens[i]) if first else gens[i].send(sent)
        except StopIteration as stop:
            pending.pop(i, None)
            values[i] = stop.value

    for i in range(len(gens)):
        advance(i, None, first=True)
    while pending:
        swims = sorted(i for i, r in pending.items() if isinstance(r, SwimRequest))
        windows = sorted(i for i, r in pending.items() if isinstance(r, MetricsRequest))
        results = dict(zip(swims, run_requests([pending[i] for i in swims], threads)))
        results.update(zip(windows, metrics_of_windows([(pending[i].system, pending[i].t, pending[i].rows,
                                                         pending[i].imu_distance) for i in windows])))
        for i in sorted(results):
            advance(i, results[i])
    return values
