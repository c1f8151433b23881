"""Issue 13, point 4: what the model description declares is what the binary does.

- A value refused by fmi2SetReal / fmi2SetInteger returns fmi2Discard (FMI 2.0, section
  2.1.3 "Status Returned by Functions": fmi2Discard is defined for the fmi2SetXXX
  functions in co-simulation; fmi2Error would mean the instance cannot be continued),
  stores nothing, and the instance steps on.  Misuse (a fixed parameter after
  initialization, an unknown value reference) stays fmi2Error.
- Integer variables: the declared min and max are accepted, one beyond refused (the Reals
  are checked in test_fmu_safety.py).
- Every declared log category is used: logEvents at initialization and at a parameter
  change, logStatusDiscard for a refused value, logStatusWarning, logStatusError; one not
  declared (logStatusFatal: nothing returns fmi2Fatal) is refused by fmi2SetDebugLogging.
- generationDateAndTime is set: $SOURCE_DATE_EPOCH where given, else the newest source.
"""
from __future__ import annotations

import ctypes
import re
import xml.etree.ElementTree as ET
import zipfile

import pytest
from fmpy import read_model_description

import fmu_build
from fmu_build.sources import source_date
from robofish_cosim.cosim.fmu import FMU
from robofish_cosim.cosim.fmu_errors import FMUError
from robofish_cosim.paths import fmu_path

MODELS = ("NCPG", "Pike", "Servo", "Imu")
fmi2OK, fmi2Warning, fmi2Discard, fmi2Error = 0, 1, 2, 3


def _set_real(f, name, value) -> int:
    vr = (ctypes.c_uint * 1)(f.variable(name).vr)
    return f._slave.dll.fmi2SetReal(f._c, vr, 1, (ctypes.c_double * 1)(value))


def _set_integer(f, name, value) -> int:
    vr = (ctypes.c_uint * 1)(f.variable(name).vr)
    return f._slave.dll.fmi2SetInteger(f._c, vr, 1, (ctypes.c_int * 1)(value))


def _get_integer(f, name) -> int:
    vr = (ctypes.c_uint * 1)(f.variable(name).vr)
    out = (ctypes.c_int * 1)()
    assert f._slave.dll.fmi2GetInteger(f._c, vr, 1, out) == fmi2OK
    return out[0]


def _categories(model) -> list[str]:
    with zipfile.ZipFile(fmu_path(model)) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    return [c.get("name") for c in root.iter("Category")]


@pytest.mark.parametrize("model,name,bad", [("NCPG", "amplitude[1]", 5.0), ("NCPG", "frequency", 0.0),
                                            ("Pike", "theta[2]", 2.0), ("Pike", "current_x", float("nan")),
                                            ("Servo", "joint_speed[1]", 1e9)])
def test_a_refused_value_is_discarded_and_the_instance_goes_on(model, name, bad):
    f = FMU(fmu_path(model))
    try:
        f.initialize()
        f.do_step(0.01)
        before = f.get([name])[name]
        assert _set_real(f, name, bad) == fmi2Discard
        assert any(s == "fmi2Discard" and c == "logStatusDiscard" and name in m for s, c, m in f.messages)
        assert f.get([name])[name] == before            # nothing stored
        f.do_step(0.01)                                 # still usable
        f.set({name: before})
        with pytest.raises(FMUError, match=re.escape(name)):
            f.set({name: bad})                          # the Python side names it
    finally:
        f.close()


def test_misuse_stays_an_error():
    f = FMU(fmu_path("NCPG"))
    try:
        f.initialize()
        assert _set_real(f, "dt", 0.002) == fmi2Error   # fixed parameter after initialization
        vr = (ctypes.c_uint * 1)(100000)
        assert f._slave.dll.fmi2SetReal(f._c, vr, 1, (ctypes.c_double * 1)(1.0)) == fmi2Error
    finally:
        f.close()


def test_integer_range_is_exactly_what_the_binary_accepts():
    md = read_model_description(str(fmu_path("Pike")))
    ints = [v for v in md.modelVariables if v.type == "Integer" and v.causality == "parameter"]
    assert [v.name for v in ints] == ["joint_rate_source"]
    for v in ints:
        f = FMU(fmu_path("Pike"))
        try:
            lo, hi = int(v.min), int(v.max)
            for value in (lo, hi):
                assert _set_integer(f, v.name, value) == fmi2OK
            for value in (lo - 1, hi + 1):
                assert _set_integer(f, v.name, value) == fmi2Discard, value
            f.initialize()
            assert _get_integer(f, v.name) == hi         # the last accepted value, not a refused one
        finally:
            f.close()


@pytest.mark.parametrize("model", MODELS)
def test_declared_log_categories_are_the_ones_accepted_and_fatal_is_not_declared(model):
    declared = _categories(model)
    assert declared == ["logEvents", "logStatusWarning", "logStatusDiscard", "logStatusError", "logAll"]
    f = FMU(fmu_path(model))
    try:
        dll = f._slave.dll
        for name in declared + ["logStatusFatal"]:
            cats = (ctypes.c_char_p * 1)(name.encode())
            assert dll.fmi2SetDebugLogging(f._c, 1, 1, cats) == (fmi2OK if name in declared else fmi2Error), name
    finally:
        f.close()


def test_log_events_at_initialization_and_parameter_changes():
    f = FMU(fmu_path("Servo"))
    try:
        f.set({"stall_torque[1]": 5.0})                 # a parameter change before initialization
        f.initialize()
        f.do_step(0.01)
        f.set({"stall_torque[1]": 5.5})                 # a tunable one while stepping
        events = [m for s, c, m in f.messages if c == "logEvents"]
    finally:
        f.close()
    assert any("initialized at t = 0 s" in m for m in events), events
    assert any("parameter stall_torque[1] = 5.5" in m for m in events), events
    assert any("parameter stall_torque[1] = 5 " in m for m in events), events


def test_an_input_change_is_no_event():
    f = FMU(fmu_path("NCPG"))
    try:
        f.initialize()
        n = len(f.messages)
        for k in range(5):
            f.set({"amplitude[1]": 0.1 + 0.01 * k})
            f.do_step(0.01)
        assert f.messages[n:] == []
    finally:
        f.close()


@pytest.mark.parametrize("model", MODELS)
def test_generation_date_and_time_is_the_sources_date(model):
    with zipfile.ZipFile(fmu_path(model)) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    stamp = root.get("generationDateAndTime")
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", stamp), stamp
    folder = next(p for p in fmu_build.model_folders() if fmu_build.load_model(p).name == model)
    assert stamp == source_date(folder).strftime("%Y-%m-%dT%H:%M:%SZ")


def test_source_date_epoch_sets_it_and_a_bad_one_is_named(monkeypatch):
    folder = fmu_build.SRC / "ncpg"
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    assert source_date(folder).strftime("%Y-%m-%dT%H:%M:%SZ") == "2023-11-14T22:13:20Z"
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "yesterday")
    with pytest.raises(fmu_build.BuildError, match="SOURCE_DATE_EPOCH='yesterday': expected a whole number"):
        source_date(folder)
