"""The benchmarks run (on a tiny budget; their figures live in BENCHMARKS.md): bench/cosim.py's
native C loop, started from the master's own state, ends where the master does, on both
systems, and the master's two kernels agree; bench/short_runs.py measures every variant of a run."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_bench_cosim_native_loop_and_both_kernels_end_where_the_master_does():
    r = subprocess.run([sys.executable, str(ROOT / "bench" / "cosim.py"), "--duration", "0.5", "--steps", "0.01",
                        "--repeat", "1", "--only-master"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    verdicts = [line for line in r.stdout.splitlines() if line.startswith("master / native C loop")]
    assert len(verdicts) == 2 and all(v.endswith("final x identical") for v in verdicts), r.stdout
    assert "(e) native C loop (dlopen)" in r.stdout and "Python loop" in r.stdout


def test_bench_short_runs_measures_every_run_variant(tmp_path):
    """bench/short_runs.py on a budget of one turn (this tree as both trees): a row per
    variant, the plot worker's and the in-process drawing's both among them."""
    r = subprocess.run([sys.executable, str(ROOT / "bench" / "short_runs.py"), "--before", str(ROOT), "--repeat", "1",
                        "--only", "runs"], capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    rows = [line for line in r.stdout.splitlines() if line.startswith(("| before", "| after"))]
    assert [row.split(" | ")[0] for row in rows] == ["| before, plots (the default)", "| before, `--no-plots`",
                                                     "| after, plots (the default)",
                                                     "| after, plots, `ROBOFISH_PLOT_WORKER=1` (drawn in the "
                                                     "plot worker)", "| after, `--no-plots`"], r.stdout
    assert all(float(row.split(" | ")[1].split(" / ")[0]) > 0 for row in rows)
