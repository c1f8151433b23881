"""The master's plans and layout, its two kernels (the compiled one against the Python
loop: Gauss-Seidel in either order, Jacobi, gathered inputs), tracebacks from inside the
Python loop, and noSetFMUStatePriorToCurrentPoint against a test FMU that holds the
master to it."""
from __future__ import annotations

import dataclasses
import gc
import traceback
from pathlib import Path

import numpy as np
import pytest

from robofish_cosim.cosim.fmu import FMU
from robofish_cosim.cosim.fmu_errors import FMUError
from robofish_cosim.cosim.master import Master
from robofish_cosim.paths import fmu_path
from robofish_cosim.cosim.fish import PikeSystem
from robofish_cosim.cosim.system import JOINT_SIGNALS, PIKE_NCPG
from testfmus import flagcheck_fmu

ROOT = Path(__file__).resolve().parent.parent
H = 0.01


@pytest.fixture(scope="module")
def flagcheck(tmp_path_factory):
    return flagcheck_fmu(tmp_path_factory.mktemp("flagcheck"))


# ---------------------------------------------------------------------- plans and layout

def test_layout_and_plans_say_where_everything_is():
    with PikeSystem(H) as fish:
        m = fish.master
        lo = m.layout
        pike, ncpg = m.plans
        assert (pike.name, ncpg.name) == ("pike", "ncpg") and lo.names == ("pike", "ncpg")
        assert lo.size == len(m.signals) and dict(lo.alias_of) == {0: 1}  # the pike reads the NCPG's block
        # the pike's connected inputs are the last 12 outputs of the NCPG's block, then its
        # external inputs: the current, then the (unused here) inputs of its torque-driven mode
        external = lo.external_names[0]
        assert external[:2] == ("current_x", "current_y")
        assert pike.connected and pike.gather is None and pike.n_in == 12 + len(external)
        assert pike.in_offset == ncpg.out_offset + ncpg.n_out - 12
        assert pike.in_names[:12] == tuple(JOINT_SIGNALS) and ncpg.out_names[-12:] == tuple(JOINT_SIGNALS)
        assert pike.in_names[12:] == external
        assert m.signal_index["pike.current_x"] == pike.in_offset + 12
        assert pike.der is not None and pike.der.names == external and pike.der.n == 2 * len(external)
        assert list(pike.der.order) == [1] * len(external) + [2] * len(external)
        assert not ncpg.connected and ncpg.der is None and ncpg.in_offset == lo.external_offsets[1]
        assert [m.signal_index[f"pike.{v}"] for v in pike.out_names] == list(range(pike.n_out))
        assert list(pike.out_vr) == [pike.fmu.variable(v).vr for v in pike.out_names]
        # read-only, and the old private name still works
        with pytest.raises(TypeError):
            m.signal_index["pike.x"] = 3
        with pytest.raises(dataclasses.FrozenInstanceError):
            pike.n_in = 3
        text = lo.describe()
        assert "ncpg.theta[1]  (output) -> pike.theta[1]" in text and "pike.current_x  (external input)" in text
        assert f"in_offset={pike.in_offset}" in repr(pike) and pike.in_offset == len(PIKE_NCPG.record["pike"]) + 8


def test_gathered_inputs_have_a_gather_plan():
    fmus = {n: FMU(fmu_path("NCPG"), n) for n in "abc"}
    with Master(fmus, [("a.theta[1]", "c.offset[1]"), ("b.theta[2]", "c.offset[2]")], 0.005) as m:
        c = m.plans[2]
        assert c.in_offset is None and c.gather is not None and len(c.gather_buf) == c.n_in
        assert list(c.gather[:2]) == [m.index("a.theta[1]"), m.index("b.theta[2]")]
        assert 2 not in m.layout.alias_of and m.layout.alias_of == {}  # two sources: no alias for c


# ---------------------------------------------------------------------- the kernel

def _current_ramp(fish):
    port = fish.current_port
    fish.add_hook(lambda f: port.set((-0.1 * f.time, 0.03), (-0.1, 0.0), (0.0, 0.0)), every=7)


@pytest.mark.parametrize("scheme,order", [("gauss-seidel", ("pike", "ncpg")), ("gauss-seidel", ("ncpg", "pike")),
                                          ("jacobi", ("pike", "ncpg"))])
def test_python_loop_and_compiled_kernel_give_identical_signals(scheme, order, monkeypatch):
    """Input derivatives on and off, CPG changes by a hook, a snapshot restored: bitwise identical."""
    out = []
    for kernel in ("python", "native"):
        monkeypatch.setenv("ROBOFISH_KERNEL", kernel)
        with PikeSystem(H, scheme=scheme, order=order) as fish:
            assert fish.master.kernel == kernel
            _current_ramp(fish)
            fish.add_hook(lambda f: f.set_cpg(frequency=1.2, amplitudes_deg=[12, 16, 20, 24]), every=0, first=90)
            a = fish.run(steps=150)
            snap = fish.snapshot()
            b = fish.run(steps=60)
            fish.restore(snap)
            c = fish.run(steps=60)
            snap.free()
            out.append(np.vstack([a.rows, b.rows, c.rows]))
            assert np.array_equal(b.rows, c.rows)
    assert np.array_equal(out[0], out[1])
    assert np.ptp(out[0][:, fish.master.index("pike.current_x")]) > 0  # the derivatives were in use


def test_python_loop_and_compiled_kernel_agree_on_gathered_inputs():
    out = []
    for kernel in ("python", "native"):
        fmus = {n: FMU(fmu_path("NCPG"), n) for n in "abc"}
        with Master(fmus, [("a.theta[1]", "c.offset[1]"), ("b.theta[2]", "c.offset[2]")], 0.005,
                    scheme="jacobi", parameters={"b": {"frequency": 1.7}}, kernel=kernel) as m:
            assert m.kernel == kernel and m.plans[2].gather is not None
            m.initialize()
            rows = np.empty((300, len(m.signals)))
            m.step(300, record=rows)
            out.append(rows)
    assert np.array_equal(out[0], out[1])


def _failing_do_step(fmu, at_call):
    """Replace the FMU's raw doStep with one raising RuntimeError on call number `at_call`."""
    real, calls = fmu.fmi2.doStep, [0]

    def do_step(*args):
        calls[0] += 1
        if calls[0] == at_call:
            raise RuntimeError("injected failure")
        return real(*args)
    fmu.fmi2 = dataclasses.replace(fmu.fmi2, doStep=do_step)


def test_traceback_from_inside_the_python_loop_shows_its_line():
    """(An entry point replaced by a Python function: the compiled kernel cannot call it.)"""
    fmus = {"a": FMU(fmu_path("NCPG"), "a")}
    _failing_do_step(fmus["a"], at_call=4)
    with Master(fmus, [], H) as m:
        assert m.kernel == "python" and "Python functions" in m.kernel_reason
        m.initialize()
        with pytest.raises(RuntimeError, match="injected failure"):
            try:
                m.step(10)
            except RuntimeError:
                tb = traceback.format_exc()
                raise
        assert "st = do_step(c, t, h, no_set_prior)" in tb
        assert m.step_index == 3  # three complete steps counted; stepping on needs a restore or reset
        with pytest.raises(Exception, match="cut off"):
            m.step(1)


# ---------------------------------------------------------------------- noSetFMUStatePriorToCurrentPoint

def test_the_test_fmu_holds_the_master_to_the_flag(flagcheck):
    """The FMU alone: a state from before a doStep with the flag set cannot be set again."""
    with FMU(flagcheck, "f") as f:
        f.initialize(0.0, {"u": 2.0})
        s0 = f.get_state()
        f.do_step(0.5, no_set_prior=False)
        assert f.get(["y"]) == {"y": 1.0}
        f.set_state(s0, 0.0)
        assert f.get(["y"]) == {"y": 0.0}
        f.do_step(0.5)  # promise: no state before t = 0 ...
        f.set_state(s0, 0.0)  # ... and s0 is at t = 0: allowed
        f.do_step(0.5)
        f.do_step(0.5)  # promise: nothing before t = 0.5
        with pytest.raises(FMUError, match=r"state at t = 0 s is older than t = 0.5 s.*PriorToCurrentPoint"):
            f.set_state(s0, 0.0)
        f.reset()  # a new run: the promise is gone
        f.set_state(s0, 0.0)
        f.free_state(s0)


def _flag_master(path):
    m = Master({"f": FMU(path, "f")}, [], 0.1, parameters={"f": {"u": 1.0}})
    m.initialize()
    return m


def test_master_passes_false_while_a_snapshot_may_be_restored(flagcheck):
    with _flag_master(flagcheck) as m:
        assert m.no_set_prior
        m.step(3)
        snap = m.snapshot()
        assert not m.no_set_prior
        m.step(5)
        assert m.value("f.y") == pytest.approx(0.8)
        m.restore(snap)  # the FMU was told flag 0 on every step since the snapshot
        assert m.value("f.y") == pytest.approx(0.3) and m.step_index == 3
        rows = [np.empty((5, len(m.signals))) for _ in range(2)]
        m.step(5, record=rows[0])
        m.restore(snap)
        m.step(5, record=rows[1])
        assert np.array_equal(rows[0], rows[1])
        snap.free()
        assert m.no_set_prior  # no snapshot left: flag 1 again
        m.step(2)
        late = m.snapshot()  # after steps with flag 1, a new snapshot still restores fine
        m.step(4)
        m.restore(late)
        late.free()
        gone = m.snapshot()
        del gone
        gc.collect()
        assert m.no_set_prior  # a snapshot nobody holds can never be restored


def test_master_passes_true_without_snapshots(flagcheck):
    """Without a snapshot the master promises: an FMU state taken behind its back cannot be set back."""
    with _flag_master(flagcheck) as m:
        f = m.fmus[0]
        s0 = f.get_state()
        m.step(3)
        with pytest.raises(FMUError, match="older than"):
            f.set_state(s0, 0.0)
        f.free_state(s0)


def test_snapshot_taken_by_a_hook_turns_the_flag_off_for_the_rest_of_the_run(flagcheck):
    with _flag_master(flagcheck) as m:
        snaps = []
        m.add_hook(lambda mm: snaps.append(mm.snapshot()), every=0, first=4)
        m.step(10)  # one call: the kernel stops at step 4 for the hook, then goes on with flag 0
        assert len(snaps) == 1 and snaps[0].step_index == 4
        m.restore(snaps[0])
        assert m.value("f.y") == pytest.approx(0.4)
        snaps[0].free()


def test_restore_fails_if_the_master_passed_true(flagcheck, monkeypatch):
    """The same run with a master that always promises: the test FMU refuses the restore."""
    monkeypatch.setattr(Master, "no_set_prior", property(lambda self: True))
    with _flag_master(flagcheck) as m:
        m.step(3)
        snap = m.snapshot()
        m.step(5)
        with pytest.raises(FMUError, match=r"fmi2SetFMUstate .*older than t = 0.7"):
            m.restore(snap)
        snap.free()
