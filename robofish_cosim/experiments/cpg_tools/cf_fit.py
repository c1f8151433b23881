"""Fit the constraint function CF(omega) of eq. 9 from the N-CPG's own limit cycle.

The paper fits CF from "the maximum value of x_i and y_i at different angular
frequencies".  CF bounds how much the oscillator's derivative may change in one control
period, so what has to be fitted is the largest such change on the steady limit cycle.
On a circle of radius r the derivative turns at omega, so its change per step is
omega^2 r dt: the model is CF(omega) = (c0 + c2 omega^2) dt.  We run the unconstrained
N-CPG to steady state at frequencies across 0.2-5 Hz and phase-lag patterns across the
allowed range, take the largest |d(dx/dt)/dt|, |d(dy/dt)/dt| of any joint, fit c0 and c2
by least squares and widen both by MARGIN, so that the bound never touches the steady
cycle but still cuts the spikes that a parameter jump produces.

    robofish cpg fit-cf [--out DIR]
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ...task.command import cpg_inputs
from .cpg_alone import run_ncpg

FREQUENCIES_HZ = np.linspace(0.2, 5.0, 13)
LAG_PATTERNS_DEG = ((30.0, 15.0, 15.0), (0.0, 0.0, 0.0), (60.0, 60.0, 60.0), (60.0, 0.0, 30.0))
MARGIN = 1.25


def steady_acceleration(frequency: float, lags_deg, settle_periods: float = 6, periods: float = 2) -> float:
    """Largest per-step derivative change / dt of any oscillator on its steady cycle."""
    dt = 1e-3
    duration = (settle_periods + periods) / frequency
    run = run_ncpg(duration, start=cpg_inputs((20, 20, 20, 20), lags_deg, frequency),
                   parameters={"constrain": False, "r0": 1.0})
    n = int(round(periods / frequency / dt))
    z = np.concatenate([run.x[-n:], run.y[-n:]], axis=1)
    f = np.diff(z, axis=0) / dt          # derivative applied in each Euler step
    acc = np.abs(np.diff(f, axis=0)) / dt
    return float(acc.max())


def fit() -> tuple[float, float, np.ndarray, np.ndarray]:
    """Return (c0, c2, omegas, largest accelerations) with MARGIN applied to c0, c2."""
    omegas, accs = [], []
    for f in FREQUENCIES_HZ:
        worst = max(steady_acceleration(f, lags) for lags in LAG_PATTERNS_DEG)
        omegas.append(2 * np.pi * f)
        accs.append(worst)
    omegas, accs = np.array(omegas), np.array(accs)
    X = np.stack([np.ones_like(omegas), omegas ** 2], axis=1)
    (c0, c2), *_ = np.linalg.lstsq(X, accs, rcond=None)
    return MARGIN * max(c0, 0.0), MARGIN * c2, omegas, accs


def main(args) -> int:
    c0, c2, omegas, accs = fit()
    print("largest steady derivative change per step / dt:")
    for w, a in zip(omegas, accs):
        print(f"  omega = {w:7.3f} rad/s: {a:9.3f} 1/s2   CF/dt = {c0 + c2 * w * w:9.3f}")
    print(f"fit (x{MARGIN} margin): cf_c0 = {c0:.4g} 1/s2, cf_c2 = {c2:.4g}")
    if args.out:
        from ...figures import pyplot
        plt = pyplot()
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.plot(omegas, accs, "o", label="largest steady change / dt")
        w = np.linspace(0, omegas.max(), 200)
        ax.plot(w, c0 + c2 * w * w, label=f"CF/dt = {c0:.3g} + {c2:.3g} $\\omega^2$")
        ax.set_xlabel("omega (rad/s)")
        ax.set_ylabel("1/s$^2$")
        ax.legend()
        fig.tight_layout()
        fig.savefig(out / "cf_fit.png", dpi=120)
        print(f"wrote {out / 'cf_fit.png'}")
    return 0
