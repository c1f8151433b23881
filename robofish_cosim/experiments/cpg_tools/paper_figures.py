"""Reproductions of the paper's Fig. 3-5 from the N-CPG FMU itself (`robofish plot cpg`)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .cpg_alone import run_ncpg
from ...task.command import cpg_inputs
from ...task.paper import PAPER_AMPLITUDES_DEG, PAPER_PHASE_LAGS_DEG

PAPER = cpg_inputs(PAPER_AMPLITUDES_DEG, PAPER_PHASE_LAGS_DEG, 1.0)
DRASTIC = [(2.0, cpg_inputs((60, 60, 60, 60), (0, 0, 0), 2.0))]
# The original CPG's learning rate matched to the N-CPG's (alpha = 20) at 10 deg.
ALPHA_MATCHED = 20.0 / np.deg2rad(10.0) ** 2

# Fig. 5: decrease the frequency, increase the amplitude, decrease it, reduce the lags.
FIG5_START = cpg_inputs(PAPER_AMPLITUDES_DEG, PAPER_PHASE_LAGS_DEG, 1.5)
FIG5_SCHEDULE = [(3.0, cpg_inputs(None, None, 1.0)),
                 (6.0, cpg_inputs((20, 25, 35, 45), None, None)),
                 (8.5, cpg_inputs(PAPER_AMPLITUDES_DEG, None, None)),
                 (10.0, cpg_inputs(None, (15, 8, 8), None))]


def _plt():
    from ...figures import pyplot
    return pyplot()


def fig3(out: Path) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    cases = [
        ("(a) too large learning rate: alpha = 1070, A = 55 deg", dict(start=cpg_inputs((55,) * 4, PAPER_PHASE_LAGS_DEG, 1.0),
         parameters={"normalized": False, "alpha": 1070.0, "r0": 0.8}, duration=0.3), None),
        ("(b) too small learning rate: alpha = 20, h = 0.05, A = 10 deg", dict(start=cpg_inputs((10,) * 4, PAPER_PHASE_LAGS_DEG, 1.0),
         parameters={"normalized": False, "alpha": 20.0, "coupling": 0.05, "r0": 0.05}, duration=12.0), None),
        (f"(c) spikes at a drastic change: alpha = {ALPHA_MATCHED:.0f}", dict(start=PAPER, schedule=DRASTIC,
         parameters={"normalized": False, "alpha": ALPHA_MATCHED, "r0": 1.0}, duration=4.0), DRASTIC),
        ("(d) divergence at a drastic change: alpha = 2000", dict(start=PAPER, schedule=DRASTIC,
         parameters={"normalized": False, "alpha": 2000.0, "r0": 1.0}, duration=4.0, stop_on_error=True), DRASTIC),
    ]
    for ax, (title, kw, schedule) in zip(axes.flat, cases):
        duration = kw.pop("duration")
        run = run_ncpg(duration, **kw)
        ax.plot(run.t, np.rad2deg(run.theta[:, 3]), lw=0.8, label="original CPG (eq. 5-7), joint 4")
        if schedule:
            ref = run_ncpg(duration, start=kw["start"], schedule=schedule, parameters={"r0": 1.0})
            ax.plot(ref.t, np.rad2deg(ref.theta[:, 3]), "--", lw=0.8, label="N-CPG (eq. 8-12), alpha = 20")
        if run.error:
            ax.axvline(run.t[-1], color="r", lw=0.8)
            ax.text(run.t[-1], 0, "  FMU: diverged (fmi2Error)", color="r", fontsize=8)
            ax.set_ylim(-150, 150)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("theta (deg)")
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle("Fig. 3: unexpected behaviour of the original Hopf CPG")
    fig.tight_layout()
    path = out / "fig3_original_cpg.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig4(out: Path) -> tuple[Path, float]:
    plt = _plt()
    run = run_ncpg(6.0, start=PAPER)
    radius = np.hypot(run.x, run.y)
    steady = np.abs(run.theta[-2000:]).max(axis=0) / np.deg2rad(PAPER_AMPLITUDES_DEG)
    error = float(steady.mean() - 1.0)
    fig, ax = plt.subplots(figsize=(7, 4))
    for i in range(4):
        ax.plot(run.t, run.y[:, i], lw=0.8, label=f"y{i + 1}")
    ax.plot(run.t, radius[:, 0], "k", lw=1, label="radius")
    ax.axhline(1.0, color="gray", ls=":")
    ax.set_title(f"Fig. 4: normalised oscillators at alpha = 20, amplitude error {100 * error:.2f} % (paper: 5.3 %)", fontsize=9)
    ax.set_xlabel("t (s)")
    ax.legend(fontsize=7, ncol=5)
    fig.tight_layout()
    path = out / "fig4_amplitude_error.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path, error


def fig5(out: Path) -> Path:
    plt = _plt()
    run = run_ncpg(12.0, start=FIG5_START, schedule=FIG5_SCHEDULE)
    fig, ax = plt.subplots(figsize=(10, 4))
    for i in range(4):
        ax.plot(run.t, np.rad2deg(run.theta[:, i]), lw=0.8, label=f"theta{i + 1}")
    labels = ["frequency 1.5 -> 1 Hz", "amplitude up", "amplitude down", "phase lags down"]
    for (t, _), lab in zip(FIG5_SCHEDULE, labels):
        ax.axvline(t, color="gray", ls=":")
        ax.text(t, ax.get_ylim()[1] * 0.9, " " + lab, fontsize=7)
    ax.set_title("Fig. 5: N-CPG through a sequence of parameter changes", fontsize=9)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("theta (deg)")
    ax.legend(fontsize=7, ncol=4, loc="lower left")
    fig.tight_layout()
    path = out / "fig5_ncpg_sequence.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_cpg_figures(out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    p4, _ = fig4(out)
    return [fig3(out), p4, fig5(out)]
