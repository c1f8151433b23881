"""The servo presets as servo classes (fmu_src/servo/doc.md, "Presets"): every number has a
value and a source in the documented table, the FMU's start values are the standard
preset, and the standard servo (the Dynamixel MX-64) carries the paper's gait in the
bounded configuration: each joint reaches its commanded amplitude within 5 % and the net
speed holds over a 20-minute swim (issue 21, point 1).  The hobby preset (1.5 N m, 0.3 N m
continuous) is the undersized case: its windings derate within minutes."""
from __future__ import annotations

import importlib.util
import math
import re

import numpy as np
import pytest

from robofish_cosim.cosim.configurations import BOUNDED, configuration
from robofish_cosim.cosim.fmu import FMU
from robofish_cosim.cosim.servo_system import PRESET_NAMES, SERVO_PRESETS, SERVO_SCALAR_PARAMETERS, TORQUE_STEP_MAX
from robofish_cosim.paths import ROOT, fmu_path
from robofish_cosim.task.paper import JOINTS


def _doc_table() -> dict[str, list[str]]:
    """doc.md's preset table: parameter -> its cells (a column per preset, then unit, source)."""
    doc = (ROOT / "fmu_src" / "servo" / "doc.md").read_text()
    section = doc[doc.index("## Presets"):doc.index("**Derived figures**")]
    header = re.search(r"^\| parameter \| (.*) \|$", section, re.M).group(1).split(" | ")
    assert header == [*PRESET_NAMES, "unit", "source (range)"]
    return {m.group(1): [c.strip() for c in m.group(2).split(" | ")]
            for m in re.finditer(r"^\| (\w+) \| (.*) \|$", section, re.M) if m.group(1) != "parameter"}


def test_every_preset_parameter_has_a_value_a_unit_and_a_source():
    rows = _doc_table()
    for key in SERVO_PRESETS["standard"]:
        cells = rows[key]
        assert len(cells) == len(PRESET_NAMES) + 2, key
        assert all(re.match(r"-?\d", c) for c in cells[:len(PRESET_NAMES)]), (key, cells)
        unit, source = cells[len(PRESET_NAMES):]
        assert unit and len(source) > 20, (key, unit, source)
    for key in ("derate_start", "friction_velocity"):   # one value for every preset
        assert re.match(r"\d", rows[key][0]) and len(rows[key][-1]) > 20
    assert set(SERVO_PRESETS) == set(PRESET_NAMES) == set(TORQUE_STEP_MAX)
    assert all(set(p) == set(SERVO_PRESETS["standard"]) for p in SERVO_PRESETS.values())


def test_fmu_start_values_are_the_standard_preset():
    f = FMU(fmu_path("Servo"))
    try:
        for key, value in SERVO_PRESETS["standard"].items():
            for i in range(1, JOINTS + 1):
                assert float(f.variables[f"{key}[{i}]"].start) == pytest.approx(value, rel=1e-12), key
    finally:
        f.close()


@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_presets_are_physical_servo_classes(preset):
    """Continuous torque at most the stall torque; a real servo's loop reaches full duty
    within its travel and its winding holds one fifth of stall (Robotis's rating)."""
    p = SERVO_PRESETS[preset]
    assert 0 < p["continuous_torque"] <= p["stall_torque"]
    assert all(k not in SERVO_SCALAR_PARAMETERS for k in p)
    if preset != "ideal":
        assert p["continuous_torque"] == pytest.approx(p["stall_torque"] / 5)
        assert 0.05 < p["saturation_error"] < 0.5 and p["thermal_time_constant"] >= 60


def _docs_long_swim():
    spec = importlib.util.spec_from_file_location("docs_servo_long_swim", ROOT / "studies" / "servo_long_swim.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


#: The 20-minute swim of studies/servo_long_swim.py: (periods 5-25, the last 60 of 1200).
_long_swim = _docs_long_swim().long_swim


@pytest.fixture(scope="module")
def standard_swim():
    assert configuration(BOUNDED).servo == "standard"
    return _long_swim("standard")


def test_standard_servo_tracks_the_paper_gait(standard_swim):
    for window in standard_swim:
        np.testing.assert_array_less(np.abs(np.array(window["amplitude_ratio"]) - 1.0), 0.05)
        assert max(window["saturation_fraction"]) == 0.0


def test_standard_servo_holds_the_paper_gait_for_20_minutes(standard_swim):
    early, late = standard_swim
    assert late["net_speed"] >= 0.9 * early["net_speed"]
    # thermal equilibrium well below derating (derate_start 0.9): nothing left to fade
    assert max(late["thermal_load"]) < 0.6
    assert math.isclose(late["mean_electrical_power"], early["mean_electrical_power"], rel_tol=0.02)


def test_hobby_servo_cannot_hold_the_paper_gait():
    """The undersized case stays reproducible: 0.3 N m continuous against ~0.84 N m rms."""
    early, late = _long_swim("hobby")
    assert late["net_speed"] < 0.5 * early["net_speed"]
    assert min(late["saturation_fraction"][1:]) > 0.5 and max(late["thermal_load"]) > 0.95


@pytest.mark.parametrize("preset", ["standard", "high_torque", "hobby"])
def test_a_joint_settles_at_rest_at_its_presets_rk4_step(preset):
    """After a 5 deg step on joint 1 (the fish free in still water) every joint comes to
    rest at the preset's torque_step_max as at 1 ms: the Coulomb friction's smoothing
    (a damping of coulomb_friction / friction_velocity at rest) stays inside RK4's
    stability region, with no chatter, and the angle agrees with 1 ms steps."""
    from dataclasses import replace
    from robofish_cosim.cosim.servo_system import pike_torque_driven, servo_parameters
    from robofish_cosim.cosim.system import JOINT_SIGNALS
    spec = importlib.util.spec_from_file_location("docs_servo_loop_study", ROOT / "studies" / "servo_loop.py")
    study = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(study)
    desc = replace(study.LOOP, record={"pike": tuple(f"joint_{q}[{i}]" for q in ("angle", "speed")
                                                     for i in range(1, JOINTS + 1)), "servo": ()})

    def settle(step_max):
        pike = {**configuration(BOUNDED).pike, **pike_torque_driven(preset), "torque_step_max": step_max}
        m = desc.build(0.01, parameters={"pike": pike, "servo": servo_parameters(preset)})
        try:
            m.initialize()
            target = np.zeros(len(JOINT_SIGNALS))
            target[0] = math.radians(5.0)
            m.input_port("pike", list(JOINT_SIGNALS)).set(target)
            m.step(150)
            rows = np.empty((50, len(m.signals)))
            m.step(50, record=rows)
        finally:
            m.close()
        speed = np.column_stack([rows[:, m.index(f"pike.joint_speed[{i}]")] for i in range(1, JOINTS + 1)])
        return rows[-1, m.index("pike.joint_angle[1]")], np.abs(speed).max()

    angle, speed = settle(TORQUE_STEP_MAX[preset])
    angle_1ms, speed_1ms = settle(0.001)
    assert speed < 1e-3 and speed_1ms < 1e-3, (speed, speed_1ms)
    assert abs(angle - angle_1ms) < math.radians(0.01)
