"""What the per-window metrics cost: `swim_metrics` window by window (the loops the summary,
the multi-period env windows and the trace's off-step periods had) against one pass of
`task.span_metrics` (the same figures to the bit), on a recorded run of the paper's fish.

    PYTHONPATH=$PWD .venv/bin/python bench/span_metrics.py [--repeat 7]

Best of `--repeat` calls of each, in one process, the two taking turns.
"""
from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from robofish_cosim.cosim.body import BodyGeometry
from robofish_cosim.cosim.fish import PikeSystem, swim_inputs
from robofish_cosim.task.metrics import swim_metrics
from robofish_cosim.task.period_metrics import swim_metrics_per_period
from robofish_cosim.task.span_metrics import phase_summary, spans_metrics
from robofish_cosim.task.window_metrics import window_metrics_dicts


def per_phase_loop(s, frequency, boundaries, duration, settle_periods, mass, body_length, imu):
    """phase_summary's windows, `swim_metrics` of each (the loop of 283d824, its metrics part)."""
    t = np.asarray(s.t, float)
    cuts = [0.0] + sorted(b for b in set(boundaries) if 0.0 < b < duration) + [duration]
    out = []
    for a, b in zip(cuts[:-1], cuts[1:]):
        inside = (t > a + 1e-12) & (t <= b + 1e-12)
        f = float(frequency[np.argmax(inside)])
        period = 1.0 / f if f > 0 else b - a
        start = a + settle_periods * period if b - (a + settle_periods * period) >= period - 1e-9 else a
        w = np.where(inside & (t > start + 1e-12))[0]
        out.append(swim_metrics(s.take(np.concatenate([[w[0] - 1], w])), f, mass, body_length, imu))
    return out


def best(fns, repeat: int) -> list[float]:
    times = [[] for _ in fns]
    for _ in range(repeat):
        for fn, ts in zip(fns, times):
            t0 = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t0)
    return [min(ts) for ts in times]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=7)
    a = ap.parse_args()
    with PikeSystem() as fish:
        swim = fish.run(30.0)
        t = np.concatenate([[0.0], swim.t])
        rows = np.vstack([swim.rows[:1], swim.rows])
        geometry = BodyGeometry.of_system(fish)
        s = swim_inputs(t, rows, fish.master.signal_index, geometry)
        mass, f = fish.fish_mass(), fish.command.frequency
    facts = (mass, geometry.length, 0.03)
    print(f"# {platform.machine()}, {os.cpu_count()} cpus, Python {platform.python_version()}, best of {a.repeat}, "
          f"load average {os.getloadavg()[0]:.2f}; the paper's fish at {f:g} Hz, 10 ms steps")
    print("\n| what | window by window (swim_metrics), ms | one pass, ms | ratio |\n|---|---:|---:|---:|")
    for duration, bounds in ((4.0, []), (10.0, [3.0, 6.0]), (30.0, [5.0, 10.0, 15.0, 20.0, 25.0])):
        n = int(round(duration / 0.01)) + 1
        run = s.take(slice(0, n))
        args = (np.full(n, f), bounds, duration, 1.0, *facts)
        old, new = best([lambda: per_phase_loop(run, *args), lambda: phase_summary(run, *args)], a.repeat)
        print(f"| summary of a {duration:g} s run, {len(bounds) + 1} phases | {old * 1e3:.2f} | {new * 1e3:.2f} | "
              f"{old / new:.2f} |")
    for periods in (2, 5, 20):
        n = int(round(periods / f / 0.01))
        w = s.take(slice(0, n + 1))
        old, new = best([lambda: swim_metrics(w, f, *facts), lambda: spans_metrics(w, [0], [n], [f], *facts)],
                        3 * a.repeat)
        print(f"| one window of {periods} periods | {old * 1e3:.3f} | {new * 1e3:.3f} | {old / new:.2f} |")
    steps, k = 100, 29
    off = 1.0 / (steps * 0.01 + 0.003)  # a period that is not a whole number of steps
    ks = np.arange(k)
    old, new = best([lambda: [swim_metrics(s.take(slice(i * steps, (i + 1) * steps + 1)), off, *facts) for i in ks],
                     lambda: spans_metrics(s, ks * steps, (ks + 1) * steps, [off] * k, *facts)], a.repeat)
    print(f"| {k} trace periods off the step | {old * 1e3:.2f} | {new * 1e3:.2f} | {old / new:.2f} |")
    # the <= 1-period windows stay with the stacked pass (task/window_metrics.py: round-off apart
    # from swim_metrics); what one pass of span_metrics would cost for them
    one = s.take(slice(0, steps + 1))
    stacked, span = best([lambda: window_metrics_dicts([one], f, *facts),
                          lambda: spans_metrics(one, [0], [steps], [f], *facts)], 3 * a.repeat)
    print(f"\nAn env step's one-period window: stacked pass {stacked * 1e3:.3f} ms, span_metrics {span * 1e3:.3f} ms")
    stacked, span = best([lambda: swim_metrics_per_period(s, steps, f, *facts),
                          lambda: spans_metrics(s, ks * steps, (ks + 1) * steps, [f] * k, *facts)], a.repeat)
    print(f"A trace's {k} whole periods: stacked pass {stacked * 1e3:.3f} ms, span_metrics {span * 1e3:.3f} ms")


if __name__ == "__main__":
    main()
