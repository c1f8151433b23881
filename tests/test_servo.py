"""Servo.fmu on its own: the DC motor's envelope, its electrical power, the winding
temperature and the thermal limit, the presets, and bad input.  By invariants and known
limits of a DC motor (fmu_src/servo/doc.md), not snapshots."""
from __future__ import annotations

import math
import re

import numpy as np
import pytest

from robofish_cosim.cosim.fmu import FMU
from robofish_cosim.cosim.fmu_errors import FMUError
from robofish_cosim.cosim.servo_system import PRESET_NAMES, SERVO_PRESETS, SERVO_SCALAR_PARAMETERS, servo_parameters
from robofish_cosim.paths import fmu_path

J = range(1, 5)
STD = SERVO_PRESETS["standard"]


@pytest.fixture(scope="module")
def servo_dir(tmp_path_factory):
    from fmpy import extract
    return extract(str(fmu_path("Servo")), str(tmp_path_factory.mktemp("servo")))


def servo(servo_dir, **params) -> FMU:
    f = FMU(fmu_path("Servo"), unzip_dir=servo_dir)
    f.initialize(parameters=params)
    return f


def per_joint(name, values):
    return {f"{name}[{i}]": float(v) for i, v in zip(J, values)}


def drive(f, u, omega, h=0.01, saturation=0.0):
    """One step in which the joint model integrated a constant loop torque u at speed omega."""
    u, omega = np.broadcast_to(u, 4), np.broadcast_to(omega, 4)
    f.set({**per_joint("drive_power", u * omega), **per_joint("drive_torque_rms", np.abs(u)),
           **per_joint("speed_rms", np.abs(omega)), **per_joint("saturation", np.broadcast_to(saturation, 4))})
    f.do_step(h)


def out(f, name):
    return np.array([f.get([f"{name}[{i}]"])[f"{name}[{i}]"] for i in J])


def test_the_law_handed_to_the_joint_model(servo_dir):
    f = servo(servo_dir, **servo_parameters("standard"))
    try:
        tau_s, w0 = STD["stall_torque"], STD["no_load_speed"]
        np.testing.assert_allclose(out(f, "kp"), tau_s / STD["saturation_error"], rtol=1e-15)
        np.testing.assert_allclose(out(f, "kv"), 0.0)
        np.testing.assert_allclose(out(f, "torque_limit"), tau_s)
        np.testing.assert_allclose(out(f, "joint_damping"), tau_s / w0 + STD["viscous_friction"], rtol=1e-15)
        np.testing.assert_allclose(out(f, "joint_friction"), STD["coulomb_friction"])
        np.testing.assert_allclose(out(f, "joint_armature"), STD["armature"])
        np.testing.assert_allclose(out(f, "deadband"), STD["backlash"] / 2)
        np.testing.assert_allclose(out(f, "torque_ff"), 0.0)
    finally:
        f.close()


@pytest.mark.parametrize("preset", ["standard", "high_torque"])
def test_full_duty_follows_the_datasheet_envelope(servo_dir, preset):
    """Explicit mode, error far beyond saturation, no friction: the torque at full duty is
    tau_s (1 - omega / omega_0), zero at the no-load speed; braking (omega < 0 against a
    positive duty) it exceeds stall, as a DC motor driven backwards does."""
    p = SERVO_PRESETS[preset]
    f = servo(servo_dir, **servo_parameters(preset, viscous_friction=0.0, coulomb_friction=0.0, backlash=0.0),
              explicit_torque=True)
    try:
        tau_s, w0 = p["stall_torque"], p["no_load_speed"]
        for frac in (0.0, 0.25, 0.5, 1.0, -0.5):
            omega = frac * w0
            f.set({**per_joint("command", [1.5] * 4), **per_joint("joint_speed", [omega] * 4)})
            f.do_step(0.01)
            np.testing.assert_allclose(out(f, "torque_ff"), tau_s * (1 - frac), rtol=1e-12, atol=1e-12)
        assert np.all(out(f, "kp") == 0) and np.all(out(f, "joint_armature") == p["armature"])
    finally:
        f.close()


def test_electrical_power_of_the_dc_motor(servo_dir):
    """Stall: P_el = P_cu = tau_s omega_0; no-load speed: P_el = standby, no copper loss;
    the maximum-power point (half torque at half speed) is 50 % efficient; P_el - P_cu is
    the motor's mechanical power (u - b_e omega) omega."""
    f = servo(servo_dir, **servo_parameters("standard"))
    try:
        tau_s, w0, sb = STD["stall_torque"], STD["no_load_speed"], STD["standby_power"]
        be = tau_s / w0
        drive(f, tau_s, 0.0)
        np.testing.assert_allclose(out(f, "electrical_power"), tau_s * w0 + sb, rtol=1e-12)
        np.testing.assert_allclose(out(f, "copper_loss"), tau_s * w0, rtol=1e-12)
        drive(f, tau_s, w0)
        np.testing.assert_allclose(out(f, "electrical_power"), sb, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(out(f, "copper_loss"), 0.0, atol=1e-12)
        drive(f, tau_s, w0 / 2)                 # torque (u - b_e omega) = tau_s / 2 at omega_0 / 2
        p_mech = (tau_s - be * w0 / 2) * w0 / 2
        np.testing.assert_allclose(out(f, "electrical_power") - sb, 2 * p_mech, rtol=1e-12)
        for u, om in ((0.7, 2.0), (-0.4, 3.0), (1.1, -1.5)):
            drive(f, u, om)
            np.testing.assert_allclose(out(f, "electrical_power") - sb - out(f, "copper_loss"), (u - be * om) * om,
                                       rtol=1e-12, atol=1e-12)
        energy = out(f, "electrical_energy")
        assert energy == pytest.approx([0.01 * (tau_s * w0 + sb + sb + 2 * p_mech + sb) + 0.01 * sum(
            (u * u / be - u * om + sb) for u, om in ((0.7, 2.0), (-0.4, 3.0), (1.1, -1.5)))] * 4, rel=1e-12)
        total = f.get(["total_electrical_energy"])["total_electrical_energy"]
        assert total == pytest.approx(energy.sum(), rel=1e-14)
    finally:
        f.close()


def test_winding_temperature_and_thermal_limit(servo_dir):
    """Holding the continuous torque brings the winding to its limit and no further;
    holding stall reaches the limit after -tau ln(1 - (tau_c / tau_s)^2) (15.9 s), with the
    torque limit tapered from derate_start on to the continuous torque."""
    tau_s, tau_c, tau_th = STD["stall_torque"], STD["continuous_torque"], STD["thermal_time_constant"]
    f = servo(servo_dir, **servo_parameters("standard"))
    try:
        for _ in range(50):
            drive(f, tau_c, 0.0, h=40.0)       # 2000 s = 5 time constants
        np.testing.assert_allclose(out(f, "thermal_load"), 1 - math.exp(-2000 / tau_th), rtol=1e-9)
    finally:
        f.close()
    f = servo(servo_dir, **servo_parameters("standard"))
    try:
        t_limit = -tau_th * math.log(1 - (tau_c / tau_s) ** 2)
        t_derate = -tau_th * math.log(1 - 0.9 * (tau_c / tau_s) ** 2)
        assert t_limit == pytest.approx(15.9, abs=0.05)
        h, t, limits = 0.1, 0.0, []
        while t < 20.0:
            drive(f, tau_s, 0.0, h=h)
            t += h
            limits.append((t, out(f, "torque_limit")[0], out(f, "thermal_load")[0]))
        t_arr, lim, load = map(np.array, zip(*limits))
        assert np.all(lim[t_arr < t_derate - h] == tau_s)
        assert np.all(lim[t_arr > t_limit + h] == tau_c)
        assert np.all(np.diff(lim) <= 0) and np.all(np.diff(load) > 0)
        i = np.searchsorted(load, 1.0)
        assert abs(t_arr[i] - t_limit) <= h
    finally:
        f.close()


@pytest.mark.parametrize("preset", sorted(SERVO_PRESETS))
def test_every_preset_is_a_valid_parameter_set(servo_dir, preset):
    f = servo(servo_dir, **servo_parameters(preset))
    try:
        drive(f, 0.5, 1.0)
        assert all(math.isfinite(v) for v in f.get([v.name for v in f.variables.values()
                                                     if v.causality == "output"]).values())
    finally:
        f.close()


def test_presets_name_only_servo_parameters(servo_dir):
    f = FMU(fmu_path("Servo"), unzip_dir=servo_dir)
    try:
        params = {n for n, v in f.variables.items() if v.causality == "parameter"}
        for preset in SERVO_PRESETS.values():
            assert set(servo_parameters(preset)) <= params
    finally:
        f.close()
    with pytest.raises(KeyError, match="expected one of"):
        servo_parameters("micro")


def test_scalar_servo_parameters_are_the_fmus_unindexed_parameters(servo_dir):
    """servo_parameters expands every other name to name[1..4]: the list must be exactly
    Servo.fmu's parameters without an index."""
    f = FMU(fmu_path("Servo"), unzip_dir=servo_dir)
    try:
        scalars = {n for n, v in f.variables.items() if v.causality == "parameter" and "[" not in n}
    finally:
        f.close()
    assert scalars == set(SERVO_SCALAR_PARAMETERS)
    p = servo_parameters("ideal", dt=0.002, explicit_torque=True, backlash=0.0, **{"armature[2]": 0.01})
    assert p["dt"] == 0.002 and p["explicit_torque"] is True and "dt[1]" not in p
    assert [p[f"backlash[{i}]"] for i in range(1, 5)] == [0.0] * 4 and p["armature[2]"] == 0.01


def test_presets_are_documented_with_their_values():
    """Every preset value is in doc.md's preset table (to the digits shown there)."""
    doc = (fmu_path("Servo").parent.parent / "fmu_src" / "servo" / "doc.md").read_text()
    rows = {m.group(1): m.group(2) for m in re.finditer(r"^\| (\w+) \| (.*)$", doc, re.M)}
    for name, preset in SERVO_PRESETS.items():
        for key, value in preset.items():
            assert key in rows, key
            shown = [float(x) for x in re.findall(r"(?<![\w.])-?\d+(?:\.\d+)?(?:e-?\d+)?", rows[key].split("|")[
                PRESET_NAMES.index(name)].strip() or "nan")]
            assert shown and any(math.isclose(value, x, rel_tol=5e-3) for x in shown), (name, key, value, shown)


@pytest.mark.parametrize("name,value", [("stall_torque[2]", 0.0), ("no_load_speed[1]", -1.0),
                                        ("saturation_error[3]", float("nan")), ("armature[4]", 11.0),
                                        ("drive_torque_rms[1]", -0.1), ("saturation[2]", 1.5)])
def test_bad_value_is_refused_naming_variable_value_and_range(servo_dir, name, value):
    f = FMU(fmu_path("Servo"), unzip_dir=servo_dir)
    try:
        with pytest.raises(FMUError, match=re.escape(name)) as e:
            f.set({name: value})
        assert "range" in str(e.value) or "finite" in str(e.value)
    finally:
        f.close()


def test_continuous_torque_above_stall_is_refused(servo_dir):
    f = FMU(fmu_path("Servo"), unzip_dir=servo_dir)
    try:
        over = STD["stall_torque"] + 1.0
        with pytest.raises(FMUError, match=rf"continuous_torque\[3\] = {over:g} N m exceeds stall_torque\[3\] = "
                                           rf"{STD['stall_torque']:g}"):
            f.initialize(parameters={"continuous_torque[3]": over})
    finally:
        f.close()
    f = servo(servo_dir)
    try:
        drive(f, 0.5, 1.0)
        below = 0.5 * STD["continuous_torque"]
        f.set({"stall_torque[1]": below})        # tunable: a fault below the continuous torque
        with pytest.raises(FMUError, match=rf"continuous_torque\[1\] = {STD['continuous_torque']:g} N m exceeds "
                                           rf"stall_torque\[1\] = {below:g}"):
            drive(f, 0.5, 1.0)
    finally:
        f.close()


def test_a_state_with_an_inconsistent_pair_restores_and_is_refused_at_the_step(servo_dir):
    """Found by the fuzzer: a state taken between the fmi2SetReal of an inconsistent
    (tunable) pair and the step that refuses it is one the model made: it must restore,
    and the restored instance refuses the step as the live one does."""
    f = servo(servo_dir)
    try:
        drive(f, 0.5, 1.0)
        f.set({"stall_torque[2]": 0.1})
        s = f.get_state()
        blob = f.serialize_state(s)
        f.set_state(s, f.time)
        f.free_state(s)
        r = f.deserialize_state(blob)
        f.set_state(r, f.time)
        f.free_state(r)
        with pytest.raises(FMUError, match=rf"continuous_torque\[2\] = {STD['continuous_torque']:g} N m exceeds "
                                           r"stall_torque\[2\] = 0.1"):
            drive(f, 0.5, 1.0)
    finally:
        f.close()


def test_serialized_state_continues_bit_identically(servo_dir):
    f = servo(servo_dir)
    try:
        for k in range(30):
            drive(f, 0.8 * math.sin(k / 5), 3 * math.cos(k / 7))
        s = f.get_state()
        blob = f.serialize_state(s)
        f.free_state(s)
        names = [n for n, v in f.variables.items() if v.causality == "output"]
        first = []
        for k in range(20):
            drive(f, 1.2, -2.0 + k / 10)
            first.append(f.get(names))
        r = f.deserialize_state(blob)
        f.set_state(r, 0.3)
        f.free_state(r)
        for k in range(20):
            drive(f, 1.2, -2.0 + k / 10)
            assert f.get(names) == first[k]
    finally:
        f.close()
