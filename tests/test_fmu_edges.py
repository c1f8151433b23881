"""FMU edges of issue 22: a restored state's outputs are checked against the state they
are computed from (or the bounds the declared ranges give them), and input derivatives
are checked at fmi2SetRealInputDerivatives against the declared range of the rate
variable (fmi2Discard, nothing set) rather than failing the next step."""
from __future__ import annotations

import ctypes
import math
import struct

import numpy as np
import pytest

from robofish_cosim.cosim.fmu_errors import FMUError
from test_fmu_safety import HEADER, open_fmu, stepped, tamper, unzipped  # noqa: F401 - the fixture

# A serialized state: the 64-byte text header, then the snapshot (magic, size, 40-byte
# GUID, state, initialized: 56 bytes), then ModelData (steps, start_time, partial_time:
# 24 bytes) whose first member after them is real[N_REAL], indexed by value reference.
REAL_OFFSET = HEADER + 56 + 24
FMI2_DISCARD = 2


def real_at(f, name: str) -> int:
    return REAL_OFFSET + 8 * f.variable(name).vr


def refusal(f, blob: bytes) -> str | None:
    """The FMU's message when it refuses `blob`, or None when it accepts it."""
    try:
        s = f.deserialize_state(blob)
    except FMUError as e:
        return str(e)
    f.free_state(s)
    return None


@pytest.mark.parametrize("model,name,value", [
    ("Servo", "torque_limit[2]", -5.0), ("Servo", "torque_limit[2]", 1e300), ("Servo", "kp[1]", -1.0),
    ("Servo", "thermal_load[3]", 0.5), ("Servo", "electrical_energy[1]", 1e300),
    ("NCPG", "theta[1]", 1e300), ("NCPG", "theta[4]", 0.3), ("NCPG", "x[2]", 5.0),
    ("Pike", "u", 1e300), ("Pike", "x", 1.0), ("Pike", "saturation[1]", 2.0), ("Pike", "work[2]", 1e300),
    ("Pike", "joint_angle[2]", 0.7), ("Pike", "joint_speed[1]", 50.0)])
def test_a_restored_output_that_its_state_does_not_give_is_refused(model, name, value, unzipped):
    """An output changed alone behind a recomputed checksum: fmi2Error from
    fmi2DeSerializeFMUstate, with a message naming the output; the untouched state is
    accepted, and a restore of it gives back the outputs it was taken with."""
    f, blob = stepped(model, unzipped)
    try:
        at = real_at(f, name)
        now = f.get([name])[name]
        assert struct.unpack("<d", blob[at:at + 8])[0] == now      # the layout this test assumes
        assert refusal(f, blob) is None
        why = refusal(f, tamper(blob, at, struct.pack("<d", value)))
        assert why is not None and f"{name} = " in why, why
        names = [v for v, var in f.variables.items() if var.causality == "output" and var.type == "Real"]
        before = f.get(names)
        s = f.deserialize_state(blob)
        f.do_step(0.01)
        f.set_state(s, f.time - 0.01)
        assert f.get(names) == before
        f.free_state(s)
    finally:
        f.close()


def _pike(unzipped):
    f = open_fmu("Pike", unzipped)
    f.set({f"theta[{i}]": 0.2 for i in range(1, 5)})
    f.initialize()
    return f


def _set_derivative(f, name: str, order: int, value: float) -> int:
    vr = (ctypes.c_uint * 1)(f.variable(name).vr)
    return f._slave.dll.fmi2SetRealInputDerivatives(f._c, vr, 1, (ctypes.c_int * 1)(order),
                                                    (ctypes.c_double * 1)(value))


@pytest.mark.parametrize("order,value,rate", [(1, 1e6, "dtheta[1]"), (1, -100.5, "dtheta[1]"),
                                              (2, 2e4, "ddtheta[1]"), (1, math.nan, None), (2, math.inf, None)])
def test_an_input_derivative_outside_its_rate_range_is_discarded_at_the_setter(order, value, rate, unzipped):
    """theta[1]'s derivative beyond dtheta[1]'s declared +-100 rad/s (order 2: ddtheta[1]'s
    +-1e4 rad/s2), NaN or inf: fmi2Discard naming both, nothing set, the next step fine."""
    f = _pike(unzipped)
    try:
        assert _set_derivative(f, "theta[1]", order, value) == FMI2_DISCARD
        said = f.last_error()
        assert "theta[1]" in said and "nothing was set" in said, said
        if rate:
            assert rate in said, said
        f.do_step(0.01)                                  # no divergence: nothing was stored
        assert all(map(math.isfinite, f.get(["u", "joint_angle[1]"]).values()))
    finally:
        f.close()


def test_input_derivatives_in_range_are_taken(unzipped):
    f = _pike(unzipped)
    try:
        assert _set_derivative(f, "theta[1]", 1, 100.0) == 0
        assert _set_derivative(f, "theta[1]", 2, -1e4) == 0
        assert _set_derivative(f, "current_x", 1, 1e3) == 0   # no rate variable declared: finite is enough
        buf = f.buffer(["theta[2]"])
        with pytest.raises(FMUError, match=r"theta\[2\] = 1000.*dtheta\[2\]"):
            f.set_real_input_derivatives(buf, 1, np.array([1000.0]))
        f.do_step(0.01)
    finally:
        f.close()


# ------------------------------------------------------------------ declared ranges vs initialization

SCENARIO_KEY = {"NCPG": "ncpg", "Pike": "pike", "Servo": "servo"}


def _range_ends(model):
    from fmpy import read_model_description
    from robofish_cosim.paths import fmu_path
    md = read_model_description(str(fmu_path(model)))
    for v in md.modelVariables:
        if v.causality == "parameter" and v.type in ("Real", "Integer"):
            for end in (v.min, v.max):
                if end is not None:
                    yield v.name, float(end) if v.type == "Real" else int(end)


@pytest.mark.parametrize("model", ["NCPG", "Pike", "Servo"])
def test_every_parameter_at_either_end_of_its_range_initializes_or_the_loader_names_the_constraint(
        model, tmp_path, unzipped):
    """Each parameter at its declared min and at its max, the others as a scenario leaves
    them: the scenario loader refuses it naming a constraint the FMU declares (model.toml
    [[constraint]], in modelDescription.xml), or the FMU initializes with what the loader
    hands it.  Never a scenario that loads and then fails at initialization."""
    from robofish_cosim.scenario import parse_scenario
    from robofish_cosim.scenario.checks import ScenarioError
    from robofish_cosim.scenario.fmu_checks import FMUModel
    from robofish_cosim.paths import fmu_path
    declared = [c.expression for c in FMUModel(fmu_path(model), _md(model)).constraints]
    key = SCENARIO_KEY[model]
    f = open_fmu(model, unzipped)
    refused, failed = [], []
    try:
        for name, value in _range_ends(model):
            data = {"name": "edge", "duration": 0.01, "parameters": {key: {name: value}}}
            try:
                sc = parse_scenario(data, str(tmp_path / "edge.toml"), tmp_path)
            except ScenarioError as e:
                named = [c for c in declared if c in str(e)]
                assert named and "a constraint" in str(e) and f"parameters.{key}.{name} = " in str(e), str(e)
                refused.append((name, value))
                continue
            f.reset()
            try:
                f.initialize(parameters=sc.parameters[key])
            except FMUError as e:
                failed.append((name, value, str(e)[-200:]))
    finally:
        f.close()
    assert failed == []
    if model != "Pike":   # the ends the issue names are refused up front
        assert {"NCPG": ("dt", 0.1), "Servo": ("stall_torque[1]", 0.001)}[model] in refused


def _md(model):
    from fmpy import read_model_description
    from robofish_cosim.paths import fmu_path
    return read_model_description(str(fmu_path(model)))


def test_a_torque_driven_pikes_joint_outputs_are_its_joint_state(unzipped):
    """torque_driven = true integrates the joints: joint_angle and joint_speed are that
    state, and a restored state with either changed alone is refused naming it."""
    f = open_fmu("Pike", unzipped)
    try:
        f.set({**{f"kp[{i}]": 20.0 for i in range(1, 5)}, **{f"torque_limit[{i}]": 2.0 for i in range(1, 5)},
               **{f"theta[{i}]": 0.2 for i in range(1, 5)}})
        f.initialize(parameters={"torque_driven": True})
        for _ in range(20):
            f.do_step(0.01)
        s = f.get_state()
        blob = f.serialize_state(s)
        f.free_state(s)
        assert refusal(f, blob) is None
        for name in ("joint_angle[3]", "joint_speed[3]"):
            at = real_at(f, name)
            assert struct.unpack("<d", blob[at:at + 8])[0] == f.get([name])[name]
            why = refusal(f, tamper(blob, at, struct.pack("<d", 0.123)))
            assert why is not None and f"{name} = 0.123" in why, why
    finally:
        f.close()
