"""The FMUs in an independent importer: OSP's libcosim (PyPI libcosimpy)."""
from __future__ import annotations

import numpy as np
import pytest

from robofish_cosim.experiments.cpg_tools.cpg_alone import run_ncpg
from robofish_cosim.task.command import cpg_inputs
from robofish_cosim.task.paper import PAPER_FREQUENCY_HZ

libcosim = pytest.importorskip("libcosimpy")
from libcosimpy.CosimEnums import CosimVariableType  # noqa: E402
from libcosimpy.CosimExecution import CosimExecution  # noqa: E402
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level  # noqa: E402
from libcosimpy.CosimObserver import CosimObserver  # noqa: E402
from libcosimpy.CosimSlave import CosimLocalSlave  # noqa: E402
from libcosim_run import NS, simulate_and_record  # noqa: E402


def run_libcosim(fmu, inputs: dict[str, float], duration: float, step: float, names: list[str]):
    """Simulate one FMU in libcosim; return {name: samples} at every step after t = 0."""
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_step_size(step_size=int(round(step * NS)))
    idx = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmu), instance_name="ncpg"))
    refs = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}
    for name, value in inputs.items():
        ex.real_initial_value(idx, refs[name], value)
    return simulate_and_record(ex, idx, refs, names, duration, step)


def test_ncpg_theta_in_libcosim_matches_fmpy(ncpg_fmu):
    inputs = cpg_inputs((10, 15, 20, 25), (30, 15, 15), PAPER_FREQUENCY_HZ)
    names = [f"theta[{i}]" for i in range(1, 5)]
    times, lc = run_libcosim(ncpg_fmu, inputs, 3.0, 0.01, names)
    ref = run_ncpg(3.0, start=inputs, step=0.01)
    assert len(times) == 300 and np.allclose(times, ref.t[1:])
    for i, n in enumerate(names):
        assert np.max(np.abs(lc[n] - ref.theta[1:, i])) < 1e-9
    assert np.ptp(lc["theta[4]"]) > 0.5  # it really swung


JOINT_SIGNALS = [f"{s}[{i}]" for s in ("theta", "dtheta", "ddtheta") for i in range(1, 5)]


def jacobi_under_fmpy(ncpg_path, pike_path, inputs, duration, step):
    """NCPG -> Pike as libcosim's fixed-step algorithm couples them: every FMU steps
    from t to t+h with the inputs it had at t, then outputs are passed on (Jacobi);
    connected inputs take the outputs' values after initialization."""
    from robofish_cosim.cosim.fmu import FMU
    with FMU(ncpg_path, "ncpg") as ncpg, FMU(pike_path, "pike") as pike:
        ncpg.initialize(0.0, inputs)
        out = ncpg.buffer(JOINT_SIGNALS)
        inp = pike.buffer(JOINT_SIGNALS)
        ncpg.get_real(out)
        inp.values[:] = out.values
        pike.set_real(inp)  # libcosim sets connected inputs during initialization, after the outputs settle
        pike.initialize(0.0)
        state = pike.buffer(["x", "y", "psi"])
        rows = []
        for _ in range(int(round(duration / step))):
            ncpg.get_real(out)
            inp.values[:] = out.values
            pike.set_real(inp)
            ncpg.do_step(step)
            pike.do_step(step)
            rows.append(pike.get_real(state).copy())
        return np.array(rows)


def test_ncpg_driving_pike_in_libcosim_matches_fmpy_jacobi(ncpg_fmu):
    from robofish_cosim.paths import fmu_path
    pike_fmu = fmu_path("Pike")
    log_output_level(CosimLogLevel.ERROR)
    step, duration = 0.01, 4.0
    inputs = cpg_inputs((10, 15, 20, 25), (30, 15, 15), PAPER_FREQUENCY_HZ)
    ex = CosimExecution.from_step_size(step_size=int(round(step * NS)))
    i_cpg = ex.add_local_slave(CosimLocalSlave(fmu_path=str(ncpg_fmu), instance_name="ncpg"))
    i_pike = ex.add_local_slave(CosimLocalSlave(fmu_path=str(pike_fmu), instance_name="pike"))
    ref_cpg = {v.name.decode(): v.reference for v in ex.slave_variables(i_cpg)}
    ref_pike = {v.name.decode(): v.reference for v in ex.slave_variables(i_pike)}
    for name, value in inputs.items():
        ex.real_initial_value(i_cpg, ref_cpg[name], value)
    for s in JOINT_SIGNALS:
        assert ex.connect_real_variables(i_cpg, ref_cpg[s], i_pike, ref_pike[s]) == 0  # libcosimc: 0 = success
    obs = CosimObserver.create_time_series(buffer_size=int(duration / step) + 10)
    ex.add_observer(obs)
    names = ["x", "y", "psi"]
    for n in names:
        obs.start_time_series(i_pike, value_reference=ref_pike[n], variable_type=CosimVariableType.REAL)
    assert ex.simulate_until(target_time=int(round(duration * NS)))
    n = int(round(duration / step))
    lc = np.column_stack([np.array(obs.time_series_real_samples(i_pike, ref_pike[k], from_step=1, sample_count=n)[2])
                          for k in names])
    ref = jacobi_under_fmpy(ncpg_fmu, pike_fmu, inputs, duration, step)
    assert lc.shape == ref.shape
    assert np.max(np.abs(lc - ref)) < 1e-9, np.max(np.abs(lc - ref))
    assert ref[-1, 0] > 0.3  # the fish swam
