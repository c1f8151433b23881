"""export-ssp of any system a scenario describes (issue 26, item 4): the servo
configuration (N-CPG, Servo, torque-driven pike) and a scenario's [system] with a user's
FMU, run by fmpy's simulate_ssp and by OSP libcosim's from_ssp_file, against the master
coupling the same system Jacobi at the same step (both importers' scheme).  fmpy starts
every connector at 0.0 (the master's `connect_initial_values=False`), libcosim hands the
outputs after initialization on (the master's default)."""
from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy.ssp.simulation import simulate_ssp
from fmpy.ssp.ssd import read_ssd, read_ssv
from lxml import etree

from robofish_cosim.cli import main as cli
from robofish_cosim.cosim.configurations import configuration
from robofish_cosim.cosim.fish import PikeSystem
from robofish_cosim.cosim.servo_system import SERVO_CONNECTIONS, SERVO_ORDER
from robofish_cosim.errors import InputError
from robofish_cosim.io.ssp import (README, SSV_RESOURCE, export_ssp, export_system_ssp, fmpy_parameter_set,
                                   scenario_ssp_system)
from robofish_cosim.io.ssp_xml import ANNOTATION, RF_NS
from robofish_cosim.scenario import load_scenario, parse_scenario
from fmi3_builds import fmi_builds  # noqa: F401 (the fixture)
from testfmus import typed_fmu

ROOT = Path(__file__).resolve().parent.parent

H, T = 0.01, 2.0
NS = 1_000_000_000
SERVO_SIGNALS = ("pike.x", "pike.y", "pike.psi", "pike.u", "pike.v", "pike.r", "pike.power",
                 *(f"servo.thermal_load[{k}]" for k in range(1, 5)),
                 *(f"servo.electrical_power[{k}]" for k in range(1, 5)), "servo.total_electrical_energy")
XMLNS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
         "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon", "rf": RF_NS}
#: the servo scenario's changes from the bounded configuration: a weaker tail servo and denser water
SERVO_SCENARIO = {"name": "weak_tail", "duration": T, "servo": {"preset": "standard", "stall_torque[4]": 2.0},
                  "parameters": {"pike": {"rho": 1025.0}}}


def _master(description_args: dict, connect_initial_values: bool, scheme: str = "jacobi"):
    with PikeSystem(**{"comm_step": H, **description_args, "scheme": scheme}) as fish:
        fish.master.reset(connect_initial_values=connect_initial_values)
        swim = fish.run(T)
        return swim, {ref: fish.master.value(ref) for ref in fish.master.signal_index if ref.startswith("typed.s_")}


def _fmpy(path):
    return simulate_ssp(str(path), stop_time=T, step_size=H, parameter_set=fmpy_parameter_set(path))


def _libcosim(path, signals):
    """Run the SSP in libcosim (step from the SSD) for T: every step's value of each
    "instance.variable" of `signals` (Real or Integer), and the last value of each String
    output of the system."""
    pytest.importorskip("libcosimpy")
    from libcosimpy._internal import get_last_error_message
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    log_output_level(CosimLogLevel.ERROR)
    try:
        ex = CosimExecution.from_ssp_file(str(path))
    except AssertionError:
        pytest.fail(f"libcosim refused {path.name}: {get_last_error_message()}")
    index = {s.name.decode(): s.index for s in ex.slave_infos()}
    variables = {name: {v.name.decode(): v for v in ex.slave_variables(i)} for name, i in index.items()}
    n = int(round(T / H))
    series, last = CosimObserver.create_time_series(buffer_size=n + 10), CosimObserver.create_last_value()
    ex.add_observer(series)
    ex.add_observer(last)
    kinds = {}
    for ref in signals:
        inst, var = ref.split(".", 1)
        v = variables[inst][var]
        kinds[ref] = CosimVariableType(v.type)
        series.start_time_series(index[inst], value_reference=v.reference, variable_type=kinds[ref])
    assert ex.simulate_until(target_time=int(round(T * NS)))
    out = {}
    for ref in signals:
        inst, var = ref.split(".", 1)
        get = series.time_series_real_samples if kinds[ref] is CosimVariableType.REAL \
            else series.time_series_integer_samples
        _, _, values = get(index[inst], variables[inst][var].reference, from_step=1, sample_count=n)
        out[ref] = np.array(values)
    strings = {f"{inst}.{name}": last.last_string_values(index[inst], [v.reference])[0].decode()
               for inst, vs in variables.items() for name, v in vs.items()
               if v.type == CosimVariableType.STRING.value and name.startswith("s_")}
    return out, strings


def _assert_equal(got, swim, names):
    for name in names:
        want = swim.signal(name)
        have = np.asarray(got[name][:len(want)], float)
        assert np.array_equal(have, want), (name, float(np.max(np.abs(have - want))))


# --- the servo configuration ----------------------------------------------------------

@pytest.fixture(scope="module")
def bounded_ssp(tmp_path_factory):
    path = tmp_path_factory.mktemp("ssp") / "bounded.ssp"
    assert cli(["export-ssp", str(path), "--configuration", "bounded"]) == 0
    return path


@pytest.fixture(scope="module")
def servo_scenario(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("servo")
    sc = parse_scenario(SERVO_SCENARIO, str(tmp / "weak_tail.toml"), tmp)
    return sc, export_system_ssp(tmp / "weak_tail.ssp", scenario_ssp_system(sc))


def test_servo_ssp_validates_and_declares_no_unconnected_input(bounded_ssp):
    """The SSD and every SSV validate against fmpy's SSP 1.0 schemas; three components in
    the master's stepping order, every connection of the servo system, each FMU once;
    an input connector only where a connection feeds it (fmpy writes 0.0 to any other
    input connector before every step)."""
    ssd = read_ssd(str(bounded_ssp), validate=True)
    assert [c.name for c in ssd.system.elements] == list(SERVO_ORDER)
    assert len(ssd.system.connections) == len(SERVO_CONNECTIONS)
    fed = {(c.endElement, c.endConnector) for c in ssd.system.connections}
    for element in ssd.system.elements:
        inputs = {(element.name, k.name) for k in element.connectors if k.kind == "input"}
        assert inputs <= fed, inputs - fed
        (binding,) = element.parameterBindings
        assert binding.parameterValues[0].parameters  # read and validated by read_ssd
    with zipfile.ZipFile(bounded_ssp) as z:
        names = z.namelist()
    assert sorted(n for n in names if n.endswith(".fmu")) == ["resources/NCPG.fmu", "resources/Pike.fmu",
                                                              "resources/Servo.fmu"]
    pike = {p.name: (p.type, p.value) for p in read_ssv(str(bounded_ssp), "resources/pike.ssv").parameters}
    assert pike["torque_driven"] == ("Boolean", "true") and pike["fin_unsteady"] == ("Boolean", "true")
    assert pike["ct"] == ("Real", "0.04")  # the configuration's coefficients
    assert read_ssv(str(bounded_ssp), SSV_RESOURCE).parameters


def test_fmpy_runs_the_servo_configuration_like_the_master(bounded_ssp):
    res = _fmpy(bounded_ssp)
    swim, _ = _master(configuration("bounded").system_arguments(), connect_initial_values=False)
    assert len(res) in (len(swim), len(swim) + 1)
    assert np.allclose(res["time"][:len(swim)], swim.t - H)  # fmpy's row time: the step's start
    _assert_equal(res, swim, SERVO_SIGNALS)
    assert swim.x[-1] > 0.2 and swim.signal("servo.thermal_load[4]")[-1] > 0  # it swam, the servos warmed


def test_libcosim_runs_the_servo_configuration_like_the_master(bounded_ssp):
    got, _ = _libcosim(bounded_ssp, SERVO_SIGNALS)
    swim, _ = _master(configuration("bounded").system_arguments(), connect_initial_values=True)
    _assert_equal(got, swim, SERVO_SIGNALS)


def test_the_scenarios_parameters_arrive_in_both_importers(servo_scenario):
    """A weaker tail servo (servo table) and denser water ([parameters.pike]) reach the
    FMUs through the SSVs: both importers equal the master on the scenario's system, which
    differs from the configuration's."""
    sc, path = servo_scenario
    lc, _ = _libcosim(path, SERVO_SIGNALS)
    ours, _ = _master(sc.system_arguments(), connect_initial_values=True)
    _assert_equal(lc, ours, SERVO_SIGNALS)
    _assert_equal(_fmpy(path), _master(sc.system_arguments(), connect_initial_values=False)[0], SERVO_SIGNALS)
    default, _ = _master(configuration("bounded").system_arguments(), connect_initial_values=True)
    assert np.max(np.abs(ours.x - default.x)) > 1e-3
    assert not np.array_equal(ours.signal("servo.thermal_load[4]"), default.signal("servo.thermal_load[4]"))


def test_a_false_boolean_needs_fmpy_parameter_set(tmp_path):
    """The bounded configuration's unsteady fin switched off in the scenario: fmpy given
    its own read_ssv sets the Boolean from the string "false" with `value != 0.0`, i.e.
    true, and swims the unsteady fin; fmpy_parameter_set hands it a bool and fmpy equals
    the master.  libcosim reads the SSV's Boolean itself."""
    sc = parse_scenario({"name": "steady", "duration": T, "parameters": {"pike": {"fin_unsteady": False}}},
                        str(tmp_path / "steady.toml"), tmp_path)
    path = export_system_ssp(tmp_path / "steady.ssp", scenario_ssp_system(sc))
    swim, _ = _master(sc.system_arguments(), connect_initial_values=False)
    _assert_equal(_fmpy(path), swim, SERVO_SIGNALS)
    plain = simulate_ssp(str(path), stop_time=T, step_size=H, parameter_set=read_ssv(str(path), SSV_RESOURCE))
    assert not np.array_equal(plain["pike.x"][:len(swim)], swim.x)
    got, _ = _libcosim(path, SERVO_SIGNALS)
    _assert_equal(got, _master(sc.system_arguments(), connect_initial_values=True)[0], SERVO_SIGNALS)


def test_the_importers_jacobi_lags_the_scenarios_gauss_seidel_by_one_step_in_the_servo(servo_scenario):
    """The scenario's own run couples Gauss-Seidel (pike, servo, ncpg): the servo accounts
    for the step the pike has just taken.  Both importers step Jacobi, where it sees the
    pike's step before: its electrical power and winding load are the Gauss-Seidel run's
    one step later, bit for bit, and the pike (whose torque law does not change while the
    winding is far from derating) is the same."""
    sc, _ = servo_scenario
    jacobi, _ = _master(sc.system_arguments(), connect_initial_values=True)
    gauss_seidel, _ = _master(sc.system_arguments(), connect_initial_values=True, scheme="gauss-seidel")
    assert np.array_equal(jacobi.x, gauss_seidel.x) and np.array_equal(jacobi.u, gauss_seidel.u)
    for name in ("servo.electrical_power[4]", "servo.thermal_load[4]"):
        j, g = jacobi.signal(name), gauss_seidel.signal(name)
        assert not np.array_equal(j, g)
        assert np.array_equal(j[1:], g[:-1]), name


# --- a scenario's [system] with a user's FMU ------------------------------------------

@pytest.fixture(scope="module")
def typed_scenario(tmp_path_factory):
    """The servo system with the typed test FMU integrating the pike's speed (pike.u ->
    typed.r_in), its String parameter label set."""
    tmp = tmp_path_factory.mktemp("typed")
    typed = typed_fmu(tmp)
    data = {"name": "typed", "duration": T, "parameters": {"typed": {"label": "fish"}, "pike": {"rho": 1025.0}},
            "system": {"fmu": [{"name": "typed", "path": str(typed)}],
                       "connection": [{"from": "pike.u", "to": "typed.r_in"}]}}
    sc = parse_scenario(data, str(tmp / "typed.toml"), tmp)
    return sc, export_system_ssp(tmp / "typed.ssp", scenario_ssp_system(sc))


TYPED_SIGNALS = ("pike.x", "pike.u", "servo.thermal_load[4]", "typed.r_sum", "typed.r_echo", "typed.count")


def test_a_users_fmu_runs_in_fmpy_like_the_master(typed_scenario):
    """Real, Integer and Boolean outputs of the user's FMU bit for bit; its String
    parameter is left out of fmpy's parameter set (fmpy cannot set a String), which the
    FMU's String output would show but fmpy cannot read either."""
    sc, path = typed_scenario
    read_ssd(str(path), validate=True)
    res = _fmpy(path)
    swim, _ = _master(sc.system_arguments(), connect_initial_values=False)
    _assert_equal(res, swim, TYPED_SIGNALS + ("typed.odd", "typed.i_echo", "typed.b_echo"))
    assert res["typed.count"][len(swim) - 1] == len(swim)
    assert "typed.label" not in {p.name for p in fmpy_parameter_set(path).parameters}
    assert ("String", "fish") in {(p.type, p.value) for p in read_ssv(str(path), SSV_RESOURCE).parameters
                                  if p.name == "typed.label"}


def test_a_users_fmu_runs_in_libcosim_like_the_master(typed_scenario):
    """The fish and the servos bit for bit; the user's FMU's integral within 1e-15
    relative: libcosim hands an FMU its step as the difference of two time points
    converted from nanoseconds to seconds (its to_double_duration), a few ulp off 0.01,
    and the typed FMU integrates with that h itself (r_sum; its r_echo = 2 r_in + i_in,
    which does not use h, is bit for bit; the pike and the servo step by their own dt and
    do not see it).  Its String parameter arrives: the String output carries
    the label."""
    sc, path = typed_scenario
    got, strings = _libcosim(path, TYPED_SIGNALS)
    swim, ours = _master(sc.system_arguments(), connect_initial_values=True)
    _assert_equal(got, swim, ("pike.x", "pike.u", "servo.thermal_load[4]", "typed.count", "typed.r_echo"))
    assert np.allclose(got["typed.r_sum"], swim.signal("typed.r_sum"), rtol=1e-15, atol=1e-16)
    assert strings["typed.s_echo"] == ours["typed.s_echo"] == f"fish::{len(swim)}"


def test_two_instances_of_one_fmu_share_its_file_and_type_their_connectors(tmp_path):
    """Two instances of the typed FMU, connected Integer, Boolean and Enumeration: one
    resources/typed.fmu, one SSV each, the connectors typed as the FMU declares them (the
    Enumeration with its items under ssd:Enumerations).  Neither importer runs the
    Enumeration connection (fmpy starts it at 0, no item of the FMU's; libcosim refuses
    an Enumeration connector); without it fmpy and libcosim run the two like the master
    (libcosim's time series observe Reals and Integers: t2.r_echo = 2 r_in + i_in shows the
    Integer connection there)."""
    typed = typed_fmu(tmp_path)
    fmus = [{"name": "t1", "path": str(typed)}, {"name": "t2", "path": str(typed)}]
    conns = [{"from": "t1.count", "to": "t2.i_in"}, {"from": "t1.odd", "to": "t2.b_in"},
             {"from": "pike.u", "to": "t1.r_in"}]
    enum = {"from": "t1.e_echo", "to": "t2.e_in"}

    def export(name, connections):
        sc = parse_scenario({"name": name, "duration": T, "configuration": "paper",
                             "system": {"fmu": fmus, "connection": connections}}, str(tmp_path / f"{name}.toml"),
                            tmp_path)
        return sc, export_system_ssp(tmp_path / f"{name}.ssp", scenario_ssp_system(sc))

    _, path = export("enum", conns + [enum])
    read_ssd(str(path), validate=True)
    with zipfile.ZipFile(path) as z:
        assert [n for n in z.namelist() if n.endswith(".fmu")].count("resources/typed.fmu") == 1
        assert {"resources/t1.ssv", "resources/t2.ssv"} <= set(z.namelist())
        root = etree.fromstring(z.read("SystemStructure.ssd"))
    t2 = {c.get("name"): etree.QName(c[0]).localname
          for c in root.findall("ssd:System/ssd:Elements/ssd:Component[@name='t2']/ssd:Connectors/ssd:Connector",
                                XMLNS)}
    assert (t2["i_in"], t2["b_in"], t2["e_in"]) == ("Integer", "Boolean", "Enumeration")
    assert [i.get("name") for i in root.findall("ssd:Enumerations/ssc:Enumeration[@name='Mode']/ssc:Item",
                                                XMLNS)] == ["off", "slow", "fast"]
    sc, path = export("two", conns)
    res = _fmpy(path)
    swim, _ = _master(sc.system_arguments(), connect_initial_values=False)
    _assert_equal(res, swim, ("pike.x", "t1.count", "t2.i_echo", "t2.b_echo", "t1.r_sum"))
    assert res["t2.i_echo"][5] != res["t1.i_echo"][5]  # t2 sees t1's count
    got, _ = _libcosim(path, ("pike.x", "t1.count", "t2.i_echo", "t2.r_echo"))
    swim, _ = _master(sc.system_arguments(), connect_initial_values=True)
    _assert_equal(got, swim, ("pike.x", "t1.count", "t2.i_echo", "t2.r_echo"))


# --- what is not exported, bad input -------------------------------------------------

def test_disturbances_are_said_not_exported(tmp_path, capsys):
    scenario = tmp_path / "gust.toml"
    scenario.write_text('name = "gust"\nduration = 3.0\n[[disturbance]]\ntype = "current"\nvelocity = [-0.1, 0.0]\n'
                        'start = 1.0\nlabel = "head-on"\n[[cpg.schedule]]\ntime = 2.0\nfrequency = 0.8\n')
    assert cli(["export-ssp", str(tmp_path / "gust.ssp"), "--scenario", str(scenario)]) == 0
    err = capsys.readouterr().err
    assert "not exported: disturbance[0] (current 'head-on')" in err and "not exported: cpg.schedule" in err
    with zipfile.ZipFile(tmp_path / "gust.ssp") as z:
        readme = z.read(README).decode()
        root = etree.fromstring(z.read("SystemStructure.ssd"))
    assert "disturbance[0] (current 'head-on')" in readme and "cpg.schedule" in readme
    (ann,) = root.findall(f"ssd:Annotations/ssc:Annotation[@type='{ANNOTATION}']/rf:Export", XMLNS)
    assert [e.text.split(":")[0] for e in ann.findall("rf:NotExported", XMLNS)] == [
        "disturbance[0] (current 'head-on')", "cpg.schedule"]
    (master,) = ann.findall("rf:Master", XMLNS)
    assert (master.get("scheme"), master.get("order"), float(master.get("step"))) == \
        ("gauss-seidel", " ".join(SERVO_ORDER), H)


def test_bad_parameters_are_one_line_naming_them(tmp_path):
    with pytest.raises(InputError, match=r"parameters\.pike\.no_such = 1\.0: Pike\.fmu has no variable 'no_such'"):
        export_ssp(tmp_path / "x.ssp", pike_parameters={"no_such": 1.0})
    with pytest.raises(InputError, match=r"parameters\.pike\.rho = 'dense': expected a Real value"):
        export_ssp(tmp_path / "x.ssp", pike_parameters={"rho": "dense"})
    with pytest.raises(InputError, match=r"parameters\.pike\.x = 1\.0: 'x' of Pike\.fmu is an output"):
        export_ssp(tmp_path / "x.ssp", pike_parameters={"x": 1.0})
    (tmp_path / "notes.fmu").write_text("not an FMU")
    with pytest.raises(InputError, match=r"the FMU of instance 'pike': .*notes\.fmu: not a zip archive"):
        export_ssp(tmp_path / "x.ssp", pike_fmu=tmp_path / "notes.fmu")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.fmu"]


def test_an_fmi3_twin_is_refused_in_one_line_saying_why(fmi_builds, tmp_path):
    """The FMI 3.0 pike, connected by its arrays: SSP 1.0 connects no array, and no SSP
    importer tried connects an FMI 3.0 array (docs/interop.md): the export names the
    connection, the array and the FMI 2.0 build to take, and writes nothing."""
    with pytest.raises(InputError, match=r"connection ncpg\.theta\[1\] -> pike\.theta\[1\]: instance 'pike': "
                                         r"'theta\[1\]' is an element of the FMI 3\.0 array variable 'theta' of "
                                         r"Pike\.fmu: .*export the FMI 2\.0 build"):
        export_ssp(tmp_path / "x.ssp", pike_fmu=fmi_builds["Pike"][1])
    assert not (tmp_path / "x.ssp").exists()


def test_instance_names_fmpy_confuses_are_said(tmp_path, capsys):
    """fmpy matches parameters to components by prefix: instances t1 and t10 are said on
    stderr and in the README."""
    typed = typed_fmu(tmp_path)
    scenario = tmp_path / "prefix.toml"
    scenario.write_text(f'name = "prefix"\nduration = 1.0\nconfiguration = "paper"\n'
                        f'[[system.fmu]]\nname = "t1"\npath = "{typed}"\n'
                        f'[[system.fmu]]\nname = "t10"\npath = "{typed}"\n')
    assert cli(["export-ssp", str(tmp_path / "prefix.ssp"), "--scenario", str(scenario)]) == 0
    assert "instance 't1' begins instance 't10'" in capsys.readouterr().err
    with zipfile.ZipFile(tmp_path / "prefix.ssp") as z:
        assert "t1 / t10" in z.read(README).decode()


def test_configuration_with_a_scenario_is_one_line(tmp_path, capsys):
    scenario = tmp_path / "s.toml"
    scenario.write_text('name = "s"\nduration = 1.0\n')
    assert cli(["export-ssp", str(tmp_path / "x.ssp"), "--scenario", str(scenario), "--configuration", "paper"]) == 2
    (line,) = [ln for ln in capsys.readouterr().err.splitlines() if ln]
    assert line.startswith("robofish export-ssp: --configuration paper with --scenario") and "configuration key" in line
    assert not (tmp_path / "x.ssp").exists()


@pytest.mark.parametrize("scenario", sorted((ROOT / "scenarios").glob("*.toml")), ids=lambda p: p.stem)
def test_every_shipped_scenario_exports_a_valid_ssp(tmp_path, scenario):
    """Each scenario of scenarios/ exports, and its SSD and SSVs validate against the SSP
    1.0 schemas; each of its disturbances, schedule and agent controller is said not exported."""
    sc = load_scenario(scenario)
    system = scenario_ssp_system(sc)
    path = export_system_ssp(tmp_path / "s.ssp", system)
    ssd = read_ssd(str(path), validate=True)
    assert [c.name for c in ssd.system.elements] == sc.system.names
    assert len(ssd.system.connections) == len(sc.system.connections)
    said = len(sc.disturbance_specs) + bool(sc.schedule) + (sc.controller.type != "fixed")
    assert len(system.not_exported) == said
