"""export-ssp: the SSP validates, and both fmpy.ssp.simulate_ssp and OSP's libcosim
(`CosimExecution.from_ssp_file`) run it and agree with the master."""
from __future__ import annotations

import zipfile

import numpy as np
import pytest
from fmpy.ssp.simulation import simulate_ssp
from fmpy.ssp.ssd import read_ssd, read_ssv

from robofish_cosim.cli import main as cli
from robofish_cosim.paths import fmu_path
from robofish_cosim.io.ssp import SSV_RESOURCE, export_ssp
from robofish_cosim.cosim.fish import PikeSystem
from robofish_cosim.task.command import CPGCommand
from libcosim_run import NS, simulate_and_record

H, T = 0.01, 3.0
STATE = ("x", "y", "psi", "u", "v", "r")
# not the default command, and a constant current: both must reach the FMUs through the SSVs
CPG = CPGCommand((12.0, 18.0, 24.0, 30.0), (25.0, 15.0, 15.0), 1.2)
CURRENT_X = -0.05


@pytest.fixture(scope="module")
def ssp(tmp_path_factory):
    path = tmp_path_factory.mktemp("ssp") / "robofish.ssp"
    assert cli(["export-ssp", str(path)]) == 0
    return path


@pytest.fixture(scope="module")
def ssp_current(tmp_path_factory):
    """The CPG command CPG and a constant current, both in the SSVs."""
    return export_ssp(tmp_path_factory.mktemp("ssp") / "current.ssp", cpg=CPG,
                      pike_parameters={"current_x": CURRENT_X}, duration=T)


def _master(connect_initial_values, cpg=None, current=(0.0, 0.0)):
    with PikeSystem(H, scheme="jacobi", order=("ncpg", "pike"), pike_fmu=fmu_path("Pike"), cpg=cpg,
                    pike_parameters={"current_x": current[0], "current_y": current[1]} if any(current) else None) as f:
        f.master.reset(connect_initial_values=connect_initial_values)
        return f.run(T)


def test_exported_ssp_validates(ssp):
    ssd = read_ssd(str(ssp), validate=True)
    assert {c.name for c in ssd.system.elements} == {"ncpg", "pike"}
    assert read_ssv(str(ssp), SSV_RESOURCE).parameters
    # one component-level parameter set each (what libcosim applies), names relative to the component
    for element in ssd.system.elements:
        (binding,) = element.parameterBindings
        assert binding.source == f"resources/{element.name}.ssv"
        for p in binding.parameterValues[0].parameters:
            assert "." not in p.name.split("[")[0], p.name
    assert read_ssv(str(ssp), "resources/ncpg.ssv").parameters


def test_ssd_carries_what_libcosim_requires(ssp):
    """Every connection names both its elements; DefaultExperiment has start and stop
    time and the OSP fixed-step algorithm at the 10 ms communication step."""
    from lxml import etree
    with zipfile.ZipFile(ssp) as z:
        root = etree.fromstring(z.read("SystemStructure.ssd"))
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
          "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
          "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations"}
    connections = root.findall("ssd:System/ssd:Connections/ssd:Connection", ns)
    assert len(connections) == 12
    for c in connections:
        assert {"startElement", "startConnector", "endElement", "endConnector"} <= set(c.attrib), c.attrib
    (exp,) = root.findall("ssd:DefaultExperiment", ns)
    assert float(exp.get("startTime")) == 0.0 and float(exp.get("stopTime")) == 10.0
    (alg,) = exp.findall("ssd:Annotations/ssc:Annotation[@type='com.opensimulationplatform']"
                         "/osp:Algorithm/osp:FixedStepAlgorithm", ns)
    assert float(alg.get("baseStepSize")) == H


def test_simulate_ssp_matches_master_jacobi_with_fmpy_initialisation(ssp):
    """fmpy starts every connector at 0.0, steps all components, then copies connections
    (Jacobi), and stamps each row with the step's start time.  With the same start the
    master agrees bit for bit."""
    res = simulate_ssp(str(ssp), stop_time=T, step_size=H, parameter_set=read_ssv(str(ssp), SSV_RESOURCE))
    swim = _master(connect_initial_values=False)
    n = len(swim)
    assert len(res) in (n, n + 1)  # fmpy's `while time < stop_time` may add a step from rounding
    assert np.allclose(res["time"][:n], swim.t - H)  # row time = start of the step
    for name in STATE:
        assert np.array_equal(res[f"pike.{name}"][:n], getattr(swim, name)), name


def test_simulate_ssp_applies_the_cpg_command_and_the_constant_current(ssp_current):
    res = simulate_ssp(str(ssp_current), stop_time=T, step_size=H,
                       parameter_set=read_ssv(str(ssp_current), SSV_RESOURCE))
    swim = _master(connect_initial_values=False, cpg=CPG, current=(CURRENT_X, 0.0))
    n = len(swim)
    for name in STATE:
        assert np.array_equal(res[f"pike.{name}"][:n], getattr(swim, name)), name
    still = _master(connect_initial_values=False, cpg=CPG)
    assert still.x[-1] - swim.x[-1] > 0.5 * abs(CURRENT_X) * T  # the current carried the fish back


def test_master_default_start_differs_from_fmpys_only_by_the_first_step(ssp):
    """By default the master hands the pike the NCPG's outputs at t0 (nonzero dtheta,
    ddtheta) at initialization and for the first step; fmpy hands it zeros.  The two
    trajectories differ by a small, fixed offset that does not grow into a different swim."""
    fmpy_like = _master(connect_initial_values=False)
    ours = _master(connect_initial_values=True)
    d = np.abs(ours.x - fmpy_like.x)
    assert d[0] > 0  # a real difference from the first step on
    assert np.max(d) < 5e-3
    assert abs(ours.u[-100:].mean() - fmpy_like.u[-100:].mean()) < 2e-3


def test_fmpy_only_variant_takes_a_time_varying_current(tmp_path):
    """`current_input=True`: system inputs current_x/current_y connected to the pike, for
    simulate_ssp(input=...).  fmpy copies a system input to the pike only after each
    step, like every connection: the pike sees the current one step late."""
    path = export_ssp(tmp_path / "fast.ssp", cpg=CPG, current_input=True)
    read_ssd(str(path), validate=True)
    res = simulate_ssp(str(path), stop_time=T, step_size=H, parameter_set=read_ssv(str(path), SSV_RESOURCE),
                       input={"current_x": lambda t: CURRENT_X})
    with PikeSystem(H, scheme="jacobi", order=("ncpg", "pike"), pike_fmu=fmu_path("Pike"), cpg=CPG) as f:
        f.master.reset(connect_initial_values=False)
        first = f.run(steps=1)
        f.set_current(CURRENT_X, 0.0)
        rest = f.run(T - H)
    x = np.concatenate([first.x, rest.x])
    assert np.array_equal(res["pike.x"][:len(x)], x)


# --- OSP libcosim ---------------------------------------------------------------------

def _libcosim(ssp_file, step_size=None):
    """Run the SSP in libcosim for T; pike STATE at every step after t = 0, and the times."""
    pytest.importorskip("libcosimpy")
    from libcosimpy._internal import get_last_error_message
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.ERROR)
    try:
        ex = CosimExecution.from_ssp_file(str(ssp_file), **({"step_size": step_size} if step_size else {}))
    except AssertionError:
        pytest.fail(f"libcosim refused {ssp_file.name}: {get_last_error_message()}")
    pike = {s.name.decode(): s.index for s in ex.slave_infos()}["pike"]
    refs = {v.name.decode(): v.reference for v in ex.slave_variables(pike)}
    return simulate_and_record(ex, pike, refs, STATE, T, H)


def test_libcosim_loads_the_ssp_and_matches_the_master(ssp):
    """libcosim takes the 10 ms fixed step from the SSD's OSP annotation, couples by Jacobi
    and hands the pike the NCPG's outputs after initialization: the master's default
    start.  Bit for bit."""
    times, lc = _libcosim(ssp)
    swim = _master(connect_initial_values=True)
    assert len(times) == len(swim) and np.allclose(times, swim.t)
    for name in STATE:
        assert np.array_equal(lc[name], getattr(swim, name)), (name, np.max(np.abs(lc[name] - getattr(swim, name))))
    assert swim.x[-1] > 0.2  # it swam


def test_libcosim_applies_the_component_parameter_sets(ssp_current):
    """The CPG command and the current reach the FMUs through the component-level SSVs
    (libcosim ignores the system-level one); a step size given to from_ssp_file too."""
    times, lc = _libcosim(ssp_current, step_size=int(H * NS))
    swim = _master(connect_initial_values=True, cpg=CPG, current=(CURRENT_X, 0.0))
    for name in STATE:
        assert np.array_equal(lc[name], getattr(swim, name)), (name, np.max(np.abs(lc[name] - getattr(swim, name))))
    default = _master(connect_initial_values=True)
    assert np.max(np.abs(swim.x - default.x)) > 0.01  # not the default swim
