"""The compiled stepping kernel (robofish_cosim/cosim/native_kernel.py): the same signals,
bit for bit, as the Python loop on every scenario; the same ends (fmi2Discard, fmi2Error);
the Python loop, with its reason said once, where the kernel cannot step."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from robofish_cosim.cosim import native_kernel
from robofish_cosim.cosim.fish import PikeSystem
from robofish_cosim.cosim.fmu import FMU
from robofish_cosim.cosim.fmu_errors import FMUError
from robofish_cosim.cosim.master import Master
from robofish_cosim.cosim.plan import MasterError
from robofish_cosim.experiments.single_run.run import run_scenario
from robofish_cosim.paths import SCENARIO_DIR

sys.path.insert(0, str(Path(__file__).resolve().parent))
from testfmus import FLAGCHECK, build_test_fmu, typed_fmu  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))
from compare_runs import compare  # noqa: E402

SCENARIOS = sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def test_the_default_systems_step_compiled():
    for config in ({}, {"configuration": "bounded"}):
        from robofish_cosim.scenario import parse_scenario
        sc = parse_scenario({"name": "k", "duration": 1.0, **config}, source="test")
        with PikeSystem(**sc.system_arguments(), ) as s:
            assert s.master.kernel == "native", s.master.kernel_reason
            assert s.master.kernel_reason == ""


@pytest.mark.slow
@pytest.mark.parametrize("name", SCENARIOS)
def test_every_scenario_is_bit_identical_under_both_kernels(name, tmp_path, monkeypatch):
    outs = {}
    for kernel in ("python", "native"):
        monkeypatch.setenv(native_kernel.ENV_KERNEL, kernel)
        outs[kernel] = tmp_path / kernel
        res = run_scenario(SCENARIO_DIR / f"{name}.toml", outs[kernel], plots=False)
        assert res.summary["status"] == "complete"
    differences = compare(outs["python"], outs["native"])
    assert differences == [], differences[:5]


@pytest.mark.parametrize("h", [0.001, 0.01])
def test_recorded_rows_and_state_equal_the_python_loop_across_hooks_and_restores(h, monkeypatch):
    rows, finals = {}, {}
    for kernel in ("python", "native"):
        monkeypatch.setenv(native_kernel.ENV_KERNEL, kernel)
        with PikeSystem(comm_step=h) as s:
            assert s.master.kernel == kernel
            calls = []
            s.add_hook(lambda sys_: calls.append(sys_.time), every=37)
            a = s.run(0.5)
            snap = s.snapshot()  # noSetFMUStatePriorToCurrentPoint = false while it lives
            b = s.run(0.3)
            s.restore(snap)
            c = s.run(0.3)
            snap.free()
            s.set_cpg(amplitudes_deg=[5, 10, 15, 20])
            s.set_current(0.1, -0.05, 0.01, 0.0)  # input derivatives passed
            d = s.run(0.4)
            rows[kernel] = np.vstack([a.rows, b.rows, c.rows, d.rows])
            finals[kernel] = (s.master.signals.copy(), s.master.step_index, calls)
    assert np.array_equal(rows["python"], rows["native"])
    assert np.array_equal(finals["python"][0], finals["native"][0])
    assert finals["python"][1:] == finals["native"][1:]


def _flagcheck_variant(tmp_path, name, at_step_code):
    """flagcheck with `at_step_code` run first in fmi2DoStep (its Instance *m is `c`)."""
    src = (FLAGCHECK / "flagcheck.c").read_text()
    head = "fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set_fmu_state_prior) {"
    assert head in src
    src = src.replace(head, head + "\n    " + at_step_code)
    return build_test_fmu(src, FLAGCHECK / "modelDescription.xml", tmp_path / name)


def _pair(path, kernel):
    m = Master({"a": FMU(path, "a"), "b": FMU(path, "b")}, [("a.y", "b.u")], 0.001,
               parameters={"a": {"u": 1.0}}, kernel=kernel)
    m.initialize()
    return m


def test_a_discarded_step_ends_the_run_alike(tmp_path):
    path = _flagcheck_variant(tmp_path, "discard", "if (t >= 0.0095) return fmi2Discard;")
    got = {}
    for kernel in ("python", "native"):
        m = _pair(path, kernel)
        assert m.kernel == kernel
        rec = np.zeros((50, len(m.signals)))
        done = m.step(50, record=rec)
        got[kernel] = (done, m.step_index, m.end.fmu, m.end.step_index, rec.copy(), m.signals.copy())
        with pytest.raises(MasterError, match="cut off"):
            m.step(1)
        m.close()
    p, n = got["python"], got["native"]
    assert p[0] == n[0] == 10 and p[1:4] == n[1:4]
    assert np.array_equal(p[4], n[4]) and np.array_equal(p[5], n[5])


def test_a_failed_call_raises_the_same_fmu_error(tmp_path):
    path = _flagcheck_variant(tmp_path, "error", "if (t >= 0.0045) return fmi2Error;")
    messages = {}
    for kernel in ("python", "native"):
        m = _pair(path, kernel)
        with pytest.raises(FMUError) as e:
            m.step(20)
        messages[kernel] = (str(e.value), m.step_index)
        m.close()
    assert messages["python"] == messages["native"]
    assert "fmi2DoStep at t = 0.005 s returned fmi2Error" in messages["native"][0] and messages["native"][1] == 5


def test_fmus_with_non_real_per_step_calls_step_in_python_and_say_why(tmp_path):
    path = typed_fmu(tmp_path / "typed")
    m = Master({"t": FMU(path, "t")}, [], 0.01)
    assert m.kernel == "python" and "non-Real" in m.kernel_reason and "t " in m.kernel_reason + " "
    m.close()
    with pytest.raises(MasterError, match="kernel = 'native', but t sets or reads non-Real"):
        Master({"t": FMU(path, "t")}, [], 0.01, kernel="native")
    with pytest.raises(MasterError, match="kernel = 'fast': expected one of"):
        Master({"t": FMU(path, "t")}, [], 0.01, kernel="fast")


def test_the_reason_is_said_once_per_process(tmp_path):
    path = typed_fmu(tmp_path / "typed")
    code = (f"import sys; sys.path.insert(0, {str(ROOT)!r})\n"
            "from robofish_cosim.cosim.fmu import FMU\nfrom robofish_cosim.cosim.master import Master\n"
            f"for _ in range(3): Master({{'t': FMU({str(path)!r}, 't')}}, [], 0.01).close()\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    notes = [line for line in r.stderr.splitlines() if line.startswith("note: the master steps in Python")]
    assert len(notes) == 1, r.stderr


def test_a_stale_or_missing_library_is_never_run(tmp_path, monkeypatch):
    import fmu_build.native_kernel as build
    lib = tmp_path / native_kernel.KERNEL_FILE
    lib.parent.mkdir(parents=True)
    source = tmp_path / "stepping_kernel.c"
    source.write_text(build.KERNEL_SOURCE.read_text() + "\n/* another version */\n")
    r = subprocess.run(build.kernel_compile_command(lib, source), capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    monkeypatch.setattr(native_kernel, "library_path", lambda: lib)
    lib_, why = native_kernel.load_library()
    assert lib_ is None and "built from another stepping_kernel.c" in why
    monkeypatch.setattr(native_kernel, "library_path", lambda: tmp_path / "nowhere.so")
    lib_, why = native_kernel.load_library()
    assert lib_ is None and "no compiled kernel" in why and "robofish build" in why


def _fmus_agree_with_the_master(m) -> bool:
    """Every FMU takes a step from the master's time (each refuses another time)."""
    return all(p.calls.doStep(p.calls.component, m.time, m.step_size, 1) <= 1 for p in m.plans)


def test_a_ctrl_c_between_calls_counts_exactly_the_steps_done(monkeypatch):
    """The C loop cannot be interrupted; a KeyboardInterrupt raised as a call returns (here:
    as the third call of rf_step returns) leaves the master at its FMUs' time."""
    with PikeSystem(comm_step=0.001) as fish:
        m = fish.master
        kernel = m.native_kernel
        real, calls = kernel.lib.rf_step, []

        def step_then_interrupt(*args):
            status = real(*args)
            calls.append(status)
            if len(calls) == 3:
                raise KeyboardInterrupt
            return status
        monkeypatch.setattr(kernel, "lib", type("Lib", (), {"rf_step": staticmethod(step_then_interrupt)})())
        with pytest.raises(KeyboardInterrupt):
            m.step(5 * native_kernel.CHUNK)
        assert m.step_index == 3 * native_kernel.CHUNK
        assert _fmus_agree_with_the_master(m)


def test_a_read_only_record_goes_through_the_python_loop():
    with PikeSystem(comm_step=0.01) as fish:
        m = fish.master
        rec = np.zeros((5, len(m.signals)))
        rec.setflags(write=False)
        assert not native_kernel.record_fits(rec, len(m.signals))
        with pytest.raises(ValueError, match="read-only"):
            m.step(5, record=rec)


@pytest.mark.parametrize("value, expected", [("Python", "$ROBOFISH_KERNEL = 'Python': expected one of auto, "
                                                        "native, python")])
def test_a_bad_robofish_kernel_is_one_line(value, expected, tmp_path):
    import os
    r = subprocess.run([sys.executable, "-m", "robofish_cosim.cli", "run", str(SCENARIO_DIR / "calm.toml"),
                        "--duration", "1", "--out", str(tmp_path / "run"), "--quiet"],
                       env=dict(os.environ, ROBOFISH_KERNEL=value), capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr
    assert expected in r.stderr.strip().splitlines()[-1] and "Traceback" not in r.stderr
