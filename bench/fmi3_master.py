"""The master's cost per step with FMI 3.0 FMUs (docs/interop.md, "FMI 3.0 FMUs in the
master"): the paper system (NCPG + Pike, 10 ms steps) as FMI 2.0 FMUs in the compiled
kernel, as FMI 2.0 FMUs in the Python loop, and as their FMI 3.0 twins (fmus/fmi3/, the
Python loop: the compiled kernel makes fmi2 calls), the variants taking turns `--repeat`
times in one run; per variant the best run's microseconds per step and the ratios to the
compiled FMI 2.0 kernel.  Absolute times depend on the machine and its load; the ratios
are what docs/interop.md quotes.

    python bench/fmi3_master.py [--repeat 5] [--steps 500]

(the FMUs: `robofish build` and `robofish build --fmi-version 3`)
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from robofish_cosim.cosim.native_kernel import ENV_KERNEL  # noqa: E402
from robofish_cosim.cosim.system import PIKE_NCPG  # noqa: E402

VARIANTS = (("FMI 2.0, compiled kernel", "fmus", "native"),
            ("FMI 2.0, Python loop", "fmus", "python"),
            ("FMI 3.0, Python loop", "fmus/fmi3", "python"))


def one_run(folder: str, kernel: str, steps: int) -> tuple[float, str]:
    """Seconds per step of `steps` steps of the paper system from `folder`, and the kernel that ran."""
    os.environ[ENV_KERNEL] = kernel
    files = {"pike": str(ROOT / folder / "Pike.fmu"), "ncpg": str(ROOT / folder / "NCPG.fmu")}
    with PIKE_NCPG.with_files(files).build(0.01) as m:
        m.initialize()
        t0 = time.perf_counter()
        m.step(steps)
        return (time.perf_counter() - t0) / steps, m.kernel


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--steps", type=int, default=500)
    a = ap.parse_args(argv)
    best = {v[0]: float("inf") for v in VARIANTS}
    ran = {}
    for _ in range(a.repeat):
        for label, folder, kernel in VARIANTS:
            s, k = one_run(folder, kernel, a.steps)
            best[label], ran[label] = min(best[label], s), k
    base = best[VARIANTS[0][0]]
    print(f"paper system (NCPG + Pike), 10 ms steps, best of {a.repeat} runs of {a.steps} steps, "
          f"variants taking turns; {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}")
    for label, _, _ in VARIANTS:
        print(f"{label:26s} (kernel {ran[label]:6s}) {best[label] * 1e6:7.1f} us/step  {best[label] / base:5.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
