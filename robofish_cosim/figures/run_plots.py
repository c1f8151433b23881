"""PNG plots of a run (from arrays, or from a trace): trajectory, speeds, current, power, joint
angles and, with servos, the servo panel (`servo_panel`); the phases' events labelled on every
time axis (`phase_marks`).

Each file is written under a temporary name and renamed when complete (`figures.write_figure`)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import fixed_margins, write_figure
from .phase_marks import PhaseMarks, draw_phase_marks, phase_marks
from .servo_panel import SERVO_AXES, SERVO_SIGNALS, draw_servo_axes, has_servos


def _plt():
    from . import pyplot
    return pyplot()


def robust_limits(t: np.ndarray, y: np.ndarray, skip: float = 1.0, margin: float = 0.1) -> tuple[float, float] | None:
    """y-axis limits from the 1st to the 99th percentile of `y` after the first `skip`
    seconds (the start-up spike of the power would squash the axis), widened by `margin`
    of their span; None when that leaves too little to go by or clips nothing."""
    t, y = np.asarray(t), np.asarray(y)
    late = y[t > t[0] + skip] if len(t) else y
    late = late[np.isfinite(late)]
    if len(late) < 10:
        return None
    lo, hi = np.percentile(late, [1, 99])
    pad = margin * (hi - lo) if hi > lo else max(abs(hi), 1e-3) * margin
    lo, hi = float(lo - pad), float(hi + pad)
    finite = y[np.isfinite(y)]
    return None if finite.min() >= lo and finite.max() <= hi else (lo, hi)


def write_run_plots(out_dir: Path, t: np.ndarray, sig: dict[str, np.ndarray], title: str = "",
                    boundaries: list[float] = (), first_period: float = 1.0,
                    theta_label: str = "joint angle", marks: PhaseMarks = PhaseMarks()) -> list[Path]:
    """trajectory.png and signals.png (`signals_figure`) under out_dir.  `sig` holds x, y, u, v,
    power, current_x, current_y, theta (n x 4: the pike's own joint angles) over times t, and
    optionally command (n x 4: the N-CPG's commanded angles, drawn dashed beside them, so that a
    servo's tracking error shows), com_x, com_y, and (a run with servos) saturation, thermal_load,
    electrical_power (each n x 4: the servo panel).  `marks`: the run's events, labelled
    (`phase_marks`); `boundaries`: more times with an unlabelled line.  Drawn in the prestarted
    plot worker where one waits (`plot_worker`), else here."""
    from . import plot_worker
    out_dir = Path(out_dir)
    return plot_worker.draw_all([(write_trajectory_plot, (out_dir, sig, title)),
                                 (write_signals_plot, (out_dir, t, sig, title, boundaries, first_period, theta_label,
                                                       marks))])


def write_trajectory_plot(out_dir: Path, sig: dict[str, np.ndarray], title: str) -> Path:
    """trajectory.png (`write_run_plots`)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.plot(sig["x"], sig["y"], lw=1.0, label="head")
    if "com_x" in sig:
        ax.plot(sig["com_x"], sig["com_y"], lw=0.8, alpha=0.7, label="centre of mass")
    ax.plot(sig["x"][:1], sig["y"][:1], "go", label="start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{title}: trajectory", y=1.0)  # (y given: no search for room above the axes)
    ax.legend(loc="best", fontsize=8)
    fixed_margins(fig, left=0.75, right=0.2, bottom=0.55, top=0.35)
    return write_figure(fig, Path(out_dir) / "trajectory.png", dpi=120, tight=False, quick=True)


def write_signals_plot(out_dir: Path, t: np.ndarray, sig: dict[str, np.ndarray], title: str, boundaries=(),
                       first_period: float = 1.0, theta_label: str = "joint angle",
                       marks: PhaseMarks = PhaseMarks()) -> Path:
    """signals.png (`write_run_plots`, `signals_figure`)."""
    fig = signals_figure(t, sig, title, boundaries, first_period, theta_label, marks)
    titled = any(a.get_title(loc) for a in fig.axes[1:] for loc in ("left", "center", "right"))  # the servo panel's
    fixed_margins(fig, left=1.0, right=0.15, bottom=0.5, top=0.3 + (0.2 if marks else 0.0), gap=0.3 if titled else 0.12)
    return write_figure(fig, Path(out_dir) / "signals.png", dpi=120, tight=False, quick=True)


def rows_signals(rows: np.ndarray, index) -> tuple[dict[str, np.ndarray], str]:
    """The signals `write_run_plots` draws, from a run's recorded rows, and the joint angles'
    label: the pike's own joint angles with the N-CPG's command dashed beside them where the
    pike has its own, else the command as the joint angle; the servo panel's with servos."""
    from .servo_panel import servo_signals
    sig = {k: rows[:, index[f"pike.{k}"]] for k in ("x", "y", "com_x", "com_y", "u", "v", "power", "current_x",
                                                    "current_y")}
    joints = lambda ref: rows[:, [index[f"{ref}[{i}]"] for i in range(1, 5)]]  # noqa: E731
    own = "pike.joint_angle[1]" in index
    sig["theta"] = joints("pike.joint_angle" if own else "ncpg.theta")
    if own:
        sig["command"] = joints("ncpg.theta")
    sig.update(servo_signals(rows, index))  # none without servos
    return sig, "joint angle" if own else "commanded joint angle"


def signals_figure(t: np.ndarray, sig: dict[str, np.ndarray], title: str = "", boundaries=(),
                   first_period: float = 1.0, theta_label: str = "joint angle", marks: PhaseMarks = PhaseMarks()):
    """The signals over time, one axis each (see `write_run_plots`), as a matplotlib Figure.  The
    power axis shows the 1st to 99th percentile after `first_period` seconds (s)."""
    plt = _plt()
    n = (4 if "theta" in sig else 3) + (SERVO_AXES if has_servos(sig) else 0)
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.0 * n + 0.6), sharex=True)
    axes[0].plot(t, sig["u"], lw=0.8, label="u (forward)")
    axes[0].plot(t, sig["v"], lw=0.8, label="v (lateral)")
    axes[0].set_ylabel("head velocity (m/s)")
    axes[1].plot(t, sig["current_x"], lw=0.8, label="current x")
    axes[1].plot(t, sig["current_y"], lw=0.8, label="current y")
    axes[1].set_ylabel("current (m/s)")
    axes[2].plot(t, sig["power"], lw=0.6, color="C3", label="motor power")
    lim = robust_limits(t, sig["power"], first_period)
    if lim is not None:
        axes[2].set_ylim(*lim)
        axes[2].set_ylabel("power (W)\n(axis: 1st-99th pct.\nafter the 1st period)", fontsize=8)
    else:
        axes[2].set_ylabel("power (W)")
    if "theta" in sig:
        for j in range(sig["theta"].shape[1]):
            axes[3].plot(t, np.rad2deg(sig["theta"][:, j]), lw=0.6, color=f"C{j}", label=f"joint {j + 1}")
        if "command" in sig:
            for j in range(sig["command"].shape[1]):
                axes[3].plot(t, np.rad2deg(sig["command"][:, j]), lw=0.6, ls="--", color=f"C{j}", alpha=0.7,
                             label="command (dashed)" if j == 0 else None)
        axes[3].set_ylabel(f"{theta_label} (deg)")
    if has_servos(sig):
        servo_axes = axes[n - SERVO_AXES:]
        draw_servo_axes(servo_axes, t, sig)
        power = np.asarray(sig["electrical_power"], float)
        lim = robust_limits(np.repeat(t, power.shape[1]), power.ravel(), first_period)
        if lim is not None:  # the start-up spike, as on the motor power's axis
            servo_axes[2].set_ylim(*lim)
    draw_phase_marks(axes, marks, boundaries)
    for a in axes:
        a.legend(loc="upper right", fontsize=7, ncol=4)
    axes[-1].set_xlabel("t (s)")
    axes[0].set_title(f"{title}: speeds, current, power" + (", servos" if has_servos(sig) else "")
                      + ("\ndotted: events, grey: a disturbance ramping in or out" if marks else ""), fontsize=10, y=1.0)
    return fig


def trace_marks(tr, note=None) -> PhaseMarks:
    """The events of a traced run, from the scenario settings in its metadata; none (and
    `note(text)` told why) when they are missing or unreadable."""
    import json
    text = tr.metadata.get("scenario", {}).get("settings")
    if text is None:
        return PhaseMarks()
    try:
        return phase_marks(json.loads(text))
    except (ValueError, TypeError, AttributeError, KeyError) as e:
        if note is not None:
            note(f"{tr.path}: metadata scenario.settings is unreadable ({type(e).__name__}: {e}): "
                 "the plots show no events")
        return PhaseMarks()


def plot_trace(path: str | Path, out_dir: str | Path, note=None) -> list[Path]:
    """Plots of a trace file (robofish trace plot), the same as the run's: the joint angles are
    the pike's own with the N-CPG's command dashed beside them (a trace without the pike's,
    `note(text)` is told once, shows the command alone), the servo panel when the trace has
    the /servo group, the events from the scenario settings in its metadata."""
    from ..io.trace_reader import read_trace
    from .animate import COMMAND_FALLBACK, drawn_joint_angles
    tr = read_trace(path)
    pose, head, cur, forces, joints = (tr.table(t) for t in ("/world/pose", "/head/state", "/current", "/forces", "/joints"))
    theta, source = drawn_joint_angles(tr, len(head["t"]))
    sig = {"x": pose["x"], "y": pose["y"], "com_x": pose["com_x"], "com_y": pose["com_y"], "u": head["u"],
           "v": head["v"], "current_x": cur["current_x"], "current_y": cur["current_y"], "power": forces["power"],
           "theta": theta}
    if source == "pike":
        sig["command"] = joints["theta"]
    elif note is not None:
        note(COMMAND_FALLBACK.format(path=path))
    if "/servo" in tr.topics():
        servo = tr.table("/servo")
        sig.update({k: servo[k] for k in SERVO_SIGNALS})
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = tr.metadata.get("scenario", {}).get("name", Path(path).stem)
    return write_run_plots(out, head["t"], sig, name,
                           theta_label="joint angle" if source == "pike" else "commanded joint angle",
                           marks=trace_marks(tr, note))
