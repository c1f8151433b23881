"""The pike's internal step dt from an accuracy study (docs/accuracy.md, "The pike's
internal step").

Both modes in their coupled systems at the default 10 ms communication step, the N-CPG at
its 1 ms (the paper's control period) in every run; only the pike's dt changes, and the
run at dt = 0.1 ms is the reference:

  kinematic       system.PIKE_NCPG: N-CPG -> kinematic pike
  torque-driven   servo_system.SERVO_SYSTEM: N-CPG -> Servo.fmu (the standard, high_torque,
                  ideal and hobby presets) -> torque-driven pike -> Servo.fmu

Gaits: the paper's initial command (A = [10, 15, 20, 25] deg, lags [30, 15, 15] deg,
1 Hz) and the PSO optimum of the project (A = [56.4, 60, 60, 60] deg, lags [60, 39.2, 60]
deg), the fastest, widest-stroke gait the protocol meets.  Measured over 4 periods after
10 s: mean forward speed u, range of the lateral velocity v, mean mechanical power from the
work integrals (sum of work[k] over the window / its length).  Printed: relative errors
in %, and each run's wall time.

`--torque-step-max`: the torque-driven systems only, at the pike's default dt = 5 ms with
its torque_step_max (the largest RK4 step of the torque-driven mode) changed, against the
same reference: the check of the presets' steps (servo_system.TORQUE_STEP_MAX).  In the
main tables the torque-driven runs keep the pike's default torque_step_max of 1 ms, so
their rows above 1 ms repeat the 1 ms figures (docs/accuracy.md says where the rows above
1 ms were measured).

    python -m studies.pike_step [--torque-step-max] [--preset NAME ...]

`--preset NAME` (repeatable): the torque-driven systems of these presets only.
"""
from __future__ import annotations

import argparse
import math
from dataclasses import replace
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

from robofish_cosim.cosim.servo_system import PIKE_TORQUE_DRIVEN, PRESET_NAMES, SERVO_SYSTEM, servo_parameters
from robofish_cosim.cosim.system import CPG_INPUTS, PIKE_NCPG

H = 0.01
SETTLE, MEASURE = 10.0, 4.0
REF_DT = 1e-4
DTS = [5e-4, 1e-3, 2e-3, 2.5e-3, 5e-3, 1e-2]
STEP_MAXES = [1e-3, 2e-3, 2.5e-3, 5e-3]
DEG = math.pi / 180
GAITS = {"paper": ([10.0, 15.0, 20.0, 25.0], [30.0, 15.0, 15.0]),
         "PSO optimum": ([56.4, 60.0, 60.0, 60.0], [60.0, 39.2, 60.0])}
WORK = tuple(f"work[{i}]" for i in range(1, 5))
SYSTEMS = {"kinematic": (replace(PIKE_NCPG, record={**PIKE_NCPG.record, "pike": PIKE_NCPG.record["pike"] + WORK}), {}),
           **{f"torque-driven, {preset} servo": (SERVO_SYSTEM, {"pike": dict(PIKE_TORQUE_DRIVEN),
                                                               "servo": servo_parameters(preset)})
              for preset in PRESET_NAMES}}


def measure(system: str, gait: str, dt: float, torque_step_max: float | None = None) -> tuple[np.ndarray, float]:
    """(mean u, v range, mean mechanical power), wall seconds."""
    desc, params = SYSTEMS[system]
    params = {k: dict(v) for k, v in params.items()}
    params.setdefault("pike", {})["dt"] = dt
    if torque_step_max is not None:
        params["pike"]["torque_step_max"] = torque_step_max
    amplitudes, lags = GAITS[gait]
    m = desc.build(H, parameters=params)
    try:
        m.initialize()
        port = m.input_port("ncpg", list(CPG_INPUTS))
        values = np.array([m.value(f"ncpg.{v}") for v in CPG_INPUTS])
        values[:7] = np.array(amplitudes + lags) * DEG
        port.set(values)
        t0 = time.perf_counter()
        m.step(int(round(SETTLE / H)))
        rows = np.empty((int(round(MEASURE / H)) + 1, len(m.signals)))
        rows[0] = m.signals
        m.step(len(rows) - 1, record=rows[1:])
        wall = time.perf_counter() - t0
        u, v = rows[1:, m.index("pike.u")], rows[1:, m.index("pike.v")]
        work = sum(rows[:, m.index(f"pike.work[{i}]")] for i in range(1, 5))
        return np.array([u.mean(), np.ptp(v), (work[-1] - work[0]) / MEASURE]), wall
    finally:
        m.close()


def step_max_tables(presets: list[str] | None = None) -> None:
    print(f"torque-driven pike at dt = 5 ms, RK4 steps of at most torque_step_max, against dt = {REF_DT * 1e3:g} "
          f"ms; coupled at h = {H * 1e3:g} ms; errors in % (mean u / v range / mean power)")
    for system in (s for s in SYSTEMS if s != "kinematic"
                   and (presets is None or s.removeprefix("torque-driven, ").removesuffix(" servo") in presets)):
        for gait in GAITS:
            ref, _ = measure(system, gait, REF_DT)
            print(f"\n{system}, {gait} gait")
            print("| torque_step_max (ms) | mean u | v range | mean power | wall (s) |")
            print("|---:|---:|---:|---:|---:|")
            for step in STEP_MAXES:
                try:
                    got, wall = measure(system, gait, 5e-3, step)
                except Exception as e:  # a diverging run says so in the table
                    print(f"| {step * 1e3:g} | fails: {str(e).splitlines()[0][:80]} | | | |")
                    continue
                err = 100 * (got / ref - 1)
                print(f"| {step * 1e3:g} | {err[0]:+.4f} | {err[1]:+.4f} | {err[2]:+.4f} | {wall:.2f} |")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m studies.pike_step", description=__doc__.split("\n\n")[0])
    ap.add_argument("--torque-step-max", action="store_true",
                    help="the torque-driven systems only, at dt = 5 ms with torque_step_max changed")
    ap.add_argument("--preset", action="append", choices=PRESET_NAMES, metavar="NAME",
                    help=f"with --torque-step-max: the system of this preset only (repeatable; one of "
                         f"{', '.join(PRESET_NAMES)}; default: all)")
    args = ap.parse_args(argv)
    if args.torque_step_max:
        step_max_tables(args.preset)
        return
    print(f"pike dt against dt = {REF_DT * 1e3:g} ms; coupled at h = {H * 1e3:g} ms; errors in % "
          "(mean u / v range / mean power); wall time of the 14 s run")
    for system in SYSTEMS:
        for gait in GAITS:
            ref, _ = measure(system, gait, REF_DT)
            print(f"\n{system}, {gait} gait: reference u = {ref[0]:.4f} m/s, v range = {ref[1]:.4f} m/s, "
                  f"P = {ref[2]:.4f} W")
            print("| dt (ms) | mean u | v range | mean power | wall (s) |")
            print("|---:|---:|---:|---:|---:|")
            for dt in DTS:
                try:
                    got, wall = measure(system, gait, dt)
                except Exception as e:  # a diverging run says so in the table
                    print(f"| {dt * 1e3:g} | fails: {str(e).splitlines()[0][:80]} | | | |")
                    continue
                err = 100 * (got / ref - 1)
                print(f"| {dt * 1e3:g} | {err[0]:+.4f} | {err[1]:+.4f} | {err[2]:+.4f} | {wall:.2f} |")


if __name__ == "__main__":
    main()
