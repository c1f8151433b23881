"""The servo presets' position loop on the joints' real load (fmu_src/servo/doc.md,
"Position loop on the joint's load"): Servo.fmu and the torque-driven Pike.fmu of the
bounded configuration (its coefficients and unsteady fin), the fish free in still water,
without the N-CPG: each joint in turn is commanded while the others hold 0.

- step: a 5 deg step on one joint (the target's rates 0), sampled at 1 ms: overshoot,
  10-90 % rise time, 2 % settling time and the damping ratio of a second-order loop with
  that overshoot, zeta = -ln(OS) / sqrt(pi^2 + ln(OS)^2);
- sine: A sin(2 pi f t) on one joint (its two rates exact), A = the paper gait's amplitude
  of that joint: the amplitude ratio (half the peak-to-peak over the last two periods of
  four) at 1 Hz and the -3 dB bandwidth (the first frequency of FREQUENCIES below 1/sqrt(2),
  interpolated in log f).

    python -m studies.servo_loop [PRESET ...]     # default: standard high_torque hobby

Prints the table (markdown) and writes docs/servo_loop.png: each preset's step responses
(one line per joint) and its amplitude ratio against frequency.
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

from robofish_cosim.cosim.configurations import BOUNDED, configuration
from robofish_cosim.cosim.servo_system import (LAW_SIGNALS, DRIVE_SIGNALS, PRESET_NAMES, SERVO_SYSTEM,
                                               pike_torque_driven, servo_parameters)
from robofish_cosim.cosim.system import JOINT_SIGNALS, SystemDescription

DEG = math.pi / 180
H = 0.001
STEP_DEG, STEP_TIME = 5.0, 1.0
PAPER_AMPLITUDES_DEG = (10.0, 15.0, 20.0, 25.0)
FREQUENCIES = (1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 11.0, 15.0)
DEFAULT_PRESETS = ("standard", "high_torque", "hobby")
#: The servo system without the N-CPG: the joints' targets are external inputs.
LOOP = SystemDescription(
    fmus=SERVO_SYSTEM.fmus[:2],
    connections=tuple((f"servo.{s}", f"pike.{s}") for s in LAW_SIGNALS)
    + tuple((f"pike.{s}", f"servo.{s}") for s in DRIVE_SIGNALS),
    inputs=tuple(f"pike.{s}" for s in JOINT_SIGNALS),
    record={"pike": tuple(f"joint_angle[{i}]" for i in range(1, 5)), "servo": ()})


def _master(preset: str):
    pike = {**pike_torque_driven(preset), **configuration(BOUNDED).pike, "dt": H}
    m = LOOP.build(H, parameters={"pike": pike, "servo": servo_parameters(preset)})
    m.initialize()
    return m, m.input_port("pike", list(JOINT_SIGNALS))


def _run(preset: str, joint: int, target, duration: float) -> tuple[np.ndarray, np.ndarray]:
    """Joint `joint`'s angle (rad) at every step under target(t) -> (theta, dtheta, ddtheta)."""
    m, port = _master(preset)
    try:
        n = int(round(duration / H))
        t = np.arange(1, n + 1) * H
        angle = np.empty(n)
        col = m.index(f"pike.joint_angle[{joint}]")
        values = np.zeros(len(JOINT_SIGNALS))
        for k in range(n):
            th, dth, ddth = target(k * H)
            values[joint - 1], values[4 + joint - 1], values[8 + joint - 1] = th, dth, ddth
            port.set(values)
            m.step(1)
            angle[k] = m.signals[col]
        return t, angle
    finally:
        m.close()


def step_curve(preset: str, joint: int) -> tuple[np.ndarray, np.ndarray]:
    a = STEP_DEG * DEG
    return _run(preset, joint, lambda _t: (a, 0.0, 0.0), STEP_TIME)


def step_response(preset: str, joint: int, curve: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, float]:
    t, q = curve if curve is not None else step_curve(preset, joint)
    final = float(np.mean(q[-100:]))
    overshoot = max(0.0, float(np.max(q)) / final - 1.0)
    rise = float(t[np.argmax(q >= 0.9 * final)] - t[np.argmax(q >= 0.1 * final)])
    outside = np.nonzero(np.abs(q - final) > 0.02 * final)[0]
    settle = float(t[outside[-1]]) if len(outside) else 0.0
    ln = math.log(overshoot) if overshoot > 0 else -math.inf
    zeta = 1.0 if overshoot == 0 else -ln / math.sqrt(math.pi ** 2 + ln ** 2)
    return {"final_deg": final / DEG, "overshoot": overshoot, "rise_s": rise, "settling_s": settle, "zeta": zeta}


def amplitude_ratio(preset: str, joint: int, f: float) -> float:
    a, w = PAPER_AMPLITUDES_DEG[joint - 1] * DEG, 2 * math.pi * f
    t, q = _run(preset, joint, lambda s: (a * math.sin(w * s), a * w * math.cos(w * s), -a * w * w * math.sin(w * s)),
                4.0 / f)
    last = q[t > 2.0 / f]
    return float(0.5 * np.ptp(last) / a)


def bandwidth(ratios: list[float]) -> float:
    for k in range(1, len(FREQUENCIES)):
        if ratios[k] < 1 / math.sqrt(2):
            lo, hi = ratios[k - 1], ratios[k]
            x = (lo - 1 / math.sqrt(2)) / (lo - hi)
            return float(math.exp(math.log(FREQUENCIES[k - 1]) + x * math.log(FREQUENCIES[k] / FREQUENCIES[k - 1])))
    return float("inf")


def _preset(name: str) -> str:
    # a type, not choices=: argparse (3.11) checks an empty nargs="*" positional's default against choices
    if name not in PRESET_NAMES:
        raise argparse.ArgumentTypeError(f"invalid choice: {name!r} (choose from {', '.join(PRESET_NAMES)})")
    return name


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m studies.servo_loop", description=__doc__.split("\n\n")[0])
    ap.add_argument("presets", nargs="*", type=_preset, default=list(DEFAULT_PRESETS), metavar="PRESET",
                    help=f"servo presets to study, one column each (one of {', '.join(PRESET_NAMES)}; "
                         f"default: {' '.join(DEFAULT_PRESETS)})")
    presets = ap.parse_args(argv).presets
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(presets), figsize=(4.2 * len(presets), 6.5), squeeze=False, sharey="row")
    print("| preset | joint | step overshoot | damping ratio | rise 10-90 % (ms) | settling 2 % (ms) | "
          "amplitude ratio at 1 Hz | -3 dB bandwidth (Hz) |")
    print("|---|---|---|---|---|---|---|---|")
    for col, preset in enumerate(presets):
        for j in range(1, 5):
            curve = step_curve(preset, j)
            s = step_response(preset, j, curve)
            ratios = [amplitude_ratio(preset, j, f) for f in FREQUENCIES]
            print(f"| {preset} | {j} | {100 * s['overshoot']:.1f} % | {s['zeta']:.2f} | {1e3 * s['rise_s']:.0f} | "
                  f"{1e3 * s['settling_s']:.0f} | {ratios[0]:.3f} | {bandwidth(ratios):.1f} |", flush=True)
            axes[0, col].plot(1e3 * curve[0], np.degrees(curve[1]), label=f"joint {j}")
            axes[1, col].semilogx(FREQUENCIES, ratios, "o-", label=f"joint {j}")
        axes[0, col].axhline(STEP_DEG, color="0.5", lw=0.8)
        axes[0, col].set(title=f"{preset}: {STEP_DEG:g} deg step", xlabel="t (ms)", xlim=(0, 1e3 * STEP_TIME))
        axes[1, col].axhline(1 / math.sqrt(2), color="0.5", lw=0.8, ls=":")
        axes[1, col].axhline(1.0, color="0.5", lw=0.8)
        axes[1, col].set(title=f"{preset}: paper-gait amplitude", xlabel="f (Hz)")
    axes[0, 0].set_ylabel("joint angle (deg)")
    axes[1, 0].set_ylabel("amplitude ratio")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Servo loop on the bounded pike's joints (fish free in still water, one joint commanded)")
    fig.tight_layout()
    out = ROOT / "docs" / "servo_loop.png"
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
