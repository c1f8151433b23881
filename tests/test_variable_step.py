"""Any communication step > 0 (canHandleVariableCommunicationStepSize): a step that is not
a whole multiple of the internal step dt takes floor(h / dt) steps of dt and one shorter
last step, and ends exactly at t + h.

Each FMU (the NCPG, the pike kinematic and torque-driven, the servo) is run to T with
inputs that are functions of time set at every communication point, once with regular
10 ms steps and once with an irregular sequence (389 steps of 0.2 ms to 10 ms, one of 17 ms, most not a
multiple of 1 ms, and the issue's communication point at 1.0125 s).  The tolerance on the
end state is what the regular run itself is uncertain by: its distance to the same run at
dt / 2 (the internal discretisation) plus its distance to the run at a 1 ms
communication step (the communication-step error), twice over (the irregular run may sit
on the other side).  Neither run is the exact answer; an irregular run within that of the
regular one is as good as it.

The servos' work is an integral, not a state, and in the kinematic pike it includes the
impulsive corrections at every communication point (doc.md, "Inputs between steps"),
which cancel over a period on a regular grid but not on a random one: it is held to
the larger of that and 0.2 % of its value, the accuracy tests/test_energy.py asks of the work integrals at 10 ms
(measured here: 0.02 % kinematic, 0.17 % torque-driven, where the regular 10 ms run
itself is 0.48 % from the 1 ms one)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from robofish_cosim.cosim.fmu import FMU
from robofish_cosim.cosim.fmu_errors import FMUError
from robofish_cosim.paths import fmu_path
from test_fmu_safety import last_successful_time

DEG = math.pi / 180
J = range(1, 5)
T = 2.0
A = np.array([10.0, 15.0, 20.0, 25.0]) * DEG
LAG = np.concatenate([[0.0], np.cumsum([30.0, 15.0, 15.0])]) * DEG
W = 2 * math.pi


def gait(t: float) -> dict[str, float]:
    s = min(t / 1.0, 1.0)
    ph = W * t - LAG
    out = {}
    for i, (a, b, c) in enumerate(zip(s * A * np.sin(ph), s * A * W * np.cos(ph), -s * A * W * W * np.sin(ph))):
        out.update({f"theta[{i + 1}]": a, f"dtheta[{i + 1}]": b, f"ddtheta[{i + 1}]": c})
    return out


def servo_inputs(t: float) -> dict[str, float]:
    g = gait(t)
    out = {}
    for i in J:
        out.update({f"command[{i}]": g[f"theta[{i}]"], f"dcommand[{i}]": g[f"dtheta[{i}]"],
                    f"joint_angle[{i}]": 0.9 * g[f"theta[{i}]"], f"joint_speed[{i}]": 0.9 * g[f"dtheta[{i}]"],
                    f"drive_power[{i}]": 0.5 * abs(g[f"dtheta[{i}]"]), f"drive_torque_rms[{i}]": 0.3,
                    f"speed_rms[{i}]": abs(g[f"dtheta[{i}]"])})
    return out


def ncpg_inputs(t: float) -> dict[str, float]:
    a = 1.0 if t < 1.0 else 1.4      # the command changes half way
    return {f"amplitude[{i}]": a * x for i, x in zip(J, A)}


CASES = {
    "NCPG": ("NCPG", {}, ncpg_inputs, ["theta[1]", "theta[4]", "x[2]", "y[3]"]),
    "Pike": ("Pike", {}, gait, ["x", "y", "psi", "u", "v", "r", "work[4]"]),
    "Pike torque-driven": ("Pike", {"torque_driven": True, **{f"{n}[{i}]": v for n, v in (
        ("kp", 8.0), ("torque_limit", 1.5), ("joint_damping", 0.25), ("joint_armature", 0.03)) for i in J}},
        gait, ["x", "y", "psi", "u", "v", "joint_angle[4]", "work[4]"]),
    "Servo": ("Servo", {}, servo_inputs, ["thermal_load[4]", "electrical_energy[1]", "electrical_energy[4]"]),
}


def irregular_steps() -> list[float]:
    rng = np.random.default_rng(13)
    steps, t = [], 0.0
    while t < T - 0.0105:
        if abs(t - 1.0) < 0.006 and t < 1.0:
            h = 1.0125 - t                # the input event at 1.0125 s
        else:
            h = float(rng.uniform(0.2e-3, 10e-3))
        steps.append(h)
        t += h
    steps.append(T - t)
    return steps


def run(case: str, steps, dt_factor: float = 1.0) -> tuple[np.ndarray, float]:
    model, params, inputs, outputs = CASES[case]
    f = FMU(fmu_path(model))
    try:
        dt = float(f.variable("dt").start) * dt_factor
        f.set({**params, "dt": dt, **inputs(0.0)})
        f.initialize()
        t = 0.0
        for h in steps:
            f.set(inputs(t))
            f.do_step(h)
            t += h
        return np.array(list(f.get(outputs).values())), last_successful_time(f)
    finally:
        f.close()


@pytest.mark.parametrize("case", list(CASES))
def test_irregular_steps_end_where_regular_ones_do(case):
    steps = irregular_steps()
    assert abs(sum(steps) - T) < 1e-12 and min(steps) > 0
    assert sum(abs(h / 1e-3 - round(h / 1e-3)) > 1e-6 for h in steps) > len(steps) // 2
    regular, t_reg = run(case, [0.01] * int(round(T / 0.01)))
    irregular, t_irr = run(case, steps)
    half_dt, _ = run(case, [0.01] * int(round(T / 0.01)), dt_factor=0.5)
    fine_comm, _ = run(case, [0.001] * int(round(T / 0.001)))
    assert t_irr == pytest.approx(T, abs=1e-12) and t_reg == pytest.approx(T, abs=1e-12)
    names = CASES[case][3]
    tol = 2 * (np.abs(regular - half_dt) + np.abs(regular - fine_comm)) + 1e-12
    tol = np.where([n.startswith("work") for n in names], np.maximum(tol, 2e-3 * np.abs(regular)), tol)
    diff = np.abs(irregular - regular)
    print(f"\n{case}: |irregular - regular| / tolerance = "
          + ", ".join(f"{n} {d:.2g}/{t:.2g}" for n, d, t in zip(names, diff, tol)))
    assert np.all(diff <= tol), [(n, d, t) for n, d, t in zip(names, diff, tol) if d > t]


@pytest.mark.parametrize("model", ["NCPG", "Pike", "Servo"])
def test_a_step_shorter_than_dt_and_a_zero_step(model):
    f = FMU(fmu_path(model))
    try:
        f.initialize()
        f.do_step(0.25e-3)
        f.do_step(0.01)
        assert last_successful_time(f) == pytest.approx(0.01025, abs=1e-15)
        with pytest.raises(FMUError, match="must be > 0"):
            f.do_step(0.0)
        with pytest.raises(FMUError, match="shorter than 1e-09 of the internal step"):
            f.do_step(1e-15)      # rounding residue of an importer's time, not a step
        assert last_successful_time(f) == pytest.approx(0.01025, abs=1e-15)
    finally:
        f.close()
