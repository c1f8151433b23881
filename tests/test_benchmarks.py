"""The benchmarks run (on a tiny budget; their figures live in BENCHMARKS.md): bench/cosim.py's
native C loop, started from the master's own state, ends where the master does, on both
systems, and the master's two kernels agree."""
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
