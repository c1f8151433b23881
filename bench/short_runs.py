"""What a short run costs beyond what it computes (issue 24 item 3), before and after side by
side in one run, the variants taking turns `--repeat` times:

(1) `robofish run scenarios/calm.toml --duration 4 --out DIR` in a fresh process each time:
    "before": every FMU's model description read again wherever it is asked for (as on
    09b0d25: the scenario's checks, then the FMU object; the cache in
    cosim/model_description.py switched off); "after, plots": today's default;
    "after, --no-plots".  Per variant the run's own time (summary.json's wall_time), the
    process's wall and CPU time, and for the runs with plots the plots' share (the first
    matplotlib import and the two figures, timed inside the run).
(2) a 64-point sweep of 3 s points (bench/sweep.py's, serial in this process) and the same
    with the paper configuration (no servo): "before" writes each point's summary.json
    twice and takes its scratch folder afresh per point (lock, space reserve, previous/), as
    on 09b0d25; "after" is today's.  Per point: the wall and CPU time, and the co-simulation
    alone (`Master.step` for the 300 steps of a point on a reused system), the floor.

    python bench/short_runs.py [--repeat 5]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

RUN = ["run", "scenarios/calm.toml", "--duration", "4", "--quiet"]

# ---------------------------------------------------------------------- (1) robofish run


def child(mode: str, out: str) -> None:
    """One `robofish run` in this (fresh) process: prints {"plots": s} as its last line."""
    t0 = time.perf_counter()
    if mode == "before":
        from robofish_cosim.cosim import model_description

        class NeverKept(dict):
            def __setitem__(self, key, value):  # a description is read again each time
                pass
        model_description._READ = NeverKept()
    from robofish_cosim.figures import run_plots
    from robofish_cosim.experiments.single_run import run  # noqa: F401  (imports as the CLI does)
    plots = [0.0]
    draw = run_plots.write_run_plots

    def timed(*a, **k):
        t = time.perf_counter()
        try:
            return draw(*a, **k)
        finally:
            plots[0] += time.perf_counter() - t
    run_plots.write_run_plots = timed
    from robofish_cosim.cli import main
    import contextlib
    import io
    with contextlib.redirect_stdout(io.StringIO()):
        main(RUN + ["--out", out] + (["--no-plots"] if mode == "no-plots" else []))
    # (write_run_plots imports pyplot on its first call: the time includes the import)
    print(json.dumps({"plots_draw": plots[0], "process_inner": time.perf_counter() - t0}))


def one_run(mode: str, out: Path) -> dict:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, __file__, "--child", mode, str(out)], cwd=ROOT, capture_output=True,
                         text=True, check=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    inner = json.loads(res.stdout.strip().splitlines()[-1])
    summary = json.loads((out / "summary.json").read_text())
    return {"in_run": summary["wall_time"], "process": wall,
            "cpu": (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime),
            "plots_draw": inner["plots_draw"], "files": summary["files"]}


def import_cost() -> float:
    """Seconds to import matplotlib.pyplot on Agg in a fresh process (what the first plots pay)."""
    code = ("import time; t = time.perf_counter(); import matplotlib; matplotlib.use('Agg'); "
            "import matplotlib.pyplot; print(time.perf_counter() - t)")
    return float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout)


# ---------------------------------------------------------------------- (2) sweep points


class _FreshScratch:
    """The scratch folder as on 09b0d25: a run in it takes the folder (lock, reserve,
    previous/) each point."""

    def __init__(self):
        self.path = Path(tempfile.mkdtemp(prefix="robofish-points-", dir="/dev/shm" if os.access("/dev/shm", os.W_OK)
                                          else None))

    def close(self) -> None:
        import shutil
        shutil.rmtree(self.path, ignore_errors=True)


def sweep_points(configuration: str | None, before: bool) -> dict:
    """A serial 64-point sweep: wall and CPU time per point (ms)."""
    import sweep as bench_sweep
    from robofish_cosim.experiments.batch import sweep as S
    from robofish_cosim.experiments.batch.sweep_file import parse_sweep
    from robofish_cosim.experiments.execution.executor import Executor
    from robofish_cosim.experiments.execution.worker_process import close_worker_resources
    doc = json.loads(json.dumps(bench_sweep.SWEEP))
    if configuration:
        doc["set"]["configuration"] = configuration
    sw = parse_sweep(doc, "bench")
    close_worker_resources(0.0)  # each variant builds its system on its first point, as a worker does
    from robofish_cosim.experiments.single_run import run as R  # (run_point imports run_scenario from here)
    saved = S.ScratchFolder, R.run_scenario
    if before:
        S.ScratchFolder = _FreshScratch
        R.run_scenario = lambda *a, summary_file=True, **k: saved[1](*a, **k)  # noqa: E731  (summary.json written)
    try:
        with tempfile.TemporaryDirectory() as d:
            c0, t0 = time.process_time(), time.perf_counter()
            state = S.run_sweep(sw, d, Executor.serial(), plots=False)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        S.ScratchFolder, R.run_scenario = saved
        close_worker_resources(0.0)
    assert state["complete"] == 64, state
    return {"wall": 1e3 * wall / 64, "cpu": 1e3 * cpu / 64}


def stepping_floor(configuration: str | None) -> float:
    """ms of CPU for the 300 steps of a 3 s point on a reused system (best of 20)."""
    import numpy as np
    from robofish_cosim.cosim.fish import PikeSystem
    from robofish_cosim.scenario import load_scenario, parse_scenario
    from robofish_cosim.paths import SCENARIO_DIR
    sc = load_scenario(SCENARIO_DIR / "calm.toml")
    if configuration:
        import tomllib
        doc = tomllib.loads((SCENARIO_DIR / "calm.toml").read_text())
        sc = parse_scenario({**doc, "configuration": configuration}, "bench", SCENARIO_DIR)
    with PikeSystem(**sc.system_arguments()) as s:
        m = s.master
        best = float("inf")
        for _ in range(20):
            s.reset(sc.cpg, parameters={n: sc.parameters.get(n, {}) for n in m.names})
            rows = np.empty((300, len(m.signals)))
            c0 = time.process_time()
            m.step(300, record=rows)
            best = min(best, time.process_time() - c0)
    return 1e3 * best


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--child", nargs=2, metavar=("MODE", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(*args.child)
        return
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
          f"load average before: {os.getloadavg()}")
    modes = ["before", "plots", "no-plots"]
    runs: dict[str, list[dict]] = {m: [] for m in modes}
    imports = []
    sweeps: dict[tuple, list[dict]] = {(c, b): [] for c in (None, "paper") for b in (True, False)}
    with tempfile.TemporaryDirectory() as d:
        for i in range(args.repeat):  # the variants take turns
            for m in modes:
                runs[m].append(one_run(m, Path(d) / f"{m}{i}"))
            imports.append(import_cost())
            for key in sweeps:
                sweeps[key].append(sweep_points(*key))
    floors = {c: stepping_floor(c) for c in (None, "paper")}
    print(f"load average after: {os.getloadavg()}")

    med = statistics.median
    label = {"before": "before (09b0d25's FMU reads), plots", "plots": "after, plots (the default)",
             "no-plots": "after, --no-plots"}
    print(f"\n`robofish run scenarios/calm.toml --duration 4` (bounded configuration, servos), a fresh process "
          f"each, median of {args.repeat} (best in brackets):\n")
    print("| variant | in-run (summary wall_time), s | before / this | process wall, s | process CPU, s "
          "| of which the plots (matplotlib imported, two figures drawn), s |")
    print("|---|---:|---:|---:|---:|---:|")
    ref = med(r["in_run"] for r in runs["before"])
    for m in modes:
        rs = runs[m]
        inr = [r["in_run"] for r in rs]
        draw = med(r["plots_draw"] for r in rs)
        print(f"| {label[m]} | {med(inr):.3f} ({min(inr):.3f}) | {ref / med(inr):.2f} | "
              f"{med(r['process'] for r in rs):.3f} | {med(r['cpu'] for r in rs):.3f} | "
              f"{draw:.3f} |" if m != "no-plots" else
              f"| {label[m]} | {med(inr):.3f} ({min(inr):.3f}) | {ref / med(inr):.2f} | "
              f"{med(r['process'] for r in rs):.3f} | {med(r['cpu'] for r in rs):.3f} | - |")
    print(f"\nimporting matplotlib.pyplot (Agg) in a fresh process: {med(imports):.3f} s (median), "
          f"paid inside the run by the first plots")
    print(f"\nA 64-point sweep of 3 s points (bench/sweep.py's grid, calm water), serial, per point, "
          f"median of {args.repeat}:\n")
    print("| configuration | variant | wall per point, ms | CPU per point, ms | before / after (CPU) "
          "| the 300 steps alone (CPU, best of 20), ms |")
    print("|---|---|---:|---:|---:|---:|")
    for c in (None, "paper"):
        b, a = sweeps[(c, True)], sweeps[(c, False)]
        name = c or "bounded (default)"
        for v, rs in (("before (09b0d25's summary writes, scratch folder per point)", b), ("after", a)):
            ratio = med(x["cpu"] for x in b) / med(x["cpu"] for x in rs)
            print(f"| {name} | {v} | {med(x['wall'] for x in rs):.2f} | {med(x['cpu'] for x in rs):.2f} "
                  f"| {ratio:.2f} | {floors[c]:.2f} |")


if __name__ == "__main__":
    main()
