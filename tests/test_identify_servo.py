"""`robofish identify servo`: Servo.fmu's parameters come back from a bench log that
Servo.fmu itself made (with the sensors' noise and quantisation), within the tolerances of
docs/servo_identification.md; the table they make runs in a scenario; a bad log gets one
line and status 2."""
from __future__ import annotations

import json
import math
import subprocess
import sys
import tomllib

import numpy as np
import pytest

from robofish_cosim.cli import main as cli
from robofish_cosim.cosim.servo_system import SERVO_PRESETS
from robofish_cosim.experiments.servo_identification.bench_file import Bench, bench_text
from robofish_cosim.experiments.servo_identification.bench_log import read_log
from robofish_cosim.experiments.servo_identification.servo_model import simulate_loop, thermal_load_of
from robofish_cosim.experiments.servo_identification.bench import (BenchRig, SensorNoise, bench_protocol, simulate_bench,
                                                    write_log)
from robofish_cosim.paths import ROOT

#: The servo on the bench: not the preset the fit starts from (every identified value
#: differs from the standard preset's), its winding fast (4 s) so that the hot phase is short.
#: The datasheet's figures (known to the fit) are the preset's, whatever they are.
STALL = SERVO_PRESETS["standard"]["stall_torque"]
TRUTH = {"saturation_error": 0.12, "derivative_time": 0.002, "viscous_friction": 0.03, "coulomb_friction": 0.08,
         "armature": 0.02, "continuous_torque": 0.4 / 1.5 * STALL, "thermal_time_constant": 4.0,
         "derate_start": 0.85}
#: docs/servo_identification.md, "Tolerances": relative, except derate_start and
#: derivative_time (absolute, 1 and s).
TOLERANCE = {"saturation_error": 0.05, "viscous_friction": 0.10, "coulomb_friction": 0.10, "armature": 0.10,
             "continuous_torque": 0.05, "thermal_time_constant": 0.10}
ABSOLUTE = {"derate_start": 0.03, "derivative_time": 0.001}
NOISE = SensorNoise(encoder_counts=4096, current_lsb=0.001, current_noise=0.005, temperature_lsb=1.0)
#: The spring takes the protocol's hold (0.8x stall) at 0.6 rad: 2 N m/rad for a 1.5 N m servo.
#: The simulated drive holds each torque over its 1 ms step (torque_hold).
RIG = BenchRig(load_inertia=0.03, spring=0.8 * STALL / 0.6, torque_constant=1.7, ambient=22.0, allowed_rise=55.0,
               torque_hold=0.001)


def one_line(capsys, prefix: str) -> str:
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    lines = [ln for ln in err.splitlines() if ln.startswith(prefix)]
    assert len(lines) == 1 and not out.strip(), (out, err)   # errors are one line on stderr
    return lines[0]


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    """The protocol run on Servo.fmu with TRUTH, logged with NOISE: (folder, log, bench file)."""
    folder = tmp_path_factory.mktemp("bench")
    servo = {**SERVO_PRESETS["standard"], **TRUTH}
    t, command = bench_protocol(servo, RIG)
    sim = simulate_bench(t, command, RIG, "standard", noise=NOISE, seed=3, **TRUTH)
    log = write_log(folder / "bench_log.csv", sim)
    known = {k: SERVO_PRESETS["standard"][k] for k in ("stall_torque", "no_load_speed", "backlash")}
    bench_file = folder / "bench.toml"
    bench_file.write_text(bench_text(Bench(RIG, "standard", known, has_thermal=True)))
    return folder, log, bench_file, sim


@pytest.fixture(scope="module")
def identified(bench):
    folder, log, bench_file, _ = bench
    out = folder / "out"
    assert cli(["identify", "servo", str(log), "--bench", str(bench_file), "--out", str(out)]) == 0
    return out, json.loads((out / "identification.json").read_text())


def test_the_simulated_bench_is_servo_fmu_on_its_load(bench):
    """The log's motor torque is the FMU's: at rest after the cool-down the motor torque is
    what holds the arm, and the winding's heat follows the FMU's copper loss (the thermal
    load reached the limit and derated: the hold really exercised the thermal model)."""
    _, _, _, sim = bench
    t = sim["time"]
    # the hold (from 25.9 s, one thermal time constant) heats the winding to its limit, where
    # the derated drive holds the spring with exactly the continuous torque; the rest cools it
    hold_end = (t > 25.9 + 0.8 * TRUTH["thermal_time_constant"]) & (t < 25.9 + TRUTH["thermal_time_constant"])
    assert np.all(sim["thermal_load"][hold_end] > 0.97)
    np.testing.assert_allclose(sim["motor_torque"][hold_end], TRUTH["continuous_torque"], rtol=0.03)
    assert sim["thermal_load"][-1] < 0.1
    # the fit's equations are Servo.fmu's: its winding from the motor torque, and the loop on
    # the rig from the command (within two encoder counts: the FMU's torque output already
    # has the limit of the step's end while derating)
    servo = {**SERVO_PRESETS["standard"], **TRUTH}
    h = float(sim["time"][1] - sim["time"][0])
    load = thermal_load_of(sim["motor_torque"], h, TRUTH["continuous_torque"], TRUTH["thermal_time_constant"], 0.0)
    np.testing.assert_allclose(load, sim["thermal_load"], atol=0.01)
    angle = simulate_loop(sim["time"], sim["command"], RIG, servo, servo["stall_torque"] / servo["no_load_speed"],
                          sim["thermal_load"])
    assert np.max(np.abs(angle - sim["angle_true"])) < 2 * 2 * math.pi / 4096
    # noise as asked: the encoder in 4096 counts, the temperature in whole degrees
    count = 2 * math.pi / 4096
    np.testing.assert_allclose(sim["angle"] / count, np.round(sim["angle"] / count), atol=1e-9)
    assert np.all(sim["temperature"] == np.round(sim["temperature"]))


def test_parameters_come_back_within_the_tolerances(identified):
    _, report = identified
    p = report["parameters"]
    for name, tol in TOLERANCE.items():
        assert p[name]["how"] == "fitted"
        rel = (p[name]["value"] - TRUTH[name]) / TRUTH[name]
        assert abs(rel) < tol, f"{name}: {p[name]['value']:.5g} against {TRUTH[name]:.5g} ({100 * rel:+.1f} %)"
        assert 0.0 < p[name]["sigma"] < tol * TRUTH[name]
    for name, tol in ABSOLUTE.items():
        assert abs(p[name]["value"] - TRUTH[name]) < tol, (name, p[name]["value"])
    # the copper loss that holds the winding at its limit (P_cont, the brief's 10 %) and the
    # thermal resistance it means for the bench's allowed rise
    b_e = STALL / SERVO_PRESETS["standard"]["no_load_speed"]
    p_cont = TRUTH["continuous_torque"] ** 2 / b_e
    assert report["derived"]["continuous_copper_loss [W]"] == pytest.approx(p_cont, rel=0.10)
    assert report["derived"]["thermal_resistance [K/W]"] == pytest.approx(RIG.allowed_rise / p_cont, rel=0.10)
    # what the bench file gives is used as it is, not fitted
    assert p["stall_torque"] == {"value": STALL, "sigma": None, "unit": "N.m", "how": "known"}
    # the identified servo simulated from the command tracks the logged angle to ~2 encoder counts
    assert report["residuals"]["closed_loop_rms_angle [rad]"] < 2 * 2 * math.pi / 4096


def test_the_servo_table_runs_in_a_scenario(identified, tmp_path):
    from robofish_cosim.experiments.single_run.run import run_scenario
    from robofish_cosim.scenario import load_scenario
    out, report = identified
    table = (out / "servo_table.toml").read_text()
    servo = tomllib.loads(table)["servo"]
    assert servo["preset"] == "standard"
    assert servo["armature"] == pytest.approx(report["parameters"]["armature"]["value"])
    scenario = tmp_path / "identified.toml"
    scenario.write_text('name = "identified"\nduration = 0.2\n\n' + table)
    sc = load_scenario(scenario)
    for name in ("saturation_error", "armature", "viscous_friction", "continuous_torque", "thermal_time_constant"):
        assert sc.parameters["servo"][f"{name}[4]"] == pytest.approx(report["parameters"][name]["value"])
    assert sc.parameters["servo"]["derate_start"] == pytest.approx(report["parameters"]["derate_start"]["value"])
    run_scenario(scenario, tmp_path / "run", duration=0.2, trace=False, plots=False)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["steps"] == 20


def test_without_temperature_the_thermal_parameters_are_the_presets(bench, tmp_path, capsys):
    folder, log, bench_file, sim = bench
    no_temp = tmp_path / "log.csv"
    write_log(no_temp, {k: v for k, v in sim.items() if k != "temperature"})
    out = tmp_path / "out"
    assert cli(["identify", "servo", str(no_temp), "--bench", str(bench_file), "--out", str(out)]) == 0
    assert "note: thermal: no temperature column" in capsys.readouterr().out
    p = json.loads((out / "identification.json").read_text())["parameters"]
    assert p["thermal_time_constant"] == {"value": 390.0, "sigma": None, "unit": "s", "how": "preset"}
    table = tomllib.loads((out / "servo_table.toml").read_text())["servo"]
    assert "derate_start" not in p and "derate_start" not in table
    assert abs(p["armature"]["value"] / TRUTH["armature"] - 1) < TOLERANCE["armature"]


def test_a_log_at_200_hz_of_the_1_khz_drive(bench, tmp_path):
    """Every fifth sample: the drive still holds its torque 1 ms (torque_hold), not a log
    interval, and the parameters still come back."""
    folder, log, bench_file, sim = bench
    slow = tmp_path / "log.csv"
    write_log(slow, {k: v[::5] for k, v in sim.items()})
    out = tmp_path / "out"
    assert cli(["identify", "servo", str(slow), "--bench", str(bench_file), "--out", str(out)]) == 0
    p = json.loads((out / "identification.json").read_text())["parameters"]
    for name, tol in TOLERANCE.items():
        assert abs(p[name]["value"] / TRUTH[name] - 1) < tol, (name, p[name]["value"])


def test_a_torque_column_in_place_of_the_current(bench, tmp_path):
    """The motor's torque as the servo reports it (N m), no torque constant needed."""
    folder, log, bench_file, sim = bench
    torque_log = tmp_path / "log.csv"
    rng = np.random.default_rng(0)
    write_log(torque_log, {**{k: v for k, v in sim.items() if k != "current"},
                           "torque": sim["motor_torque"] + rng.normal(0.0, 0.005, len(sim["time"]))})
    no_kt = tmp_path / "bench.toml"
    no_kt.write_text("".join(ln for ln in bench_file.read_text().splitlines(keepends=True)
                             if not ln.startswith("torque_constant")))
    out = tmp_path / "out"
    assert cli(["identify", "servo", str(torque_log), "--bench", str(no_kt), "--out", str(out)]) == 0
    p = json.loads((out / "identification.json").read_text())["parameters"]
    for name in ("saturation_error", "armature", "continuous_torque"):
        assert abs(p[name]["value"] / TRUTH[name] - 1) < TOLERANCE[name], name


# ---------------------------------------------------------------------- bad logs

def _csv(path, header, rows):
    path.write_text(",".join(header) + "\n" + "".join(",".join(f"{x:.6g}" if isinstance(x, float) else str(x)
                                                                for x in r) + "\n" for r in rows))
    return path


HEADER = ["time [s]", "command [rad]", "angle [rad]", "current [A]"]


def _rows(n=5000, h=0.001):
    t = np.arange(n) * h
    cmd = 0.3 * np.sin(2 * np.pi * t)
    return [[float(a), float(b), float(0.9 * b), float(0.1 * b)] for a, b in zip(t, cmd)]


def _refused(capsys, tmp_path, log, bench_file, expected):
    out = tmp_path / "out"
    assert cli(["identify", "servo", str(log), "--bench", str(bench_file), "--out", str(out)]) == 2
    assert one_line(capsys, "robofish identify servo:") == f"robofish identify servo: {log}: {expected}"
    assert not out.exists()


def test_missing_columns_name_the_missing_and_the_found(bench, tmp_path, capsys):
    log = _csv(tmp_path / "log.csv", ["time [s]", "angle [rad]", "pwm [1]"], [[0.0, 0.0, 0.0]])
    _refused(capsys, tmp_path, log, bench[2], "missing columns command, current or torque "
                                              "(found: time [s], angle [rad], pwm [1])")


def test_a_short_log_is_refused(bench, tmp_path, capsys):
    log = _csv(tmp_path / "log.csv", HEADER, _rows(300))
    _refused(capsys, tmp_path, log, bench[2], "300 rows over 0.299 s: too short to identify a servo (expected at "
                                              "least 1000 rows and 4 s: the protocol's steps and sweep)")


def test_time_going_back_names_its_line(bench, tmp_path, capsys):
    rows = _rows()
    rows[41][0], rows[42][0] = rows[42][0], rows[41][0]   # data rows 41, 42: lines 43, 44
    log = _csv(tmp_path / "log.csv", HEADER, rows)
    _refused(capsys, tmp_path, log, bench[2], "line 44: time 0.041 s is not after the previous row's 0.042 s "
                                              "(time must increase)")


def test_a_nan_names_its_line_and_column(bench, tmp_path, capsys):
    rows = _rows()
    rows[9][2] = "nan"
    log = _csv(tmp_path / "log.csv", HEADER, rows)
    _refused(capsys, tmp_path, log, bench[2], "line 11, column 'angle [rad]': nan (expected a finite number)")


def test_a_constant_command_is_no_excitation(bench, tmp_path, capsys):
    rows = [[r[0], 0.2, 0.2, 0.0] for r in _rows()]
    log = _csv(tmp_path / "log.csv", HEADER, rows)
    _refused(capsys, tmp_path, log, bench[2], "the command is constant (it spans 0 rad): no excitation (expected "
                                              "the protocol's steps and sine sweep, spanning at least 0.02 rad)")


def test_an_angle_that_does_not_follow_is_no_excitation(bench, tmp_path, capsys):
    rows = [[r[0], r[1], 0.0, r[3]] for r in _rows()]   # an unpowered servo: the command moves, the arm not
    log = _csv(tmp_path / "log.csv", HEADER, rows)
    _refused(capsys, tmp_path, log, bench[2], "the angle moves faster than 0.05 rad/s in only 0 samples: no "
                                              "excitation of the load (is the servo powered, the angle column the "
                                              "servo's?)")


def test_an_unknown_unit_is_refused(bench, tmp_path, capsys):
    log = _csv(tmp_path / "log.csv", ["time [s]", "command [rad]", "angle [furlong]", "current [A]"], _rows())
    _refused(capsys, tmp_path, log, bench[2], "column 'angle [furlong]': unknown unit 'furlong' (expected one of "
                                              "rad, deg)")


def test_units_are_converted(tmp_path):
    rows = [[1e3 * r[0], math.degrees(r[1]), math.degrees(r[2]), 1e3 * r[3]] for r in _rows()]
    log = read_log(_csv(tmp_path / "log.csv", ["time [ms]", "command [deg]", "angle [deg]", "current [mA]"], rows))
    ref = np.array(_rows())
    for i, name in enumerate(("time", "command", "angle", "current")):
        np.testing.assert_allclose(log[name], ref[:, i], rtol=1e-5, atol=1e-9)


def test_a_current_without_a_torque_constant_is_refused(tmp_path, capsys):
    log = _csv(tmp_path / "log.csv", HEADER, _rows())
    bench_file = tmp_path / "bench.toml"
    bench_file.write_text("[load]\ninertia = 0.03\n")
    assert cli(["identify", "servo", str(log), "--bench", str(bench_file), "--out", str(tmp_path / "o")]) == 2
    assert one_line(capsys, "robofish identify servo:") == (
        f"robofish identify servo: {log}: the log has a current column but the bench file gives no [sensors] torque_constant "
        "(N m/A at the output) to turn it into the motor's torque")


def test_a_bad_bench_file_names_its_key(bench, tmp_path, capsys):
    bench_file = tmp_path / "bench.toml"
    bench_file.write_text("[load]\ninertia = -1\n")
    assert cli(["identify", "servo", str(bench[1]), "--bench", str(bench_file), "--out", str(tmp_path / "o")]) == 2
    assert one_line(capsys, "robofish identify servo:") == (
        f"robofish identify servo: {bench_file}: load.inertia = -1: expected a number in (0, 10] (kg m2)")


def test_the_command_refuses_a_bad_log_in_one_line_and_status_2(bench, tmp_path):
    """As a process: the `robofish` command's error boundary, no traceback."""
    log = _csv(tmp_path / "log.csv", ["time [s]", "command [rad]"], [[0.0, 0.0]])
    proc = subprocess.run([sys.executable, "-m", "robofish_cosim.cli", "identify", "servo", str(log), "--bench",
                           str(bench[2]), "--out", str(tmp_path / "o")], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip() == (f"robofish identify servo: {log}: missing columns angle, current or torque "
                                   f"(found: time [s], command [rad])")
    assert not proc.stdout.strip()


def test_simulate_plans_a_protocol_and_reports_the_truth(tmp_path, capsys):
    """--simulate: the preset on the default rig, logged and fitted; the report has the truth."""
    out = tmp_path / "plan"
    assert cli(["identify", "servo", "--simulate", "--preset", "high_torque", "--thermal-time-constant", "3",
                "--out", str(out)]) == 0
    assert (out / "bench_log.csv").is_file() and (out / "bench.toml").is_file()
    report = json.loads((out / "identification.json").read_text())
    assert report["truth"]["armature"] == SERVO_PRESETS["high_torque"]["armature"]
    for name in ("saturation_error", "armature", "continuous_torque", "thermal_time_constant"):
        assert abs(report["relative_error"][name]) < TOLERANCE[name], name
    assert "true" in capsys.readouterr().out


@pytest.mark.parametrize("column, scale, what", [("current [A]", 0.0, "mechanics fit leaves"),
                                                 ("current [A]", -1.0, "mechanics fit"),
                                                 ("angle [rad]", -1.0, "fit")])
def test_a_log_the_model_cannot_explain_is_refused_not_clamped(bench, tmp_path, capsys, column, scale, what):
    """A torque that does not drive the angle (no current logged, a reversed sign) gets one
    line naming the stage and what to check, and no servo table."""
    _, log, bench_file, _ = bench
    lines = log.read_text().splitlines()
    header = lines[0].split(",")
    k = header.index(column)
    rows = [ln.split(",") for ln in lines[1:]]
    for r in rows:
        r[k] = repr(scale * float(r[k]))
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join([lines[0]] + [",".join(r) for r in rows]) + "\n")
    out = tmp_path / "o"
    assert cli(["identify", "servo", str(bad), "--bench", str(bench_file), "--out", str(out)]) == 2
    line = one_line(capsys, "robofish identify servo:")
    assert what in line and "check the sign" in line, line
    assert not (out / "servo_table.toml").exists()
