"""What a short run costs beyond what it computes (issue 24 item 3): an older checkout ("before",
`--before DIR`) and this one ("after") side by side in one run, the variants taking turns
`--repeat` times, each in fresh processes that import their own tree's `robofish_cosim`:

(1) `robofish run scenarios/calm.toml --duration 4 --out DIR --quiet` (the default, bounded
    configuration: servos in the loop), with its plots, with them drawn in the plot worker
    (`ROBOFISH_PLOT_WORKER=1`, this tree only) and with `--no-plots`: the run's own
    time (summary.json's `wall_time`, "in-run"), the process's wall and CPU time (with its
    children's: the plot worker's).
(2) a 64-point sweep of 3 s points (calm water, 8 frequencies x 8 tail amplitudes, serial in
    one process), in the bounded and the paper configuration: wall and CPU time per point
    (the whole `run_sweep` over 64, each sweep starting without a built system, as a
    worker's first sweep does; the best of 3 sweeps in each process).
The machine is shared: the tables give the best of the turns (the run least disturbed by other
jobs) with the median beside it, and the ratio of the bests.  Both trees' modules are compiled
to bytecode first (as `make` does), so that the comparison is of the code.
(3) the floor: `Master.step` for a point's 300 steps on a reused system (CPU, best of 20,
    this tree), what a point computes.

    git worktree add /work/scratch/base 283d824 && cp -r fmus /work/scratch/base/   # (then touch them)
    python bench/short_runs.py --before /work/scratch/base [--repeat 5] [--only runs|sweeps]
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
RUN = ["run", "scenarios/calm.toml", "--duration", "4", "--quiet"]
SWEEP = {"name": "bench64", "scenario": "calm.toml", "method": "grid", "set": {"duration": 3.0},
         "axis": [{"key": "cpg.frequency", "range": [0.6, 2.0], "steps": 8},
                  {"key": "cpg.amplitudes_deg[3]", "range": [15.0, 40.0], "steps": 8}]}


def _env(tree: Path) -> dict:
    return {**os.environ, "PYTHONPATH": str(tree), "PYTHONWARNINGS": "ignore"}


RUN_MODES = {"plots": "plots (the default)", "worker": "plots, `ROBOFISH_PLOT_WORKER=1` (drawn in the plot worker)",
             "no-plots": "`--no-plots`"}


def one_run(tree: Path, out: Path, mode: str) -> dict:
    """`robofish run` of `tree` in a fresh process (`mode`: a key of RUN_MODES): in-run,
    process wall and CPU (s; the CPU of the process and its children: the plot worker's too)."""
    plots = mode != "no-plots"
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "robofish_cosim.cli", *RUN, "--out", str(out)]
                   + ([] if plots else ["--no-plots"]), cwd=tree,
                   env={**_env(tree), "ROBOFISH_PLOT_WORKER": "1" if mode == "worker" else "0"}, check=True,
                   stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "complete" and (not plots or "signals.png" in summary["files"]), summary
    return {"in_run": summary["wall_time"], "process": wall,
            "cpu": (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)}


def sweep_child(configuration: str) -> None:
    """In a fresh process of the tree on sys.path: 3 serial 64-point sweeps, the best printed."""
    from robofish_cosim.experiments.batch.sweep import run_sweep
    from robofish_cosim.experiments.batch.sweep_file import parse_sweep
    from robofish_cosim.experiments.execution.executor import Executor
    from robofish_cosim.experiments.execution.worker_process import close_worker_resources
    from robofish_cosim.paths import SCENARIO_DIR
    doc = {**json.loads(json.dumps(SWEEP)), "scenario": str(SCENARIO_DIR / "calm.toml")}
    if configuration != "bounded":
        doc["set"]["configuration"] = configuration
    sw = parse_sweep(doc, "bench")
    best = {"wall": float("inf"), "cpu": float("inf")}
    for _ in range(3):
        close_worker_resources(0.0)  # the sweep builds its system, as a worker's first one does
        with tempfile.TemporaryDirectory() as d:
            c0, t0 = time.process_time(), time.perf_counter()
            state = run_sweep(sw, d, Executor.serial(), plots=False)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        assert state["complete"] == 64, state
        best = {"wall": min(best["wall"], 1e3 * wall / 64), "cpu": min(best["cpu"], 1e3 * cpu / 64)}
    print(json.dumps(best))


def sweep_points(tree: Path, configuration: str) -> dict:
    res = subprocess.run([sys.executable, __file__, "--sweep-child", configuration], cwd=tree, env=_env(tree),
                         capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def stepping_floor(configuration: str) -> float:
    """ms of CPU for the 300 steps of a 3 s point on a reused system (best of 20)."""
    sys.path.insert(0, str(ROOT))
    import numpy as np
    import tomllib
    from robofish_cosim.cosim.fish import PikeSystem
    from robofish_cosim.paths import SCENARIO_DIR
    from robofish_cosim.scenario import parse_scenario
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
    ap.add_argument("--before", type=Path, required=False, help="the older checkout (with its fmus/ built)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--only", choices=["runs", "sweeps"], default=None, help="measure one of the two")
    ap.add_argument("--sweep-child", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.sweep_child:
        sweep_child(args.sweep_child)
        return
    if args.before is None:
        ap.error("--before DIR is required")
    trees = {"before": args.before.resolve(), "after": ROOT}
    for tree in trees.values():  # (as `make` does: the comparison is of the code, not of bytecode caches)
        subprocess.run([sys.executable, "-m", "compileall", "-q", str(tree / "robofish_cosim")], check=True,
                       stdout=subprocess.DEVNULL)
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
          f"load average before: {os.getloadavg()}; before = {trees['before']}, after = {ROOT}")
    runs = {(t, m): [] for t in trees for m in RUN_MODES if args.only != "sweeps"
            and (m != "worker" or t == "after")}
    sweeps = {(t, c): [] for t in trees for c in ("bounded", "paper") if args.only != "runs"}
    with tempfile.TemporaryDirectory() as d:
        for i in range(args.repeat):  # the variants take turns
            for (t, m), rs in runs.items():
                rs.append(one_run(trees[t], Path(d) / f"{t}{m}{i}", m))
            for (t, c), rs in sweeps.items():
                rs.append(sweep_points(trees[t], c))
            print(f"turn {i + 1} of {args.repeat} done, load average {os.getloadavg()}", file=sys.stderr)
    floors = {c: stepping_floor(c) for c in ("bounded", "paper")} if sweeps else {}
    print(f"load average after: {os.getloadavg()}")

    med = statistics.median
    if runs:
        print(f"\n`robofish run scenarios/calm.toml --duration 4 --quiet` (bounded configuration, servos), a fresh "
              f"process each, {args.repeat} each: the best (the least disturbed by other jobs) and the median; "
              f"before / after of the best (against before with its plots for the plot variants):\n")
        print("| variant | in-run (summary wall_time), s: best / median | before / after | process wall, s | "
              "before / after | process CPU, s | before / after |")
        print("|---|---:|---:|---:|---:|---:|---:|")
    for (t, m), rs in runs.items():
        base = runs[("before", "no-plots" if m == "no-plots" else "plots")]
        cells = []
        for k in ("in_run", "process", "cpu"):
            best = min(r[k] for r in rs)
            cells += [f"{best:.3f} / {med(r[k] for r in rs):.3f}", f"{min(r[k] for r in base) / best:.2f}"]
        print(f"| {t}, {RUN_MODES[m]} | " + " | ".join(cells) + " |")
    if sweeps:
        print(f"\nA 64-point sweep of 3 s points, serial, per point: in each of {args.repeat} processes the best of 3 "
              f"sweeps; over the processes the best and the median; before / after of the best:\n")
        print("| configuration | variant | CPU per point, ms: best / median | before / after | wall per point, ms: "
              "best / median | the 300 steps alone (CPU, best of 20), ms |")
        print("|---|---|---:|---:|---:|---:|")
    for c in ("bounded", "paper") if sweeps else ():
        ref = min(x["cpu"] for x in sweeps[("before", c)])
        for t in trees:
            rs = sweeps[(t, c)]
            cpu = min(x["cpu"] for x in rs)
            print(f"| {c} | {t} | {cpu:.2f} / {med(x['cpu'] for x in rs):.2f} | {ref / cpu:.2f} | "
                  f"{min(x['wall'] for x in rs):.2f} / {med(x['wall'] for x in rs):.2f} | {floors[c]:.2f} |")


if __name__ == "__main__":
    main()
