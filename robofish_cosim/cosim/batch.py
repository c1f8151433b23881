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
call on its own thread: ctypes releases the GIL, and the FMUs hold no global state, so
instances on different threads do not interfere (FMI 2.0 allows it for distinct
instances); the results are the same as on one thread.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any, Generator, Sequence

import numpy as np

from .fish import PikeSystem, Swim, metrics_of_windows
from .native_kernel import step_systems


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
    return m.native_kernel is not None and r.steps > 0 and not any(
        hk.next_step < m.step_index + r.steps for hk in m._hooks)


def _step_in_threads(kernels: list, stretches: list, threads: int) -> list:
    """`step_systems` of the stretches split into `threads` shares, each share's C call
    on its own thread (ctypes releases the GIL; the FMU instances share nothing)."""
    threads = max(1, min(threads, len(kernels)))
    if threads == 1:
        return step_systems(kernels, stretches)
    shares = [range(i, len(kernels), threads) for i in range(threads)]
    results: list = [None] * threads

    def work(j: int) -> None:
        results[j] = step_systems([kernels[i] for i in shares[j]], [stretches[i] for i in shares[j]])
    workers = [threading.Thread(target=work, args=(j,)) for j in range(1, threads)]
    for w in workers:
        w.start()
    try:
        work(0)
    finally:
        for w in workers:
            w.join()
    failures: list = [None] * len(kernels)
    for j, share in enumerate(shares):
        for i, f in zip(share, results[j]):
            failures[i] = f
    return failures


def run_requests(requests: Sequence[SwimRequest], threads: int = 1) -> list[Swim | None]:
    """Each request done; the compiled ones (two or more) in one kernel call (one per
    thread with `threads` > 1)."""
    together = [i for i, r in enumerate(requests) if _batchable(r)]
    if len(together) < 2:
        together = []
    out: list[Swim | None] = [None] * len(requests)
    for i, r in enumerate(requests):
        if i not in together:
            out[i] = r.system.run(steps=r.steps, record=r.record)
    if not together:
        return out
    masters = [requests[i].system.master for i in together]
    rows = [np.empty((requests[i].steps, len(m.signals))) if requests[i].record else None
            for i, m in zip(together, masters)]
    k0s = [m.step_index for m in masters]
    stretches = [m.stretch_begin(requests[i].steps, rec) for i, m, rec in zip(together, masters, rows)]
    failures = _step_in_threads([m.native_kernel for m in masters], stretches, threads)
    for i, m, rec, k0, failure in zip(together, masters, rows, k0s, failures):
        n = m.stretch_end(requests[i].steps, rec, failure)
        if rec is not None:
            t = m.start_time + (k0 + 1 + np.arange(n)) * m.step_size
            out[i] = Swim(t, rec[:n], m.signal_index)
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
