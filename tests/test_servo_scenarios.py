"""Scenarios and the env with servos (issue 11, item 5): the `servo` key, servo faults,
the summary's saturation fraction and electrical power."""
from __future__ import annotations

import re

import numpy as np
import pytest

from robofish_cosim.cosim.fish import PikeSystem
from robofish_cosim.cosim.servo_system import SERVO_PRESETS
from robofish_cosim.experiments.single_run.run import run_scenario
from robofish_cosim.scenario import ScenarioError
from robofish_cosim.scenario.loader import parse_scenario

DURATION = 6.0  # s: 2 settle periods + 4 measured at the paper's 1 Hz


def _run(tmp_path, name, **doc):
    sc = parse_scenario({"name": name, "duration": DURATION, **doc})
    return run_scenario(sc, tmp_path / name, trace=False, plots=False).summary


@pytest.mark.parametrize("preset, saturates", [("standard", False), ("hobby", True)])
def test_servo_swims_and_reports_its_saturation(tmp_path, preset, saturates):
    """The standard servo (Dynamixel MX-64) carries the paper's gait inside its torque
    limit; the 1.5 N m hobby servo's resonant loop drives it into its limit."""
    s = _run(tmp_path, preset, servo=preset)
    assert s["status"] == "complete"
    (ph,) = s["phases"]
    assert ph["mean_forward_speed"] > 0.1
    assert len(ph["saturation_fraction"]) == 4
    assert all(0.0 <= f <= 1.0 for f in ph["saturation_fraction"])
    assert (max(ph["saturation_fraction"]) > 0.0) is saturates
    assert ph["mean_electrical_power"] > ph["mean_positive_power"] > 0
    assert s["settings"]["servo"] == preset


def test_ideal_servo_matches_kinematic(tmp_path):
    kin = _run(tmp_path, "kinematic", configuration="paper")
    ideal = _run(tmp_path, "ideal", servo="ideal", configuration="paper")
    assert "saturation_fraction" not in kin["phases"][0] and "servo" not in kin["settings"]
    u0, u1 = kin["phases"][0]["mean_forward_speed"], ideal["phases"][0]["mean_forward_speed"]
    assert abs(u1 - u0) <= 0.01 * abs(u0)


def test_no_servo_is_the_paper_system():
    from robofish_cosim.cosim.system import PIKE_NCPG
    sc = parse_scenario({"name": "k", "duration": 1.0, "configuration": "paper"})
    assert sc.system == PIKE_NCPG and sc.servo is None and set(sc.parameters) == {"pike", "ncpg"}


def test_the_default_is_the_bounded_configuration_with_the_standard_servo():
    sc = parse_scenario({"name": "k", "duration": 1.0})
    assert sc.configuration == "bounded" and sc.servo == "standard"
    assert list(sc.system.names) == ["pike", "servo", "ncpg"] and sc.parameters["pike"]["fin_unsteady"] is True
    with pytest.raises(ScenarioError, match=r"system\.base = 'pike_ncpg'.*configuration = 'paper'"):
        parse_scenario({"name": "k", "duration": 1.0, "system": {"base": "pike_ncpg"}})


@pytest.mark.parametrize("servo, key", [
    ("nope", "servo"),
    ({"preset": "huge"}, "servo.preset"),
    ({"stall_torque": 2.0}, "servo.preset"),
    ({"preset": "standard", "stall_torque": 1e6}, "servo.stall_torque"),
    ({"preset": "standard", "stall_torq": 1.0}, "servo.stall_torq"),
    ({"preset": "standard", "backlash[2]": 1.0}, "servo.backlash[2]"),
    ({"preset": "standard", "stall_torque": 0.1}, "servo.stall_torque"),  # below its continuous torque
    (3, "servo"),
])
def test_bad_servo_refused(servo, key):
    with pytest.raises(ScenarioError) as e:
        parse_scenario({"name": "b", "duration": 1.0, "servo": servo})
    assert f"<memory>: {key} = " in str(e.value) and "expected" in str(e.value)


def test_overrides_merge():
    sc = parse_scenario({"name": "o", "duration": 1.0, "configuration": "paper",
                         "servo": {"preset": "high_torque", "stall_torque[2]": 2.0},
                         "parameters": {"servo": {"stall_torque[3]": 3.0}, "pike": {"rho": 1010.0}}})
    p = sc.parameters["servo"]
    assert p["stall_torque[1]"] == SERVO_PRESETS["high_torque"]["stall_torque"]
    assert p["stall_torque[2]"] == 2.0 and p["stall_torque[3]"] == 3.0
    assert sc.parameters["pike"] == {"torque_driven": True, "rho": 1010.0}


@pytest.mark.parametrize("name, value", [("dt", 0.002), ("derate_start", 0.5), ("friction_velocity", 0.05),
                                         ("explicit_torque", False)])
def test_scalar_servo_parameter_takes_effect(name, value):
    """A Servo.fmu parameter that is one value for the four servos (no name[i]) is passed
    as it is, and the built servo has the value written."""
    sc = parse_scenario({"name": "s", "duration": 1.0, "servo": {"preset": "standard", name: value}})
    assert sc.parameters["servo"][name] == value and f"{name}[1]" not in sc.parameters["servo"]
    assert sc.parameters["servo"]["stall_torque[4]"] == SERVO_PRESETS["standard"]["stall_torque"]  # the preset's
    with PikeSystem(**sc.system_arguments()) as fish:
        servo = fish.master.fmus[fish.master.names.index("servo")]
        assert servo.get([name])[name] == value
        fish.run(steps=2, record=False)   # and the system steps with it


@pytest.mark.parametrize("name, value", [("dt", 0.5), ("dt", 0.0), ("derate_start", 1.0),
                                         ("friction_velocity", -1.0), ("explicit_torque", 2)])
def test_scalar_servo_parameter_out_of_range_is_one_line_error(name, value):
    with pytest.raises(ScenarioError) as e:
        parse_scenario({"name": "s", "duration": 1.0, "servo": {"preset": "standard", name: value}})
    msg = str(e.value)
    assert msg.startswith(f"<memory>: servo.{name} = ") and "expected" in msg and "\n" not in msg.strip()


@pytest.mark.parametrize("where", ["servo", "parameters"])
def test_explicit_torque_without_its_connections_is_refused(where):
    """explicit_torque = true zeroes the torque law the servo system hands the pike; without
    servo.torque_ff -> pike.torque_ff nothing would drive the joints."""
    doc = {"name": "s", "duration": 1.0, "servo": {"preset": "standard"}}
    if where == "servo":
        doc["servo"]["explicit_torque"] = True
        key = "servo.explicit_torque"
    else:
        doc["parameters"] = {"servo": {"explicit_torque": True}}
        key = "parameters.servo.explicit_torque"
    with pytest.raises(ScenarioError, match=rf"<memory>: {re.escape(key)} = .*expected false, or a system that "
                                            r"connects servo\.torque_ff"):
        parse_scenario(doc)


def test_indexed_scalar_servo_parameter_is_refused():
    with pytest.raises(ScenarioError, match=r"<memory>: servo\.dt\[1\] = 0\.002.*expected a parameter of Servo"):
        parse_scenario({"name": "s", "duration": 1.0, "servo": {"preset": "standard", "dt[1]": 0.002}})


@pytest.mark.parametrize("preset, step", [("standard", 0.0025), ("high_torque", 0.005), ("ideal", 0.001),
                                          ("hobby", 0.0025)])
def test_a_presets_servos_get_its_rk4_step(preset, step):
    sc = parse_scenario({"name": "p", "duration": 1.0, "servo": preset})
    assert sc.parameters["pike"]["torque_driven"] is True and sc.parameters["pike"]["torque_step_max"] == step


def test_the_bounded_configuration_gets_the_standard_servos_rk4_step():
    from robofish_cosim.cosim.configurations import BOUNDED, CONFIGURATIONS
    assert CONFIGURATIONS[BOUNDED].system_arguments()["parameters"]["pike"]["torque_step_max"] == 0.0025
    assert parse_scenario({"name": "b", "duration": 1.0}).parameters["pike"]["torque_step_max"] == 0.0025


@pytest.mark.parametrize("doc", [
    {"servo": {"preset": "standard", "saturation_error[2]": 0.01}},
    {"servo": "standard", "parameters": {"servo": {"armature[1]": 0.001}}},
    {"servo": "standard", "disturbance": [{"type": "servo_fault", "joint": 4, "stuck": True, "start": 0.5}]},
])
def test_a_changed_or_faulty_preset_keeps_the_pikes_1ms(doc):
    sc = parse_scenario({"name": "c", "duration": 1.0, **doc})
    assert sc.parameters["pike"]["torque_driven"] is True and "torque_step_max" not in sc.parameters["pike"]


def test_torque_step_max_by_hand_wins_and_is_range_checked():
    sc = parse_scenario({"name": "h", "duration": 1.0, "servo": "standard",
                         "parameters": {"pike": {"torque_step_max": 0.002}}})
    assert sc.parameters["pike"]["torque_step_max"] == 0.002
    with pytest.raises(ScenarioError, match=r"parameters\.pike\.torque_step_max = 1"):
        parse_scenario({"name": "h", "duration": 1.0, "servo": "standard",
                        "parameters": {"pike": {"torque_step_max": 1.0}}})


def test_servo_fault_needs_a_servo_and_a_change():
    fault = {"type": "servo_fault", "joint": 4, "stuck": True}
    with pytest.raises(ScenarioError, match=r"disturbance\[0\]\.type = 'servo_fault'"):
        parse_scenario({"name": "f", "duration": 1.0, "configuration": "paper", "disturbance": [fault]})
    with pytest.raises(ScenarioError, match=r"disturbance\[0\] = "):
        parse_scenario({"name": "f", "duration": 1.0, "servo": "standard",
                        "disturbance": [{"type": "servo_fault", "joint": 4}]})
    with pytest.raises(ScenarioError, match=r"disturbance\[0\]\.speed_factor = 2"):
        parse_scenario({"name": "f", "duration": 1.0, "servo": "standard",
                        "disturbance": [{"type": "servo_fault", "joint": 4, "speed_factor": 2}]})


def _tail_amplitude(sc, t0):
    with PikeSystem(**sc.system_arguments()) as fish:
        sc.disturbances.attach(fish)
        swim = fish.run(sc.duration)
    a = swim.signal("pike.joint_angle[4]")[swim.t > t0]
    return float(np.ptp(a))


def test_stuck_joint_lowers_its_amplitude():
    base = {"name": "s", "duration": 5.0, "servo": "standard"}
    free = _tail_amplitude(parse_scenario(base), 3.0)
    stuck = _tail_amplitude(parse_scenario({**base, "disturbance": [
        {"type": "servo_fault", "joint": 4, "stuck": True, "start": 2.0, "ramp": 0.2}]}), 3.0)
    weak = _tail_amplitude(parse_scenario({**base, "disturbance": [
        # 0.6 N m and 2.0 rad/s: below the 0.6 N m and 2.9 rad/s the paper's gait asks of joint 4
        {"type": "servo_fault", "joint": 4, "stall_torque_factor": 0.1, "speed_factor": 0.3, "start": 2.0}]}), 3.0)
    assert stuck < 0.2 * free
    assert weak < free


def test_env_with_standard_servo_passes_check_env():
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env
    from robofish_cosim.task.paper import ENV_ID_PAPER
    env = gym.make(ENV_ID_PAPER, settle_periods=0.5, measure_periods=1.0, warmup_periods=3.0, servo="standard")
    try:
        check_env(env.unwrapped, skip_render_check=True)
        obs, info = env.reset(seed=0)
        system = env.unwrapped._system
        assert "servo" in system.master.names and system.parameters["pike"]["torque_driven"] is True
        assert obs[7] > 0.1  # it swims
    finally:
        env.close()


def test_env_servo_refused_like_a_scenario():
    from robofish_cosim.envs.pike_ncpg import PikeNCPGEnv
    with pytest.raises(ScenarioError, match=r"env servo: servo = 'huge'"):
        PikeNCPGEnv(servo="huge")
    with pytest.raises(ScenarioError, match=r"env servo: servo.stall_torque = -1"):
        PikeNCPGEnv(servo={"preset": "standard", "stall_torque": -1})
    with pytest.raises(ValueError, match="with a scenario"):
        PikeNCPGEnv(servo="ideal", scenario=parse_scenario({"name": "x", "duration": 1.0}))
    assert PikeNCPGEnv().servo is None


def test_servo_run_traces_saturation_temperature_power_and_the_period_metrics(tmp_path):
    """The trace of a servo run: /servo per joint as the servo FMU has it, and
    /metrics/period per whole period, whose mean matches the summary's phase."""
    from robofish_cosim.io.trace_reader import read_trace
    sc = parse_scenario({"name": "traced", "duration": DURATION, "servo": "hobby"})  # one that saturates
    res = run_scenario(sc, tmp_path / "traced", plots=False)
    (ph,) = res.summary["phases"]
    tr = read_trace(tmp_path / "traced" / "trace.mcap")
    servo = tr.table("/servo")
    units = tr.units("/servo")
    assert {k: units[k] for k in servo} == {"t": "s", "saturation": "1", "thermal_load": "1", "electrical_power": "W",
                                            "electrical_energy": "J"}
    assert servo["thermal_load"].shape == (len(servo["t"]), 4) and np.all(servo["thermal_load"][0] == 0)
    assert np.all(servo["thermal_load"][-1] > 0)  # the windings warm up from the start
    assert ph["max_thermal_load"] == pytest.approx(servo["thermal_load"][servo["t"] >= 2.0].max(axis=0), rel=1e-12)
    assert np.all((servo["saturation"] >= 0) & (servo["saturation"] <= 1)) and servo["saturation"].max() > 0
    # the per-step electrical power integrates to the energy the servos report
    e = servo["electrical_energy"]
    assert np.allclose(np.cumsum(servo["electrical_power"][1:] * 0.01, axis=0), e[1:] - e[0], rtol=1e-6, atol=1e-9)
    per = tr.table("/metrics/period")
    assert len(per["t"]) == int(DURATION) and np.allclose(per["t"], np.arange(1, DURATION + 1))
    last4 = slice(2, None)  # the summary measures after 2 settling periods
    assert np.mean(per["mean_electrical_power"][last4]) == pytest.approx(ph["mean_electrical_power"], rel=1e-9)
    assert np.mean(per["net_speed"][last4]) == pytest.approx(ph["net_speed"], rel=0.02)
    assert np.mean(per["saturation_fraction"][last4], axis=0) == pytest.approx(ph["saturation_fraction"], rel=1e-9)
    assert tr.metadata["metrics"]["cost_of_transport_basis"] == "electrical"
    assert ph["cost_of_transport_basis"] == "electrical"
    assert ph["cost_of_transport"] == ph["cost_of_transport_electrical"] > ph["cost_of_transport_mechanical"] > 0
