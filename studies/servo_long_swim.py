"""A gait swum for 20 minutes behind one servo preset (fmu_src/servo/doc.md, "The paper's
gait over 20 minutes"; issue 21): the bounded configuration (its coefficients, unsteady
fin) with the preset's servos, from rest, 1200 periods at 1 Hz.  Two windows: periods
5-25 (what a short experiment sees) and the last 60 periods (the last minute).  Per
window: net speed (task/metrics.py), the fraction of time each servo was at its torque
limit, each joint's amplitude as swum over the N-CPG's commanded amplitude, the windings'
thermal load at the window's end, the four servos' mean electrical power and the
electrical cost of transport.

    python -m studies.servo_long_swim [--preset NAME] [--amplitudes A1 A2 A3 A4] [--lags P1 P2 P3]

About 4-8 s per swim.  Defaults: the standard preset, the paper's initial gait
(A = [10, 15, 20, 25] deg, lags [30, 15, 15] deg).
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Sequence

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

from robofish_cosim.cosim.configurations import BOUNDED, configuration
from robofish_cosim.cosim.fish import PikeSystem, Swim
from robofish_cosim.cosim.servo_system import PRESET_NAMES, pike_torque_driven, servo_parameters
from robofish_cosim.task.command import CPGCommand
from robofish_cosim.task.paper import JOINTS

PAPER_AMPLITUDES_DEG = (10.0, 15.0, 20.0, 25.0)
PAPER_LAGS_DEG = (30.0, 15.0, 15.0)
FIRST, TOTAL, LAST = (5, 25), 1200, 60


def window(fish: PikeSystem, periods: int) -> dict:
    """The figures of the next `periods` periods of `fish`."""
    t0, before = fish.time, fish.master.signals.copy()
    swim = fish.run_periods(periods)
    t, rows = np.concatenate([[t0], swim.t]), np.vstack([before, swim.rows])
    w = Swim(t, rows, fish.master.signal_index)
    m = fish.window_metrics(t, rows)
    reached = np.array([np.ptp(w.signal(f"pike.joint_angle[{i}]")[1:]) for i in range(1, JOINTS + 1)])
    commanded = np.array([np.ptp(w.signal(f"ncpg.theta[{i}]")[1:]) for i in range(1, JOINTS + 1)])
    return {"net_speed": m["net_speed"], "saturation_fraction": list(m["saturation_fraction"]),
            "amplitude_ratio": list(reached / commanded),
            "thermal_load": [float(w.signal(f"servo.thermal_load[{i}]")[-1]) for i in range(1, JOINTS + 1)],
            "mean_electrical_power": m["mean_electrical_power"],
            "cost_of_transport_electrical": m["cost_of_transport_electrical"]}


def long_swim(preset: str = "standard", amplitudes_deg: Sequence[float] = PAPER_AMPLITUDES_DEG,
              lags_deg: Sequence[float] = PAPER_LAGS_DEG) -> tuple[dict, dict]:
    """(periods 5-25, the last 60 of 1200) of the gait in the bounded configuration behind
    `preset`'s servos."""
    kwargs = configuration(BOUNDED).system_arguments()
    kwargs["parameters"] = {"pike": {**kwargs["parameters"]["pike"], **pike_torque_driven(preset)},
                            "servo": servo_parameters(preset)}
    with PikeSystem(cpg=CPGCommand(tuple(amplitudes_deg), tuple(lags_deg), 1.0), **kwargs) as fish:
        fish.run_periods(FIRST[0], record=False)
        early = window(fish, FIRST[1] - FIRST[0])
        fish.run_periods(TOTAL - LAST - FIRST[1], record=False)
        late = window(fish, LAST)
    return early, late


def _row(label: str, w: dict) -> str:
    fmt = lambda xs: "[" + ", ".join(f"{x:.3f}" for x in xs) + "]"  # noqa: E731
    return (f"| {label} | {w['net_speed']:.3f} | {fmt(w['saturation_fraction'])} | {fmt(w['amplitude_ratio'])} | "
            f"{fmt(w['thermal_load'])} | {w['mean_electrical_power']:.2f} | {w['cost_of_transport_electrical']:.2f} |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m studies.servo_long_swim", description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="standard", choices=PRESET_NAMES)
    ap.add_argument("--amplitudes", type=float, nargs=4, default=list(PAPER_AMPLITUDES_DEG), metavar="DEG")
    ap.add_argument("--lags", type=float, nargs=3, default=list(PAPER_LAGS_DEG), metavar="DEG")
    args = ap.parse_args(argv)
    early, late = long_swim(args.preset, args.amplitudes, args.lags)
    print(f"{args.preset} servo, A = {args.amplitudes} deg, lags = {args.lags} deg, bounded configuration")
    print("| window | net speed (m/s) | saturation per joint | amplitude ratio per joint | thermal load at its end "
          "| P_el (W) | CoT_el |")
    print("|---|---|---|---|---|---|---|")
    print(_row(f"periods {FIRST[0]}-{FIRST[1]}", early))
    print(_row(f"last {LAST} of {TOTAL}", late))
    print(f"last minute / periods {FIRST[0]}-{FIRST[1]}: {late['net_speed'] / early['net_speed']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
