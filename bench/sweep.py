"""A 64-point sweep of 3 s simulated each (calm water, 8 frequencies x 8 tail amplitudes):
serial vs 2 local worker processes vs Ray with 2 CPUs, side by side in one run, each
`--repeat` times taking turns (the best of each kept).  The local workers end to end (the
pool started for the sweep, as `robofish sweep --workers 2` does), and both executors with
their workers already up: the first sweep on them (each worker builds its system and reads
the FMUs on its first point) and a second one (the workers reuse their systems).  Also: what starting the workers
costs (a pool of 2 spawned processes; a local Ray), and the per-task overhead of each
executor on jobs that do nothing (`worker_identity`), from which BENCHMARKS.md works out
the scaling to a cluster.

The machine is shared, so every sweep also reads the scheduler's account of each process
that ran points (Linux /proc/<pid>/schedstat: the time it ran on a CPU and the time it was
runnable but waited for one) and the parent's own CPU time.  The "free CPUs" column is the
speed-up those figures imply were no other process competing: the serial run's CPU time
over the longest CPU time of one worker (or the parent's, if longer).  It is an estimate
from measured CPU times, not a measured wall time.

    python bench/sweep.py [--repeat 3] [--no-ray]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from robofish_cosim.experiments.execution.executor import Executor, Workers  # noqa: E402
from robofish_cosim.experiments.execution.worker_process import worker_identity  # noqa: E402
from robofish_cosim.experiments.batch.sweep import run_sweep  # noqa: E402
from robofish_cosim.experiments.batch.sweep_file import parse_sweep  # noqa: E402
from robofish_cosim.outputs import write_json  # noqa: E402
from robofish_cosim.paths import SCENARIO_DIR  # noqa: E402

SWEEP = {"name": "bench64", "scenario": str(SCENARIO_DIR / "calm.toml"), "method": "grid", "set": {"duration": 3.0},
         "axis": [{"key": "cpg.frequency", "range": [0.6, 2.0], "steps": 8},
                  {"key": "cpg.amplitudes_deg[3]", "range": [15.0, 40.0], "steps": 8}]}
NOOP_JOBS = 400


def schedstat(pids) -> dict[int, tuple[float, float]]:
    """Per process: (seconds run on a CPU, seconds runnable but waiting for one) so far; empty
    where /proc/<pid>/schedstat is not there (not Linux, the process gone)."""
    out = {}
    for pid in pids:
        try:
            run, wait, _ = (int(x) for x in Path(f"/proc/{pid}/schedstat").read_text().split())
        except (OSError, ValueError):
            continue
        out[pid] = (run * 1e-9, wait * 1e-9)
    return out


@dataclass
class Timing:
    wall: float            # the whole sweep, s
    points: float          # sum of the points' own run times (their summaries' wall_time), s
    parent_cpu: float      # this process's CPU time during the sweep, s
    run: dict[int, float]  # each process that ran points: CPU time during the sweep, s
    wait: dict[int, float]  # each such process: time waiting for a CPU during the sweep, s


def timed_sweep(executor, points_per_job: int = 1, pids=()) -> Timing:
    """One sweep into a fresh folder; `executor`: an Executor or open (warmed) Workers whose
    processes are `pids` (this process for the serial run)."""
    sw = parse_sweep(SWEEP, "bench")
    pids = tuple(pids) or (os.getpid(),)
    with tempfile.TemporaryDirectory() as d:
        before = schedstat(pids)
        c0, t0 = time.process_time(), time.perf_counter()
        state = run_sweep(sw, d, executor, plots=False, points_per_job=points_per_job)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        after = schedstat(pids)
        assert state["complete"] == 64, state
        points = sum(json.loads(line)["wall_time"] for line in (Path(d) / "points.jsonl").read_text().splitlines())
    common = before.keys() & after.keys()
    return Timing(wall, points, cpu, {p: after[p][0] - before[p][0] for p in common},
                  {p: after[p][1] - before[p][1] for p in common})


def started(executor: Executor) -> tuple[Workers, float, set[int]]:
    """Open workers, each having run a job (so that they are up): (the workers, seconds it
    took, their process ids)."""
    t0 = time.perf_counter()
    w = Workers(executor).__enter__()
    where = w.map(worker_identity, [0.2] * (2 * executor.workers))
    return w, time.perf_counter() - t0, {x["pid"] for x in where}


def per_job(workers: Workers, n: int = NOOP_JOBS) -> float:
    """Seconds per job for n jobs that do nothing on open workers (the executor's own cost per task)."""
    t0 = time.perf_counter()
    workers.map(worker_identity, [0.0] * n)
    return (time.perf_counter() - t0) / n


def record_write() -> float:
    """Seconds to write one point's record as a file of its own (write_json: atomic, synced)
    where the sweeps write: what a record cost before points.jsonl."""
    with tempfile.TemporaryDirectory() as d:
        run_sweep(parse_sweep({**SWEEP, "axis": [{"key": "cpg.frequency", "values": [1.0]}]}, "bench"), d,
                  Executor.serial(), plots=False)
        rec = json.loads((Path(d) / "points.jsonl").read_text().splitlines()[0])
        t0 = time.perf_counter()
        for i in range(100):
            write_json(Path(d) / f"r{i}.json", rec)
        return (time.perf_counter() - t0) / 100


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-ray", action="store_true")
    args = ap.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
          f"load average before: {os.getloadavg()}")
    rows: dict[str, list[Timing]] = {"serial": [], "local 2, end to end": [], "local 2, workers up, first sweep": [],
                                     "local 2, workers up, second sweep": [], "ray 2, workers up, first sweep": [],
                                     "ray 2, workers up, second sweep": [],
                                     "ray 2, workers up, 8 points per job": []}
    starts: dict[str, list[float]] = {"local 2": [], "ray 2": []}
    noop: dict[str, list[float]] = {"local 2": [], "ray 2": []}
    for _ in range(args.repeat):  # the executors take turns
        rows["serial"].append(timed_sweep(Executor.serial()))
        rows["local 2, end to end"].append(timed_sweep(Executor.local(2)))
        kinds = [("local 2", Executor.local(2))] + ([] if args.no_ray else [("ray 2", Executor.ray(workers=2))])
        for name, ex in kinds:
            w, t, pids = started(ex)
            try:
                starts[name].append(t)
                rows[f"{name}, workers up, first sweep"].append(timed_sweep(w, pids=pids))
                rows[f"{name}, workers up, second sweep"].append(timed_sweep(w, pids=pids))  # their systems built
                if name == "ray 2":
                    rows["ray 2, workers up, 8 points per job"].append(timed_sweep(w, points_per_job=8, pids=pids))
                noop[name].append(per_job(w))
            finally:
                w.__exit__(None, None, None)
    print(f"load average after: {os.getloadavg()}")
    best = {k: min(v, key=lambda t: t.wall) for k, v in rows.items() if v}
    serial = best["serial"]
    serial_run = sum(serial.run.values()) or serial.parent_cpu
    print(f"\n| executor | sweep of 64 points, wall time (s), best of {args.repeat} | per point (ms) | serial / this "
          "| CPU time of the processes running points (s) | their time waiting for a CPU (s) | parent's CPU time (s) "
          "| serial / this with free CPUs (estimate) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for k, t in best.items():
        if k == "local 2, end to end":  # its workers start and end inside the sweep: no account of them
            acct = " - | - | - | - "
        else:
            longest = max(max(t.run.values(), default=0.0), t.parent_cpu if k != "serial" else 0.0)
            acct = (f" {sum(t.run.values()):.3f} | {sum(t.wait.values()):.3f} | {t.parent_cpu:.3f} | "
                    f"{serial_run / longest:.2f} " if longest else " - | - | - | - ")
        print(f"| {k} | {t.wall:.3f} | {1000 * t.wall / 64:.1f} | {serial.wall / t.wall:.2f} |{acct}|")
    points = [t.points for t in rows["serial"]]
    print(f"\npoints' own run time (run_scenario in the worker), serial: {1000 * min(points) / 64:.1f} ms per point")
    print(f"writing one point's record as a synced file of its own ({tempfile.gettempdir()}), not done: "
          f"{1e3 * record_write():.2f} ms")
    for k, v in starts.items():
        if v:
            print(f"starting {k} (and a first job on each worker): {min(v):.3f} s; "
                  f"a job that does nothing: {1e3 * min(noop[k]):.3f} ms ({NOOP_JOBS} jobs)")


if __name__ == "__main__":
    main()
