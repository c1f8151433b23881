"""The pike's torque-driven mode: joint angles and velocities integrated with the body
under joint torques (a 7-degree-of-freedom system).  Invariants and known limits: the
ideal stiff servo reproduces the kinematic pike, momentum and energy in vacuum, mirror
symmetry, the position actuator's limits, failures caught."""
from __future__ import annotations

import math
import re
import struct
from dataclasses import replace

import numpy as np
import pytest

from robofish_cosim.cosim.fmu import FMU
from robofish_cosim.cosim.fmu_errors import FMUError
from robofish_cosim.cosim.servo_system import IDEAL, PIKE_TORQUE_DRIVEN, SERVO_SYSTEM, servo_parameters
from robofish_cosim.cosim.system import PIKE_NCPG, PIKE_OUTPUTS
from robofish_cosim.paths import fmu_path
import test_fmu_safety as safety

DEG = math.pi / 180
H = 0.01
J = range(1, 5)
ENERGY = tuple(f"work[{i}]" for i in J) + ("hydro_work", "kinetic_energy")


def swim(system, parameters, settle=10.0, measure=2.0):
    """Rows of the signals over `measure` seconds after `settle` seconds, and their index."""
    m = system.build(H, parameters=parameters)
    try:
        m.initialize()
        m.step(int(round(settle / H)))
        rows = np.empty((int(round(measure / H)), len(m.signals)))
        m.step(len(rows), record=rows)
        return rows, m.signal_index
    finally:
        m.close()


def metrics(rows, index, measure=2.0):
    """Mean forward speed, range of lateral velocity over the last period, mean mechanical
    power from the work integrals (whole periods)."""
    u, v = rows[:, index["pike.u"]], rows[:, index["pike.v"]]
    work = sum(rows[:, index[f"pike.work[{i}]"]] for i in J)
    n = int(round(1.0 / H))
    return np.array([u.mean(), np.ptp(v[-n - 1:]), (work[-1] - work[0]) / (measure - H)])


KINEMATIC = replace(PIKE_NCPG, record={"pike": PIKE_OUTPUTS + ENERGY})


def analytic_gait(A_deg, lags_deg, ramp=2.0):
    """theta_i = s(t) A_i sin(2 pi t - phi_i) at 1 Hz with a C2 ramp s, and its exact rates."""
    A, w = np.asarray(A_deg) * DEG, 2 * math.pi
    phi = np.concatenate([[0.0], np.cumsum(lags_deg)]) * DEG

    def at(t):
        x = min(t / ramp, 1.0)
        s, s1, s2 = x**3 * (10 - 15 * x + 6 * x * x), 30 * x * x * (1 - x) ** 2 / ramp, 60 * x * (1 - x) * (1 - 2 * x) / ramp**2
        sn, cs = np.sin(w * t - phi), np.cos(w * t - phi)
        return np.concatenate([A * s * sn, A * (s1 * sn + s * w * cs), A * (s2 * sn + 2 * s1 * w * cs - s * w * w * sn)])
    return at


def prescribed_swim(gait, preset=None, settle=10.0, measure=2.0):
    """The pike under a prescribed gait: kinematic (preset None), or torque-driven through
    Servo.fmu with the gait as the servos' target; (u mean, range of v, mean power)."""
    joint = [f"{v}[{i}]" for v in ("theta", "dtheta", "ddtheta") for i in J]
    law = [f"{v}[{i}]" for v in ("kp", "kv", "torque_limit", "joint_damping", "joint_friction", "joint_armature",
                                 "deadband") for i in J]
    means = [f"{v}[{i}]" for v in ("drive_power", "drive_torque_rms", "speed_rms", "saturation") for i in J]
    p = FMU(fmu_path("Pike"))
    sv = FMU(fmu_path("Servo")) if preset else None
    try:
        pin, pout = p.buffer(joint), p.buffer(["u", "v"] + [f"work[{i}]" for i in J])
        pin.values[:] = gait(0.0)
        p.set_real(pin)
        if sv:
            sv.initialize(parameters=servo_parameters(preset))
            law_out, law_in = sv.buffer(law), p.buffer(law)
            mean_out, mean_in = p.buffer(means), sv.buffer(means)
            law_in.values[:] = sv.get_real(law_out)
            p.set_real(law_in)
        p.initialize(parameters=dict(PIKE_TORQUE_DRIVEN) if sv else {})
        n0, n1 = int(round(settle / H)), int(round(measure / H))
        rec = np.empty((n1, 6))
        for k in range(n0 + n1):
            pin.values[:] = gait(k * H)
            p.set_real(pin)
            p.do_step(H)
            if sv:
                mean_in.values[:] = p.get_real(mean_out)
                sv.set_real(mean_in)
                sv.do_step(H)
                law_in.values[:] = sv.get_real(law_out)
                p.set_real(law_in)
            if k >= n0:
                rec[k - n0] = p.get_real(pout)
    finally:
        p.close()
        if sv:
            sv.close()
    work = rec[:, 2:].sum(axis=1)
    n = int(round(1.0 / H))
    return np.array([rec[:, 0].mean(), np.ptp(rec[-n - 1:, 1]), (work[-1] - work[0]) / (measure - H)])


@pytest.mark.parametrize("gait", ["paper", "pso_optimum"])
def test_ideal_servo_reproduces_the_kinematic_pike(gait):
    """Torque-driven pike + Servo.fmu (ideal preset) against the kinematic pike, both
    following the same prescribed gait (the paper's, times the N-CPG's steady 1.053, and
    the PSO optimum of docs/results.md), at the default 10 ms step: mean forward speed,
    range of lateral velocity and mechanical power (from the work integrals) within 1 %
    (measured: at most 0.16 %)."""
    A, lags = ((10.0, 15.0, 20.0, 25.0), (30.0, 15.0, 15.0)) if gait == "paper" else \
        ((56.4, 60.0, 60.0, 60.0), (60.0, 39.2, 60.0))
    g = analytic_gait(1.053 * np.array(A), lags)
    kin, tor = prescribed_swim(g), prescribed_swim(g, IDEAL)
    err = tor / kin - 1
    print(f"{gait}: kinematic u, range v, P = {kin}; ideal servo {tor}; relative {err}")
    assert np.all(np.abs(err) < 0.01), err


def test_ideal_servo_in_the_coupled_system_at_the_paper_gait():
    """The same limit in the coupled systems (N-CPG -> pike, N-CPG -> servo -> pike) at the
    paper's initial gait.  (At the PSO optimum the kinematic system differs from the
    servo system by 2.4 % in lateral range: the N-CPG's dtheta output leads its theta by
    half its 1 ms Euler step, which the kinematic pike takes as the joints' rate, while a
    torque-driven joint's rate is its angle's derivative; docs/accuracy.md.)"""
    kin = metrics(*swim(KINEMATIC, {}))
    tor = metrics(*swim(SERVO_SYSTEM, {"pike": PIKE_TORQUE_DRIVEN, "servo": servo_parameters(IDEAL)}))
    err = tor / kin - 1
    print(f"kinematic u, range v, P = {kin}; ideal servo {tor}; relative {err}")
    assert np.all(np.abs(err) < 0.01), err


def pike(**params) -> FMU:
    f = FMU(fmu_path("Pike"))
    f.set({k: v for k, v in params.items() if not k.startswith("_")})
    return f


def joint_inputs(f, names, values):
    f.set({f"{n}[{i}]": float(v) for n, vals in zip(names, values) for i, v in zip(J, vals)})


def run(f, T, per_step=None, outputs=("x", "y", "psi", "u", "v", "r", "com_x", "com_y") + ENERGY):
    n = int(round(T / H))
    rec = np.empty((n + 1, len(outputs)))
    rec[0] = list(f.get(outputs).values())
    for k in range(n):
        if per_step:
            per_step(f, k * H)
        f.do_step(H)
        rec[k + 1] = list(f.get(outputs).values())
    return {name: rec[:, j] for j, name in enumerate(outputs)}


def test_vacuum_conserves_momentum_and_energy():
    """rho = 0, the joints driven by their position actuators: joint torques are internal,
    so the centre of mass stays put while the head recoils, and the servos' work on the
    links is the change of the fish's kinetic energy (no water)."""
    f = pike(rho=0.0, torque_driven=True)
    try:
        position_actuator(f)
        f.initialize()
        r = run(f, 4.0, gait_targets())
    finally:
        f.close()
    drift = np.hypot(r["com_x"] - r["com_x"][0], r["com_y"] - r["com_y"][0]).max()
    assert drift < 1e-9, drift
    assert np.ptp(r["x"]) > 1e-3 and np.ptp(r["psi"]) > 0.05
    work = sum(r[f"work[{i}]"] for i in J)
    dke = r["kinetic_energy"] - r["kinetic_energy"][0]
    assert np.abs(r["hydro_work"]).max() == 0.0
    assert np.abs(work - dke).max() < 1e-6 * np.abs(dke).max(), np.abs(work - dke).max()


def test_at_rest_without_torque_nothing_moves():
    f = pike(torque_driven=True)
    try:
        f.initialize()
        r = run(f, 1.0)
    finally:
        f.close()
    for k in ("x", "y", "psi", "u", "v", "r", "kinetic_energy", "hydro_work"):
        assert np.all(r[k] == 0.0), k


def test_a_damped_joint_dissipates_its_energy():
    """Joint 4 released with a rate, only a damper on it: its energy goes into the damper
    and the water; work of the joint torque on the link = dissipated in the water + change
    of kinetic energy, and the motion dies out."""
    f = pike(torque_driven=True, **{"dtheta[4]": 3.0})
    try:
        joint_inputs(f, ["joint_damping"], [[0.0, 0.0, 0.0, 0.05]])
        f.initialize()
        r = run(f, 3.0, outputs=("kinetic_energy", "hydro_work", "work[4]", "joint_speed[4]"))
    finally:
        f.close()
    assert r["kinetic_energy"][-1] < 0.01 * r["kinetic_energy"][0]       # the fish coasts on slowly
    assert np.all(np.diff(r["kinetic_energy"]) <= 1e-15)
    assert r["work[4]"][-1] < 0 and r["hydro_work"][-1] > 0
    balance = r["work[4]"] - r["hydro_work"] - (r["kinetic_energy"] - r["kinetic_energy"][0])
    assert np.abs(balance).max() < 1e-6 * r["kinetic_energy"][0], np.abs(balance).max()


def position_actuator(f, kp=8.0, limit=1.5, damping=0.25, armature=0.03):
    joint_inputs(f, ["kp", "torque_limit", "joint_damping", "joint_armature"],
                 [[kp] * 4, [limit] * 4, [damping] * 4, [armature] * 4])


def gait_targets(sign=1.0):
    A = sign * np.array([10.0, 15.0, 20.0, 25.0]) * DEG
    lag = np.concatenate([[0.0], np.cumsum([30.0, 15.0, 15.0])]) * DEG

    def set_targets(f, t):
        w = 2 * math.pi
        s = min(t / 2.0, 1.0)
        ph = w * t - lag
        joint_inputs(f, ["theta", "dtheta", "ddtheta"],
                     [s * A * np.sin(ph), s * A * w * np.cos(ph), -s * A * w * w * np.sin(ph)])
    return set_targets


def test_mirrored_targets_mirror_the_trajectory():
    out = {}
    for sign in (1.0, -1.0):
        f = pike(torque_driven=True)
        try:
            position_actuator(f)
            f.initialize()
            out[sign] = run(f, 4.0, gait_targets(sign))
        finally:
            f.close()
    for k, s in (("x", 1), ("u", 1), ("y", -1), ("psi", -1), ("v", -1), ("r", -1)):
        np.testing.assert_allclose(out[-1.0][k], s * out[1.0][k], rtol=0, atol=1e-12, err_msg=k)


def test_the_actuator_stays_inside_its_torque_limit():
    """A weak actuator (0.4 N m) against the paper's gait: saturated part of the time, its
    torque never beyond the limit; the joints lag their targets."""
    f = pike(torque_driven=True)
    names = [f"{v}[{i}]" for v in ("drive_torque", "saturation", "joint_angle") for i in J] + ["theta[4]"]
    try:
        position_actuator(f, limit=0.4)
        f.initialize()
        r = run(f, 5.0, gait_targets(), outputs=tuple(names))
    finally:
        f.close()
    u = np.array([r[f"drive_torque[{i}]"] for i in J])
    sat = np.array([r[f"saturation[{i}]"] for i in J])
    assert np.abs(u).max() <= 0.4 + 1e-15
    assert 0.05 < sat[:, 300:].mean() < 0.95 and np.all((sat >= 0) & (sat <= 1))
    lag = np.abs(r["joint_angle[4]"][300:] - r["theta[4]"][300:]).max()
    assert lag > 5 * DEG, lag


def test_kinematic_mode_ignores_the_actuator_inputs():
    outs = []
    for kp in (0.0, 50.0):
        f = pike()
        try:
            joint_inputs(f, ["kp", "torque_ff"], [[kp] * 4, [kp] * 4])
            f.initialize()
            outs.append(run(f, 1.0, gait_targets()))
        finally:
            f.close()
    for k in outs[0]:
        np.testing.assert_array_equal(outs[0][k], outs[1][k], err_msg=k)


def test_too_stiff_an_actuator_is_caught_with_a_hint():
    f = pike(torque_driven=True)
    try:
        position_actuator(f, kp=1e7, limit=1e4, armature=0.0)
        f.initialize()
        with pytest.raises(FMUError, match=r"diverged at t = [0-9.e-]+ s.*too stiff for dt"):
            run(f, 1.0, gait_targets())
    finally:
        f.close()


def test_torque_driven_state_continues_bit_identically():
    f = pike(torque_driven=True)
    try:
        position_actuator(f)
        f.initialize()
        set_targets = gait_targets()
        run(f, 1.0, set_targets)
        th1 = f.get(["joint_angle[1]"])["joint_angle[1]"]
        s = f.get_state()
        blob = f.serialize_state(s)
        f.free_state(s)
        t = f.time
        first = run(f, 0.5, lambda f_, tt: set_targets(f_, t + tt))
        r = f.deserialize_state(blob)
        f.set_state(r, t)
        f.free_state(r)
        again = run(f, 0.5, lambda f_, tt: set_targets(f_, t + tt))
        for k in first:
            np.testing.assert_array_equal(again[k], first[k], err_msg=k)
        # a folded joint in a state is refused
        assert th1 != 0.0
        pos = [m.start() for m in re.finditer(re.escape(struct.pack("<d", th1)), blob)]
        assert pos
        bad = bytearray(blob)
        bad[pos[-1]:pos[-1] + 8] = struct.pack("<d", 4.0)
        assert not safety.accepted(f, safety.reseal(bytes(bad)))
    finally:
        f.close()
