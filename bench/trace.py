"""What writing the trace costs a run (issue 14): the same scenario with and without
trace.mcap, taking turns in one process, and the ratio.

    .venv/bin/python bench/trace.py [--scenario scenarios/calm.toml] [--duration 60] [--repeat 5]

Each repeat runs `run_scenario(..., plots=False)` once without the trace and once with
it, back to back (the order alternating), each into a fresh temporary folder.  Reported
per variant: the run's own `wall_time` from summary.json (what issue 14 measured: FMU
loading, stepping, the trace's opening, writing and closing, summary.json) and the
process CPU time over the call, median over the repeats; the ratio with / without, of
the medians and (robust to other jobs on the machine) the median of each pair's ratio.  The trace is written
at the full communication rate (every step of every signal channel) plus the 3D scene
at its default rate; its size and message count are printed too.
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from robofish_cosim.experiments.single_run.run import run_scenario  # noqa: E402


def one(scenario: Path, duration: float, trace: bool) -> tuple[float, float, int, int]:
    """(in-run wall time, CPU time, trace bytes, trace messages) of one run."""
    with tempfile.TemporaryDirectory() as out:
        c0 = time.process_time()
        res = run_scenario(scenario, out, duration=duration, trace=trace, plots=False)
        cpu = time.process_time() - c0
        size = messages = 0
        if trace:
            from mcap.reader import make_reader
            path = Path(out) / "trace.mcap"
            size = path.stat().st_size
            with open(path, "rb") as f:
                messages = make_reader(f).get_summary().statistics.message_count
        return res.summary["wall_time"], cpu, size, messages


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "calm.toml")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    one(args.scenario, 1.0, True)  # warm-up: imports, the FMUs' first extraction
    runs: dict[bool, list[tuple[float, float, int, int]]] = {False: [], True: []}
    for i in range(args.repeat):
        for trace in ((False, True) if i % 2 == 0 else (True, False)):
            runs[trace].append(one(args.scenario, args.duration, trace))
    wall = {k: statistics.median(r[0] for r in v) for k, v in runs.items()}
    cpu = {k: statistics.median(r[1] for r in v) for k, v in runs.items()}
    # each repeat's pair ran back to back: the median of their ratios shrugs off the machine's other load
    pair = statistics.median(w[0] / wo[0] for w, wo in zip(runs[True], runs[False]))
    pair_cpu = statistics.median(w[1] / wo[1] for w, wo in zip(runs[True], runs[False]))
    size, messages = runs[True][-1][2], runs[True][-1][3]
    print(f"{args.scenario.name}, {args.duration:g} s simulated, {args.repeat} pairs; "
          f"{platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
          f"load average {os.getloadavg()[0]:.1f}")
    print("| run | wall_time (s), median | CPU time (s), median |")
    print("|---|---:|---:|")
    print(f"| without trace | {wall[False]:.3f} | {cpu[False]:.3f} |")
    print(f"| with trace | {wall[True]:.3f} | {cpu[True]:.3f} |")
    print(f"| ratio of the medians | {wall[True] / wall[False]:.2f} | {cpu[True] / cpu[False]:.2f} |")
    print(f"| median ratio of the pairs | {pair:.2f} | {pair_cpu:.2f} |")
    print(f"trace: {size / 1e6:.2f} MB, {messages} messages; wall times (s): "
          + "; ".join(f"{'with' if k else 'without'} " + ", ".join(f"{r[0]:.3f}" for r in v)
                      for k, v in runs.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
