"""The FMUs in an independent importer: OSP's libcosim (PyPI libcosimpy)."""
from __future__ import annotations

import numpy as np
import pytest

from robofish_cosim.ncpg import PAPER_FREQUENCY_HZ, cpg_inputs, run_ncpg

libcosim = pytest.importorskip("libcosimpy")
from libcosimpy.CosimEnums import CosimVariableType  # noqa: E402
from libcosimpy.CosimExecution import CosimExecution  # noqa: E402
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level  # noqa: E402
from libcosimpy.CosimObserver import CosimObserver  # noqa: E402
from libcosimpy.CosimSlave import CosimLocalSlave  # noqa: E402

NS = 1_000_000_000


def run_libcosim(fmu, inputs: dict[str, float], duration: float, step: float, names: list[str]):
    """Simulate one FMU in libcosim; return {name: samples} at every step after t = 0."""
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_step_size(step_size=int(round(step * NS)))
    idx = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmu), instance_name="ncpg"))
    refs = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}
    for name, value in inputs.items():
        ex.real_initial_value(idx, refs[name], value)
    obs = CosimObserver.create_time_series(buffer_size=int(duration / step) + 10)
    ex.add_observer(obs)
    for n in names:
        obs.start_time_series(idx, value_reference=refs[n], variable_type=CosimVariableType.REAL)
    assert ex.simulate_until(target_time=int(round(duration * NS)))
    n_steps = int(round(duration / step))
    out = {}
    for n in names:
        times, steps, values = obs.time_series_real_samples(idx, refs[n], from_step=1, sample_count=n_steps)
        out[n] = np.array(values)
    return np.array(times) / NS, out


def test_ncpg_theta_in_libcosim_matches_fmpy(ncpg_fmu):
    inputs = cpg_inputs((10, 15, 20, 25), (30, 15, 15), PAPER_FREQUENCY_HZ)
    names = [f"theta[{i}]" for i in range(1, 5)]
    times, lc = run_libcosim(ncpg_fmu, inputs, 3.0, 0.01, names)
    ref = run_ncpg(3.0, start=inputs, step=0.01)
    assert len(times) == 300 and np.allclose(times, ref.t[1:])
    for i, n in enumerate(names):
        assert np.max(np.abs(lc[n] - ref.theta[1:, i])) < 1e-9
    assert np.ptp(lc["theta[4]"]) > 0.5  # it really swung
