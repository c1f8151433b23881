"""export-ssp in a third, independent importer: OMSimulator 3.0's Python API (issue 26,
item 4).  The FMI 2.0 exports (the paper system, the servo configuration, a scenario's
parameters, a user's FMU) against the master coupling the same system Jacobi at the same
step with its default start (OMSimulator, like libcosim, hands the outputs after
initialization on); a user's FMI 3.0 FMU in that system, connected by its scalars; and
what OMSimulator does with the FMI 3.0 twins, whose connected variables are arrays (it
reads every variable as one value: docs/interop.md).  Skipped,
saying why, where OMSimulator is not importable."""
from __future__ import annotations

import numpy as np
import pytest

from robofish_cosim.cli import main as cli
from robofish_cosim.cosim.configurations import configuration
from robofish_cosim.cosim.fish import PikeSystem
from robofish_cosim.io.ssp import export_system_ssp, scenario_ssp_system
from robofish_cosim.scenario import parse_scenario
import fmu_build
from fmu_build.build import build_model, fmi_out
from omsimulator_run import omsimulator, run_ssp
from test_ssp_fmi3 import typed3_scenario
from testfmus import typed3_fmu, typed_fmu

H, T = 0.01, 2.0
N = int(round(T / H))
PIKE = ("pike.x", "pike.y", "pike.psi", "pike.u", "pike.v", "pike.r", "pike.power")
SERVO = PIKE + (*(f"servo.thermal_load[{k}]" for k in range(1, 5)),
                *(f"servo.electrical_power[{k}]" for k in range(1, 5)), "servo.total_electrical_energy")

oms = omsimulator()  # skips the module where OMSimulator is missing


def _master(arguments: dict, connect_initial_values: bool = True):
    with PikeSystem(**{"comm_step": H, **arguments, "scheme": "jacobi"}) as fish:
        fish.master.reset(connect_initial_values=connect_initial_values)
        return fish.run(T)


def _assert_equal(got: dict, swim, names):
    for name in names:
        want = swim.signal(name)
        assert len(want) == N
        assert np.array_equal(got[name], want), (name, float(np.max(np.abs(got[name] - want))))


def _export(tmp_path, *args) -> str:
    path = tmp_path / "robofish.ssp"
    assert cli(["export-ssp", str(path), *args]) == 0
    return str(path)


def test_omsimulator_runs_the_paper_system_like_the_master(tmp_path):
    """Bit for bit, the pike's state and power at every step; the master started as fmpy
    starts (every connector at 0.0) is not what OMSimulator runs."""
    got = run_ssp(tmp_path, _export(tmp_path), PIKE, H, N)
    _assert_equal(got, _master({"order": ("ncpg", "pike")}), PIKE)
    fmpy_start = _master({"order": ("ncpg", "pike")}, connect_initial_values=False)
    assert not np.array_equal(got["pike.r"], fmpy_start.r)
    assert got["pike.x"][-1] > 0.2  # it swam


def test_omsimulator_runs_the_servo_configuration_like_the_master(tmp_path):
    got = run_ssp(tmp_path, _export(tmp_path, "--configuration", "bounded"), SERVO, H, N)
    _assert_equal(got, _master(configuration("bounded").system_arguments()), SERVO)
    assert got["servo.thermal_load[4]"][-1] > 0


def test_the_scenarios_parameters_arrive_in_omsimulator(tmp_path):
    """A weaker tail servo (servo table) and denser water ([parameters.pike]) reach the
    FMUs through the component SSVs: bit for bit the master on the scenario's system, which
    differs from the configuration's."""
    sc = parse_scenario({"name": "weak_tail", "duration": T, "parameters": {"pike": {"rho": 1025.0}},
                         "servo": {"preset": "standard", "stall_torque[4]": 2.0}},
                        str(tmp_path / "weak_tail.toml"), tmp_path)
    got = run_ssp(tmp_path, export_system_ssp(tmp_path / "weak_tail.ssp", scenario_ssp_system(sc)), SERVO, H, N)
    _assert_equal(got, _master(sc.system_arguments()), SERVO)
    default = _master(configuration("bounded").system_arguments())
    assert np.max(np.abs(got["pike.x"] - default.x)) > 1e-3
    assert not np.array_equal(got["servo.thermal_load[4]"], default.signal("servo.thermal_load[4]"))


def test_a_users_fmu_runs_in_omsimulator_like_the_master(tmp_path):
    """The servo system with the typed test FMU integrating pike.u: the fish, the servos
    and the user FMU's Real, Integer and Boolean outputs bit for bit; its integral within
    1e-15 relative (OMSimulator hands an FMU the step as (t + h) - t of its summed time, a
    few ulp off h, and the typed FMU integrates with that h itself; r_echo = 2 r_in + i_in
    does not use h: bit for bit, one step ahead of the master's record, because OMSimulator
    sets the new inputs at the end of its step, and getValue after stepUntil reads this
    direct-feedthrough output of them).  No String parameter: OMSimulator v3.0.0-114 cannot set one from an
    SSV (its capi.setString hands ctypes a str; fixed upstream, #1552)."""
    typed = typed_fmu(tmp_path)
    sc = parse_scenario({"name": "typed", "duration": T, "parameters": {"pike": {"rho": 1025.0}},
                         "system": {"fmu": [{"name": "typed", "path": str(typed)}],
                                    "connection": [{"from": "pike.u", "to": "typed.r_in"}]}},
                        str(tmp_path / "typed.toml"), tmp_path)
    exact = ("pike.x", "pike.u", "servo.thermal_load[4]", "typed.count", "typed.odd")
    got = run_ssp(tmp_path, export_system_ssp(tmp_path / "typed.ssp", scenario_ssp_system(sc)),
                  exact + ("typed.r_sum", "typed.r_echo"), H, N)
    swim = _master(sc.system_arguments())
    _assert_equal(got, swim, exact)
    assert np.array_equal(got["typed.r_echo"][:-1], swim.signal("typed.r_echo")[1:])
    assert np.allclose(got["typed.r_sum"], swim.signal("typed.r_sum"), rtol=1e-15, atol=1e-16)
    assert got["typed.count"][-1] == N


def test_two_instances_and_an_enumeration_connection_run_in_omsimulator(tmp_path):
    """Two instances of the typed FMU (one resources/typed.fmu), connected Integer, Boolean
    and Enumeration, which neither fmpy nor libcosim runs: the Enumeration arrives (t2's mode
    after t1's, "fast", the master's), the fish and t1 bit for bit; t2's direct-feedthrough
    echoes of those inputs one step ahead of the master's record (above; i_echo = i_in +
    count adds this step's count to the next step's input: one less)."""
    typed = typed_fmu(tmp_path)
    fmus = [{"name": "t1", "path": str(typed)}, {"name": "t2", "path": str(typed)}]
    connections = [{"from": "t1.count", "to": "t2.i_in"}, {"from": "t1.odd", "to": "t2.b_in"},
                   {"from": "t1.e_echo", "to": "t2.e_in"}, {"from": "pike.u", "to": "t1.r_in"}]
    sc = parse_scenario({"name": "two", "duration": T, "configuration": "paper",
                         "system": {"fmu": fmus, "connection": connections}}, str(tmp_path / "two.toml"), tmp_path)
    exact = ("pike.x", "t1.count", "t1.r_sum", "t2.e_echo")
    got = run_ssp(tmp_path, export_system_ssp(tmp_path / "two.ssp", scenario_ssp_system(sc)),
                  exact + ("t2.i_echo", "t2.b_echo", "t2.r_echo"), H, N)
    swim = _master(sc.system_arguments())
    _assert_equal(got, swim, ("pike.x", "t1.count", "t2.e_echo"))
    assert set(got["t2.e_echo"]) == {3}  # fast: after t1's slow (without the connection: slow)
    assert np.allclose(got["t1.r_sum"], swim.signal("t1.r_sum"), rtol=1e-15, atol=1e-16)
    for name in ("t2.b_echo", "t2.r_echo"):
        assert np.array_equal(got[name][:-1], swim.signal(name)[1:]), name
    assert np.array_equal(got["t2.i_echo"][:-1], swim.signal("t2.i_echo")[1:] - 1)


def test_an_fmi3_users_fmu_runs_in_omsimulator_like_the_master(tmp_path):
    """FMI 2.0 and 3.0 in one SSP: the servo configuration with the FMI 3.0 typed test FMU
    fed pike.u (its scalars connected and recorded, its arrays not: test_ssp_fmi3.py).
    The fish, the servos and the FMU's Float64, Int32 and Boolean outputs bit for bit; its
    direct-feedthrough r_echo bit for bit one step ahead, its integral within 1e-15
    relative (both as for the FMI 2.0 typed FMU above)."""
    sc = typed3_scenario(tmp_path, typed3_fmu(tmp_path))
    exact = ("pike.x", "pike.u", "servo.thermal_load[4]", "typed.count", "typed.i_echo", "typed.odd")
    got = run_ssp(tmp_path, export_system_ssp(tmp_path / "typed3.ssp", scenario_ssp_system(sc)),
                  exact + ("typed.r_sum", "typed.r_echo"), H, N)
    swim = _master(sc.system_arguments())
    _assert_equal(got, swim, exact)
    assert np.array_equal(got["typed.r_echo"][:-1], swim.signal("typed.r_echo")[1:])
    assert np.allclose(got["typed.r_sum"], swim.signal("typed.r_sum"), rtol=1e-15, atol=1e-16)
    assert got["typed.count"][-1] == N and got["typed.r_sum"][-1] > 0.2


@pytest.fixture(scope="module")
def fmi3_twins(tmp_path_factory) -> dict[str, object]:
    """The FMI 3.0 builds of NCPG and Pike (linux64, into a private folder)."""
    out = fmi_out(tmp_path_factory.mktemp("fmi3"), 3)
    folders = {fmu_build.load_model(f).name: f for f in fmu_build.model_folders()}
    return {m: build_model(folders[m], out, False, validate=False, win64=False, fmi_version=3)
            for m in ("NCPG", "Pike")}


def test_omsimulator_reads_an_fmi3_array_variable_as_one_value(tmp_path, fmi3_twins):
    """What blocks the FMI 3.0 export here: OMSimulator 3.0 loads the FMI 3.0 twins, but
    gets and sets every variable as one value (fmi3GetFloat64 with nValues = 1), and each
    connected variable of the twins is an array of 4.  The N-CPG -> pike system of the FMI
    3.0 twins, built with OMSimulator's own API and connected the only way it names an FMI
    3.0 variable (the array as one connector), does not initialize; neither does it know
    an element ("theta[1]": no such variable).  When this test fails, OMSimulator has
    learnt arrays: lift export-ssp's refusal of FMI 3.0 FMUs."""
    ncpg, pike = fmi3_twins["NCPG"], fmi3_twins["Pike"]

    def system(connector):
        ssp = oms.SSP(temp_dir=str(tmp_path))
        for name, fmu in (("ncpg", ncpg), ("pike", pike)):
            ssp.addResource(str(fmu), f"resources/{name}.fmu")
            ssp.addComponent(oms.CRef("default", name), f"resources/{name}.fmu")
        for var in ("theta", "dtheta", "ddtheta"):
            ssp.addConnection(oms.CRef("default", "ncpg", connector(var)), oms.CRef("default", "pike", connector(var)))
        path = tmp_path / f"fmi3_{connector('v')}.ssp"
        ssp.export(str(path))
        return path

    with pytest.raises(RuntimeError, match="initialize"):
        run_ssp(tmp_path, system(lambda v: v), PIKE, H, 10)
    with pytest.raises((RuntimeError, ValueError, KeyError)):
        run_ssp(tmp_path, system(lambda v: f"{v}[1]"), PIKE, H, 10)
