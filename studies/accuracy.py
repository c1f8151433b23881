"""Accuracy of the co-simulation against the communication step (docs/accuracy.md).

The NCPG + Pike system swims 10 s at the paper's initial parameters through a
time-varying current (gusts of 0.08 m/s along x and 0.04 m/s along y at 0.5 Hz, on from
t = 0, so that the current's derivatives matter).  Both FMUs integrate at dt = 0.1 ms in
every run, so only the communication step h changes; the run at h = 0.1 ms is the
reference.  Variants:

  derivatives      the default: pike steps first (CPG values at t, second-order joint
                   expansion inside the FMU) and the current's derivatives are passed
                   with fmi2SetRealInputDerivatives
  no derivatives   the current is held constant over each step
  NCPG first       Gauss-Seidel with the NCPG first: the pike expands from the CPG's
                   end-of-step values (a time shift of h), derivatives on

Error: the largest distance between the head's position and the reference's over the
run (sampled every 0.1 s), and the RMS error of the forward velocity u.

    python -m studies.accuracy        # writes docs/accuracy.png, prints the table
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

from robofish_cosim.scenario.disturbances import Disturbances, Envelope, Gust
from robofish_cosim.cosim.fish import PikeSystem

T = 10.0
DT = 1e-4
STEPS = [1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3, 1e-2, 2e-2, 5e-2]
SAMPLE = 0.1
GUST = Disturbances([Gust(Envelope(0.0), amplitude=(0.08, 0.04), frequency=0.5)])


def run(h: float, derivatives: bool = True, order=("pike", "ncpg")):
    with PikeSystem(h, order=order, input_derivatives=derivatives, pike_parameters={"dt": DT},
                    ncpg_parameters={"dt": DT}) as fish:
        GUST.attach(fish)
        swim = fish.run(T)
    every = int(round(SAMPLE / h))
    sel = slice(every - 1, None, every)
    return swim.t[sel], swim.x[sel], swim.y[sel], swim.u[sel]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m studies.accuracy", description=__doc__.split("\n\n")[0])
    ap.parse_args(argv)
    ref = run(STEPS[0])
    variants = {"derivatives": dict(), "no derivatives": dict(derivatives=False),
                "NCPG first": dict(order=("ncpg", "pike"))}
    table = {}
    for name, kw in variants.items():
        for h in STEPS[1:]:
            t, x, y, u = run(h, **kw)
            assert np.allclose(t, ref[0])
            pos = float(np.max(np.hypot(x - ref[1], y - ref[2])))
            urms = float(np.sqrt(np.mean((u - ref[3]) ** 2)))
            table[(name, h)] = (pos, urms)
    print("| h (ms) | " + " | ".join(f"{n}: max position error (mm) / RMS u error (mm/s)" for n in variants) + " |")
    print("|---:|" + "---:|" * len(variants))
    for h in STEPS[1:]:
        print(f"| {h * 1e3:g} | " + " | ".join(f"{table[(n, h)][0] * 1e3:.3g} / {table[(n, h)][1] * 1e3:.3g}"
                                              for n in variants) + " |")
    from robofish_cosim.figures import pyplot
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    hs = np.array(STEPS[1:]) * 1e3
    for n, mk in zip(variants, "osd"):
        axes[0].loglog(hs, [table[(n, h)][0] * 1e3 for h in STEPS[1:]], mk + "-", label=n)
        axes[1].loglog(hs, [table[(n, h)][1] * 1e3 for h in STEPS[1:]], mk + "-", label=n)
    for ax, lab in zip(axes, ("max head position error (mm)", "RMS error of u (mm/s)")):
        ax.axvline(10, color="k", ls=":", lw=0.8)
        ax.set_xlabel("communication step h (ms)")
        ax.set_ylabel(lab)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("NCPG + Pike, 10 s through gusts, vs the 0.1 ms-step reference (dotted: default 10 ms)")
    fig.tight_layout()
    out = ROOT / "docs" / "accuracy.png"
    fig.savefig(out, dpi=120)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
