"""The master with FMUs other than the project's own (issue 13, point 5): every FMI
variable type connected, set, recorded and read; fmi2Discard from doStep as a clean end
of the run; capability flags checked.  The FMUs are tests/testfmus/typed, built here."""
from __future__ import annotations

import fmpy
import numpy as np
import pytest

from robofish_cosim.cosim.fmu import FMU
from robofish_cosim.cosim.fmu_errors import FMUError, StepDiscarded
from robofish_cosim.cosim.master import Master
from robofish_cosim.cosim.plan import MasterError
from robofish_cosim.cosim.plan import JACOBI
from testfmus import typed_fmu

OUTPUTS = ["r_sum", "r_echo", "count", "i_echo", "odd", "b_echo", "e_echo", "s_echo"]
H = 0.1


@pytest.fixture(scope="module")
def typed(tmp_path_factory):
    return typed_fmu(tmp_path_factory.mktemp("typed"))


@pytest.fixture(scope="module")
def stateless(tmp_path_factory):
    return typed_fmu(tmp_path_factory.mktemp("stateless"), state=False)


@pytest.fixture(scope="module")
def fixed_step(tmp_path_factory):
    return typed_fmu(tmp_path_factory.mktemp("fixed_step"), variable_step=False)


def _pair(path, scheme="gauss-seidel", **kw) -> Master:
    """a feeds b through a connection of each type (and an Integer into a Real input)."""
    conns = [("a.i_echo", "b.i_in"), ("a.s_echo", "b.s_in"), ("a.e_echo", "b.e_in"), ("a.b_echo", "b.b_in"),
             ("a.count", "b.r_in")]
    return Master({"a": FMU(path, "a"), "b": FMU(path, "b")}, conns, H, scheme=scheme, **kw)


# ---------------------------------------------------------------------- FMU.get / FMU.set

def test_get_and_set_dispatch_on_the_declared_type(typed):
    with FMU(typed, "t") as f:
        f.initialize(parameters={"label": "L"})  # a String parameter
        f.set({"r_in": 0.5, "i_in": -7, "b_in": True, "e_in": 3, "s_in": "héllo"})
        got = f.get(["r_echo", "i_echo", "b_echo", "e_echo", "s_echo", "s_in", "label", "odd"])
        assert got == {"r_echo": 2 * 0.5 - 7, "i_echo": -7, "b_echo": False, "e_echo": 1, "s_echo": "L:héllo:0",
                       "s_in": "héllo", "label": "L", "odd": False}
        assert [type(got[k]) for k in ("r_echo", "i_echo", "b_echo", "e_echo", "s_echo")] == [float, int, bool, int, str]
        assert not [m for m in f.messages if m[0] == "fmi2Error"]  # no call reached a getter of another type


@pytest.mark.parametrize("name,value,expected", [
    ("i_in", 2.5, "a whole number"), ("i_in", True, "a whole number, not a Boolean"), ("i_in", 2 ** 31, "a 32-bit integer"),
    ("e_in", 4, r"one of its items \[1, 2, 3\]"), ("b_in", 2, "true or false"), ("s_in", 3, "a string"),
    ("r_in", "1.0", "a number"), ("s_in", "a\0b", "a string without NUL")])
def test_a_value_of_the_wrong_kind_is_refused_before_the_fmu_sees_it(typed, name, value, expected):
    with FMU(typed, "t") as f:
        with pytest.raises(ValueError, match=f"{name} is .*value .*expected {expected}"):
            f.set({name: value})
        assert f.messages == []  # the FMU was not called
        f.set({name: {"i_in": 2.0, "e_in": 2, "b_in": 1, "s_in": "ok", "r_in": 1}[name]})  # the instance lives on


# ---------------------------------------------------------------------- connections

def test_every_type_is_connected_with_direct_feedthrough_gauss_seidel(typed):
    """Gauss-Seidel: b steps after a and sees a's direct-feedthrough outputs at the end of the step."""
    with _pair(typed, parameters={"a": {"label": "A"}}) as m:
        m.initialize()
        m.set_inputs({"a.i_in": 3, "a.b_in": True, "a.e_in": 2, "a.s_in": "hey"})
        rec = np.zeros((6, len(m.signals)))
        assert m.step(6, rec) == 6
        col = lambda ref: m.decode(ref, rec[:, m.index(ref)])  # noqa: E731
        count = np.arange(1, 7)
        assert col("a.count").tolist() == count.tolist() and col("a.count").dtype == np.int64
        assert col("b.i_echo").tolist() == (3 + count + count).tolist()  # b.i_in = a.i_echo = 3 + a.count
        assert col("b.e_echo").tolist() == [1] * 6  # a: 2 -> 3, b: 3 -> 1
        assert col("b.b_echo").tolist() == [True] * 6 and col("b.b_echo").dtype == bool
        assert col("b.s_echo").tolist() == [f"typed:A:hey:{k}:{k}" for k in count]
        assert col("b.r_sum") == pytest.approx(H * np.cumsum(count), rel=1e-12)  # Integer into a Real input
        assert m.types["b.s_echo"] == "String" and m.value("a.s_echo") == "A:hey:6"


def test_jacobi_feeds_typed_values_from_the_start_of_the_step(typed):
    with _pair(typed, scheme=JACOBI) as m:
        m.initialize()
        m.set_inputs({"a.i_in": 3, "a.s_in": "x"})
        rec = np.zeros((4, len(m.signals)))
        m.step(4, rec)
        a_i_echo = m.decode("a.i_echo", rec[:, m.index("a.i_echo")])
        b_i_echo = m.decode("b.i_echo", rec[:, m.index("b.i_echo")])
        # b.i_in in step k is a.i_echo at the step's start: at t0 that is 0 + 0 (a's outputs are read
        # after initialization, before a.i_in = 3 is set), then 3 + a.count; b.i_echo = b.i_in + b.count (= k)
        assert b_i_echo.tolist() == [0 + 1] + (a_i_echo[:-1] + np.arange(2, 5)).tolist() == [1, 6, 8, 10]
        assert m.decode("b.s_echo", rec[:, m.index("b.s_echo")]).tolist() == \
            ["typed:typed::0:1", "typed:typed:x:1:2", "typed:typed:x:2:3", "typed:typed:x:3:4"]


@pytest.mark.parametrize("src,tgt,message", [
    ("a.r_sum", "b.i_in", r"'a.r_sum' \(Real\) cannot feed 'b.i_in' \(Integer\): expected an output of type "
                          r"Enumeration or Integer"),
    ("a.s_echo", "b.r_in", r"\(String\) cannot feed 'b.r_in' \(Real\)"),
    ("a.i_echo", "b.e_in", r"\(Integer\) cannot feed 'b.e_in' \(Enumeration with items \[1, 2, 3\]\)"),
    ("a.odd", "b.s_in", r"\(Boolean\) cannot feed 'b.s_in' \(String\)")])
def test_incompatible_types_are_refused_naming_both_ends(typed, src, tgt, message):
    fmus = {"a": FMU(typed, "a"), "b": FMU(typed, "b")}
    try:
        with pytest.raises(MasterError, match=message):
            Master(fmus, [(src, tgt)], H)
    finally:
        for f in fmus.values():
            f.close()


def test_set_inputs_checks_types_and_refuses_connected_inputs(typed):
    with _pair(typed) as m:
        m.initialize()
        with pytest.raises(MasterError, match="e_in is an Enumeration: value 7"):
            m.set_inputs({"a.e_in": 7})
        with pytest.raises(MasterError, match="'b.s_in' is connected"):
            m.set_inputs({"b.s_in": "x"})
        with pytest.raises(MasterError, match="set it with Master.set_inputs"):
            m.input_port("a", ["s_in"])


def test_snapshot_restores_typed_values(typed):
    with _pair(typed) as m:
        m.initialize()
        m.set_inputs({"a.s_in": "one"})
        m.step(2)
        snap = m.snapshot()
        first = np.zeros((3, len(m.signals)))
        m.set_inputs({"a.s_in": "two"})
        m.step(3, first)
        m.restore(snap)
        m.set_inputs({"a.s_in": "two"})
        again = np.zeros((3, len(m.signals)))
        m.step(3, again)
        assert np.array_equal(first, again)
        assert m.value("b.s_echo") == "typed:typed:two:5:5"
        snap.free()


# ---------------------------------------------------------------------- against fmpy

def test_master_matches_fmpy_simulate_fmu_on_every_type_and_the_discard(typed):
    """The same inputs (changing at communication points) into fmpy's simulate_fmu and into
    the master: every output of every type at every communication point identical, and
    both stop at the FMU's fmi2Discard (fmpy with a last row at fmi2LastSuccessfulTime)."""
    t = np.round(np.arange(0, 1.0001, H), 10)
    k = np.arange(len(t))
    signals = {"r_in": np.sin(3 * t), "i_in": (k % 4 - 1).astype(np.int32), "b_in": k % 3 == 0,
               "e_in": (k % 3 + 1).astype(np.int32)}
    table = np.array(list(zip(t, *signals.values())),
                     dtype=[("time", float), ("r_in", float), ("i_in", np.int32), ("b_in", bool), ("e_in", np.int32)])
    params = {"discard_at": 0.73, "label": "cmp", "s_in": "fixed"}  # fmpy takes no String input signals
    ref = fmpy.simulate_fmu(str(typed), stop_time=1.0, output_interval=H, input=table, start_values=params,
                            output=OUTPUTS)
    assert ref["time"][-1] == pytest.approx(0.73)  # fmpy stopped cleanly at the FMU's last successful time

    with Master({"typed": FMU(typed, "typed")}, [], H,
                parameters={"typed": {**params, **{n: v[0].item() for n, v in signals.items()}}}) as m:
        m.initialize()
        row0 = m.signals.copy()  # the row at t0
        m.add_hook(lambda m: m.set_inputs({f"typed.{n}": v[m.step_index].item() for n, v in signals.items()}))
        rec = np.zeros((10, len(m.signals)))
        n = m.step(10, rec)
        rows = np.vstack([row0, rec[:n]])
        assert n == 7 and m.end is not None
        assert (m.end.fmu, m.end.status, m.end.time, m.end.terminated) == ("typed", "fmi2Discard", pytest.approx(0.7),
                                                                          True)
        assert m.end.last_successful_time == pytest.approx(ref["time"][-1], abs=1e-12)
        on_grid = ref[:n + 1]
        assert on_grid["time"] == pytest.approx(t[:n + 1])
        for name in OUTPUTS[:-1]:
            ours = m.decode(f"typed.{name}", rows[:, m.index(f"typed.{name}")])
            if name.startswith("r_"):  # fmpy interpolates r_in linearly at the table's own points: an ulp off
                assert ours == pytest.approx(on_grid[name], rel=1e-14, abs=1e-15), name
            else:
                assert ours.tolist() == on_grid[name].tolist(), name
        assert m.decode("typed.s_echo", rows[:, m.index("typed.s_echo")]).tolist() == \
            [f"cmp:fixed:{c}" for c in on_grid["count"]]  # fmpy does not record Strings
        with pytest.raises(MasterError, match="typed ended the run with fmi2Discard at t = 0.7"):
            m.step(1)


# ---------------------------------------------------------------------- discard and capabilities

def test_discard_from_fmu_do_step_is_a_step_discarded(typed):
    with FMU(typed, "t") as f:
        f.initialize(parameters={"discard_at": 0.25})
        f.do_step(H)
        f.do_step(H)
        with pytest.raises(StepDiscarded) as e:
            f.do_step(H)
        assert (e.value.time, e.value.terminated) == (pytest.approx(0.2), True)
        assert e.value.last_successful_time == pytest.approx(0.25)
        assert "reached discard_at" in str(e.value) and f.time == pytest.approx(0.2)


def test_a_discard_in_the_middle_of_a_gauss_seidel_step_keeps_the_complete_rows(typed):
    """b discards in step 4: a has stepped already, the rows up to step 3 are complete, the end says so."""
    with _pair(typed, parameters={"b": {"discard_at": 0.35}}) as m:
        m.initialize()
        rec = np.full((10, len(m.signals)), np.nan)
        assert m.step(10, rec) == 3
        assert not np.isnan(rec[:3]).any() and m.step_index == 3
        assert (m.end.fmu, m.end.time, m.end.last_successful_time) == ("b", pytest.approx(0.3), pytest.approx(0.35))
        assert m.decode("b.count", rec[2, m.index("b.count")]) == 3


def test_an_fmu_without_state_support_gets_a_clear_error_before_it_is_called(stateless):
    with FMU(stateless, "s") as f:
        f.initialize()
        with pytest.raises(FMUError, match="taking its state .*needs canGetAndSetFMUstate = true, but the FMU "
                                           "declares canGetAndSetFMUstate = false"):
            f.get_state()
        assert f.messages == []  # fmi2GetFMUstate was not called
    with _pair(stateless) as m:
        m.initialize()
        with pytest.raises(MasterError, match=r"a snapshot needs every FMU's state, but a \(typed.fmu\), "
                                              r"b \(typed.fmu\) declare canGetAndSetFMUstate = false"):
            m.snapshot()
        m.step(2)  # the system still runs
        assert m.value("b.count") == 2


def test_serialization_needs_can_serialize(typed):
    with FMU(typed, "t") as f:
        f.initialize()
        s = f.get_state()
        with pytest.raises(FMUError, match="declares canSerializeFMUstate = false"):
            f.serialize_state(s)
        with pytest.raises(FMUError, match="declares canSerializeFMUstate = false"):
            f.deserialize_state(b"\0" * 8)


def test_a_changing_step_needs_variable_step_support(typed, fixed_step):
    with FMU(fixed_step, "f") as f:
        f.initialize()
        f.do_step(0.1)
        f.do_step(0.1)
        with pytest.raises(FMUError, match="step 0.05 s after 0.1 s, but the FMU declares "
                                           "canHandleVariableCommunicationStepSize = false"):
            f.do_step(0.05)
    with FMU(typed, "v") as f:
        f.initialize()
        for h in (0.1, 0.05, 0.0125):
            f.do_step(h)
        assert f.get(["count"])["count"] == 3


@pytest.mark.parametrize("scheme", ["gauss-seidel", JACOBI])
def test_a_discard_after_a_whole_step_keeps_that_step_as_fmpy_does(typed, scheme):
    """An FMU that computes its step whole and then returns fmi2Discard (fmi2LastSuccessfulTime
    = t + h, as the Reference FMUs' Stair does when it terminates): the step is finished for
    every FMU and kept, the run ends after it, as fmpy's simulate_fmu records it."""
    ref = fmpy.simulate_fmu(str(typed), stop_time=1.0, output_interval=H, start_values={"discard_at": 0.7},
                            output=["count"])
    assert ref["time"][-1] == pytest.approx(0.7) and ref["count"][-1] == 7
    with _pair(typed, scheme=scheme, parameters={"a": {"discard_at": 0.7}}) as m:
        m.initialize()
        rec = np.full((10, len(m.signals)), np.nan)
        assert m.step(10, rec) == 7
        assert (m.end.fmu, m.end.time, m.end.last_successful_time) == ("a", pytest.approx(0.7), pytest.approx(0.7))
        assert not np.isnan(rec[:7]).any() and np.isnan(rec[7:]).all()
        assert m.decode("a.count", rec[:7, m.index("a.count")]).tolist() == ref["count"][1:].tolist()
        assert m.value("b.count") == 7  # b, after a in the order, stepped too
        assert m.fmus[1].get(["count"])["count"] == 7
