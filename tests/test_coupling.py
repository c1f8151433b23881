"""The servo-pike two-way coupling (docs/accuracy.md, "Servo coupling"): the chosen scheme
(the servo hands the pike its torque law, servo_system.SERVO_CONNECTIONS) against a
monolithic fine-step reference of the same equations (tests/c/monolithic.c), the plain
explicit coupling for contrast, and the coupled N-CPG -> servo -> pike system."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from robofish_cosim.cosim.fmu_errors import FMUError
from robofish_cosim.cosim.servo_system import (PIKE_TORQUE_DRIVEN, SERVO_CONNECTIONS, SERVO_ORDER, SERVO_SYSTEM,
                                               servo_parameters)

ROOT = Path(__file__).resolve().parent.parent
H = 0.01
REF_DT = 2.5e-4   # the reference changes by 1e-7 (relative) from 1e-4 to 5e-4


def _study():
    spec = importlib.util.spec_from_file_location("docs_servo_study", ROOT / "studies" / "servo_coupling.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


study = _study()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    exe = study.build_monolithic(tmp_path_factory.mktemp("monolithic"))
    cache = {}

    def ref(preset):
        if preset not in cache:
            cache[preset] = study.monolithic(exe, preset, dt=REF_DT)
        return cache[preset]
    return ref


@pytest.mark.parametrize("preset", ["standard", "high_torque"])
def test_chosen_coupling_matches_the_monolithic_reference_at_10ms(reference, preset):
    """Default settings (10 ms, the pike's dt = 1 ms): mean forward speed, lateral range,
    mechanical and electrical power within 1 % of the monolithic solution (measured:
    below 1e-5 relative; the issue's bound is 1 %, this test's 0.1 %)."""
    ref = reference(preset)
    err = study.cosim(preset, H) / ref - 1
    print(f"{preset}: reference u, range v, P_mech, P_el = {ref}; relative error {err}")
    assert np.all(np.abs(err) < 1e-3), err


def test_chosen_coupling_stays_accurate_to_50ms(reference):
    err = study.cosim("high_torque", 0.05) / reference("high_torque") - 1
    assert np.all(np.abs(err[[0, 2, 3]]) < 0.01), err


def test_the_plain_explicit_coupling_is_not_enough(reference):
    """The torque of the step's start held over the step: first-order error (0.7 % in
    mechanical power and 1.0 % in electrical power for the high-torque servo at 10 ms, the
    error halving with h; the chosen coupling is within 0.01 %), and unstable for the ideal
    servo at 10 ms and for the high-torque servo at 50 ms."""
    ref = reference("high_torque")
    e10 = study.cosim("high_torque", 0.01, "explicit") / ref - 1
    e5 = study.cosim("high_torque", 0.005, "explicit") / ref - 1
    assert abs(e10[2]) > 0.005, e10
    assert 1.6 < e10[2] / e5[2] < 2.4, (e10, e5)       # first order in h
    for preset, h in (("ideal", 0.01), ("high_torque", 0.05)):
        with pytest.raises(FMUError, match="diverged"):
            study.cosim(preset, h, "explicit")
    study.cosim("ideal", 0.01)                          # the chosen coupling: stable


def test_servo_connections_close_the_loop_through_every_joint():
    law = {"kp", "kv", "torque_limit", "joint_damping", "joint_friction", "joint_armature", "deadband"}
    back = {"drive_power", "drive_torque_rms", "speed_rms", "saturation"}
    for i in range(1, 5):
        for v in law:
            assert (f"servo.{v}[{i}]", f"pike.{v}[{i}]") in SERVO_CONNECTIONS
        for v in back:
            assert (f"pike.{v}[{i}]", f"servo.{v}[{i}]") in SERVO_CONNECTIONS
        for v in ("theta", "dtheta", "ddtheta"):
            assert (f"ncpg.{v}[{i}]", f"pike.{v}[{i}]") in SERVO_CONNECTIONS
    assert SERVO_SYSTEM.names == list(SERVO_ORDER) == ["pike", "servo", "ncpg"]


def test_the_coupled_system_swims_and_accounts_for_its_energy():
    """N-CPG -> Servo (standard: Dynamixel MX-64) -> Pike -> Servo at 10 ms: it swims at
    the speed of the kinematic joints (0.30 m/s, the paper pike's calibration) within 5 %,
    since the servos track the command inside their torque limit, and over whole periods
    the electrical energy exceeds the mechanical work by the copper losses, friction and
    standby."""
    m = SERVO_SYSTEM.build(H, parameters={"pike": PIKE_TORQUE_DRIVEN, "servo": servo_parameters("standard")})
    try:
        m.initialize()
        m.step(800)
        rows = np.empty((200, len(m.signals)))
        m.step(200, record=rows)
        ix = m.signal_index
        u = rows[:, ix["pike.u"]].mean()
        work = sum(rows[-1, ix[f"pike.work[{i}]"]] - rows[0, ix[f"pike.work[{i}]"]] for i in range(1, 5))
        el = rows[-1, ix["servo.total_electrical_energy"]] - rows[0, ix["servo.total_electrical_energy"]]
        sat = [rows[-1, ix[f"servo.saturated_time[{i}]"]] for i in range(1, 5)]
        load = [rows[-1, ix[f"servo.thermal_load[{i}]"]] for i in range(1, 5)]
    finally:
        m.close()
    assert 0.285 < u < 0.315, u
    assert el > work > 0, (el, work)
    assert el > 2 * 4 * 1.2, el                          # at least the standby power
    assert sat == [0.0] * 4, sat
    # the paper's gait heats these servos towards an equilibrium below their allowed rise
    # (rms motor torque about 1 N m on this heavier pike against 1.2 N m continuous): after
    # 10 s of a 390 s time constant, below 1 - e^(-10/390) = 2.5 %
    assert all(0 < x < 1 - np.exp(-10 / 390) for x in load), load
