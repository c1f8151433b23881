"""The servos' panel of a run's signal plots: per joint, the time at the torque limit
(saturation), the winding's thermal load and the electrical power, from what a run with servos
records (the trace's /servo group; a kinematic run has none and gets no panel)."""
from __future__ import annotations

import numpy as np

#: plot key -> the recorded signal (joints 1..4), as the trace's /servo group has them
SERVO_SIGNALS = {"saturation": "pike.saturation", "thermal_load": "servo.thermal_load",
                 "electrical_power": "servo.electrical_power"}
#: the axes this panel adds
SERVO_AXES = len(SERVO_SIGNALS)
#: the saturation and the electrical power swing within every stroke: drawn as running means
MEAN_WINDOW = 1.0


def servo_signals(rows: np.ndarray, index: dict[str, int]) -> dict[str, np.ndarray]:
    """The panel's signals (each n x 4) from a run's rows and signal index; {} without servos."""
    if not all(f"{ref}[{i}]" in index for ref in SERVO_SIGNALS.values() for i in range(1, 5)):
        return {}
    return {k: rows[:, [index[f"{ref}[{i}]"] for i in range(1, 5)]] for k, ref in SERVO_SIGNALS.items()}


def has_servos(sig: dict) -> bool:
    return all(k in sig for k in SERVO_SIGNALS)


def running_mean(t: np.ndarray, y: np.ndarray, window: float) -> np.ndarray:
    """Mean of each column of y over the `window` seconds up to each time (shorter at the start)."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    if len(t) < 2:
        return y.copy()
    c = np.vstack([np.zeros((1, y.shape[1])), np.cumsum(y, axis=0)])
    lo = np.searchsorted(t, t - window, side="right")
    hi = np.arange(1, len(t) + 1)
    return (c[hi] - c[lo]) / (hi - lo)[:, None]


def draw_servo_axes(axes, t: np.ndarray, sig: dict[str, np.ndarray]) -> None:
    """Saturation, thermal load and electrical power of the four servos on three axes."""
    sat = running_mean(t, sig["saturation"], MEAN_WINDOW)
    power = running_mean(t, sig["electrical_power"], MEAN_WINDOW)
    for j in range(4):
        axes[0].plot(t, sat[:, j], lw=0.9, color=f"C{j}", label=f"joint {j + 1}")
        axes[1].plot(t, sig["thermal_load"][:, j], lw=0.9, color=f"C{j}", label=f"joint {j + 1}")
        axes[2].plot(t, sig["electrical_power"][:, j], lw=0.3, color=f"C{j}", alpha=0.3)
        axes[2].plot(t, power[:, j], lw=0.9, color=f"C{j}", label=f"joint {j + 1}")
    axes[0].set_ylim(-0.03, 1.03)
    axes[0].set_ylabel(f"servo saturation (1)\n(time at the torque\nlimit, last {MEAN_WINDOW:g} s)", fontsize=8)
    axes[0].set_title("servos: saturation", fontsize=9, loc="left", y=1.0)
    axes[1].axhline(1.0, color="k", lw=0.5, ls="--")
    axes[1].set_ylim(bottom=0.0, top=max(1.05, float(np.nanmax(sig["thermal_load"], initial=0.0)) * 1.05))
    axes[1].set_ylabel("servo thermal load (1)\n(1: winding at its limit,\ntorque derated)", fontsize=8)
    axes[1].set_title("servos: thermal load", fontsize=9, loc="left", y=1.0)
    axes[2].set_ylabel(f"servo electrical\npower (W)\n(faint: per step;\nbold: last {MEAN_WINDOW:g} s)", fontsize=8)
    axes[2].set_title("servos: electrical power", fontsize=9, loc="left", y=1.0)
