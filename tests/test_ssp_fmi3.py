"""export-ssp of systems with FMI 3.0 FMUs (issue 26, item 4): an FMI 3.0 FMU exports
where the system touches only its scalar variables (SSP 1.0 connectors and SSV values of
Float64, Int32, Boolean), and an FMI 3.0 array variable or element connected, given a
start value or recorded is refused in one line or left out of the connectors, as
robofish_cosim/io/ssp_system.py says why.  The runs in OMSimulator are
tests/test_ssp_omsimulator.py."""
from __future__ import annotations

import zipfile

import pytest
from fmpy.ssp.ssd import read_ssd, read_ssv
from lxml import etree

from robofish_cosim.cosim.system import FMUSpec, SystemDescription
from robofish_cosim.errors import InputError
from robofish_cosim.io.ssp import README, export_system_ssp, scenario_ssp_system
from robofish_cosim.io.ssp_system import ssp_system
from robofish_cosim.io.ssp_xml import RF_NS
from robofish_cosim.scenario import parse_scenario
from testfmus import typed3_fmu

T = 2.0
XMLNS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription", "rf": RF_NS}


@pytest.fixture(scope="module")
def typed3(tmp_path_factory):
    return typed3_fmu(tmp_path_factory.mktemp("typed3"))


def typed3_scenario(tmp_path, typed3):
    """The servo configuration (FMI 2.0) with the FMI 3.0 typed test FMU integrating the
    pike's speed: pike.u -> typed.r_in, its Float64 parameter discard_at set."""
    return parse_scenario({"name": "typed3", "duration": T,
                           "parameters": {"pike": {"rho": 1025.0}, "typed": {"discard_at": 100.0}},
                           "system": {"fmu": [{"name": "typed", "path": str(typed3)}],
                                      "connection": [{"from": "pike.u", "to": "typed.r_in"}]}},
                          str(tmp_path / "typed3.toml"), tmp_path)


def test_an_fmi3_users_fmu_exports_its_scalar_connectors(tmp_path, typed3):
    """The SSD and the SSVs validate against the SSP 1.0 schemas; the FMI 3.0 component's
    connectors are its scalar outputs and the connected input, typed SSP 1.0 (Float64 a
    Real, Int32 an Integer); its arrays a_out and pair are no connectors, said in the SSD's
    annotation and README.txt; its Float64 parameter is an ssv:Real."""
    system = scenario_ssp_system(typed3_scenario(tmp_path, typed3))
    path = export_system_ssp(tmp_path / "typed3.ssp", system)
    ssd = read_ssd(str(path), validate=True)
    with zipfile.ZipFile(path) as z:
        readme = z.read(README).decode()
        root = etree.fromstring(z.read("SystemStructure.ssd"))
    connectors = root.xpath("//ssd:Component[@name='typed']/ssd:Connectors/ssd:Connector", namespaces=XMLNS)
    assert {(c.get("name"), c.get("kind"), etree.QName(c[0]).localname) for c in connectors} == {
        ("r_in", "input", "Real"), ("r_sum", "output", "Real"), ("r_echo", "output", "Real"),
        ("count", "output", "Integer"), ("i_echo", "output", "Integer"),
        ("odd", "output", "Boolean"), ("b_echo", "output", "Boolean")}
    assert ("pike", "u", "typed", "r_in") in {(c.startElement, c.startConnector, c.endElement, c.endConnector)
                                              for c in ssd.system.connections}
    assert {(p.name, p.type, p.value) for p in read_ssv(str(path), "resources/typed.ssv").parameters} == {
        ("discard_at", "Real", "100.0")}
    assert "typed.a_out (array)" in system.undeclared and "typed.pair (array)" in system.undeclared
    assert "typed: resources/typed3.fmu (FMI 3.0)" in readme and "typed.a_out (array)" in readme
    assert "typed.pair (array)" in root.xpath("//rf:NotAConnector/text()", namespaces=XMLNS)


def test_an_fmi3_array_connection_is_refused_in_one_line(tmp_path, typed3):
    """A connection to an element of an FMI 3.0 array (the master's "a_in[2]") names the
    connection, the array and why; nothing is written."""
    sc = parse_scenario({"name": "arr", "duration": T, "configuration": "paper",
                         "system": {"fmu": [{"name": "typed", "path": str(typed3)}],
                                    "connection": [{"from": "pike.u", "to": "typed.a_in[2]"}]}},
                        str(tmp_path / "arr.toml"), tmp_path)
    with pytest.raises(InputError, match=r"connection pike\.u -> typed\.a_in\[2\]: instance 'typed': 'a_in\[2\]' is an "
                                         r"element of the FMI 3\.0 array variable 'a_in' of typed3\.fmu: SSP 1\.0 "
                                         r"connectors .* scalar") as e:
        scenario_ssp_system(sc)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("name", ["a_in[2]", "a_in"])
def test_an_fmi3_array_start_value_is_refused_in_one_line(typed3, name):
    description = SystemDescription(fmus=(FMUSpec("typed", path=typed3),))
    assert ssp_system(description, parameters={"typed": {"r_in": 0.5}}).components["typed"].values == {
        "r_in": ("Real", 0.5)}
    with pytest.raises(InputError, match=rf"typed\.{name.replace('[', '.').replace(']', '.')} = 1\.0: '.*' is (an "
                                         r"element of )?the FMI 3\.0 array variable 'a_in' of typed3\.fmu"):
        ssp_system(description, parameters={"typed": {name: 1.0}})
