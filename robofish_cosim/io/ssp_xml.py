"""The SSP 1.0 XML of an `SSPSystem` (io/ssp_system.py): SystemStructure.ssd and the
parameter sets (.ssv), built with lxml.

What the importers need beyond the SSP 1.0 schema (which allows all of it and requires
none of it):

- OSP libcosim takes its co-simulation algorithm from an OSP annotation on
  `ssd:DefaultExperiment` (`osp:FixedStepAlgorithm baseStepSize`, the communication step):
  without it `from_ssp_file` has no algorithm unless it is given a step size.  SSP 1.0 has
  no element of its own for the step; fmpy's simulate_ssp takes it as an argument.
- libcosim reads parameter sets bound to components only, and requires `startElement`
  and `endElement` on every connection (a connection from a system connector stops it
  with `No such node (<xmlattr>.startElement)`).  Each component therefore has its own
  SSV (names relative to it, "amplitude[1]"); the system-level SSV (names
  "<instance>.<variable>") is the form fmpy's `simulate_ssp(parameter_set=...)` takes.
- libcosim reads Real, Integer, Boolean and String values and connectors, and stops at an
  Enumeration: an FMI 2.0 Enumeration's start value (set through fmi2SetInteger) is
  written as its Integer; an Enumeration connector as `ssc:Enumeration` with its items
  under `ssd:Enumerations`, as the standard has it (libcosim cannot load that system).

The SSD also says, in an annotation of its own (type `ANNOTATION`, namespace `RF_NS`),
how the project's master couples the system (scheme, stepping order, step) and what of
the scenario the archive does not hold.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

from lxml import etree

from .ssp_system import SSPSystem

SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"
OSP_ANNOTATION = "com.opensimulationplatform"
RF_NS = "urn:robofish-cosim:ssp-export"
ANNOTATION = "org.robofish-cosim.export"
FMU_TYPE = "application/x-fmu-sharedlibrary"  # the same MIME type for FMI 1.0, 2.0 and 3.0 FMUs
NSMAP = {"ssc": SSC, "ssd": SSD, "ssv": SSV}


def _q(ns: str, tag: str) -> str:
    return f"{{{ns}}}{tag}"


def _sub(parent, ns: str, tag: str, **attrib: str):
    return etree.SubElement(parent, _q(ns, tag), {k: v for k, v in attrib.items() if v is not None})


def xml_double(x: float) -> str:
    """An xs:double literal (repr's shortest round trip; INF, -INF, NaN as XML spells them)."""
    x = float(x)
    if math.isnan(x):
        return "NaN"
    if math.isinf(x):
        return "INF" if x > 0 else "-INF"
    return repr(x)


def _literal(ssp_type: str, value: Any) -> str:
    if ssp_type == "Real":
        return xml_double(value)
    if ssp_type == "Boolean":
        return "true" if value else "false"
    return str(value)


def ssv_bytes(name: str, values: Mapping[str, tuple[str, Any]]) -> bytes:
    """A parameter set: `values` maps a name to (SSP type, value)."""
    root = etree.Element(_q(SSV, "ParameterSet"), {"version": "1.0", "name": name}, nsmap=NSMAP)
    params = _sub(root, SSV, "Parameters")
    for key, (ssp_type, value) in values.items():
        p = _sub(params, SSV, "Parameter", name=key)
        _sub(p, SSV, ssp_type, value=_literal(ssp_type, value))
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def _connector(parent, name: str, kind: str, ssp_type: str, enumeration: str | None = None) -> None:
    c = _sub(parent, SSD, "Connector", name=name, kind=kind)
    _sub(c, SSC, ssp_type, name=enumeration if ssp_type == "Enumeration" else None)


def _binding(parent, source: str) -> None:
    _sub(_sub(parent, SSD, "ParameterBindings"), SSD, "ParameterBinding", source=source)


def ssd_bytes(system: SSPSystem, description: str = "") -> bytes:
    """SystemStructure.ssd of `system`."""
    nsmap = {**NSMAP, "osp": OSP, "rf": RF_NS}
    root = etree.Element(_q(SSD, "SystemStructureDescription"),
                         {"version": "1.0", "name": system.name, "generationTool": "robofish-cosim"}, nsmap=nsmap)
    sysel = _sub(root, SSD, "System", name=system.name, description=description or None)
    if system.system_inputs:
        conns = _sub(sysel, SSD, "Connectors")
        for name, target in system.system_inputs:
            inst, var = target.split(".", 1)
            _connector(conns, name, "input", system.components[inst].variables[var].type)
    _binding(sysel, system.ssv)
    elements = _sub(sysel, SSD, "Elements")
    for comp in system.components.values():
        c = _sub(elements, SSD, "Component", name=comp.name, type=FMU_TYPE, source=comp.source)
        if comp.connectors:
            conns = _sub(c, SSD, "Connectors")
            for name, kind, v in comp.connectors:
                _connector(conns, name, kind, v.type, v.enumeration)
        _binding(c, comp.ssv)
    connections = _sub(sysel, SSD, "Connections")
    for src, tgt in system.connections:
        (se, sc), (ee, ec) = src.split(".", 1), tgt.split(".", 1)
        _sub(connections, SSD, "Connection", startElement=se, startConnector=sc, endElement=ee, endConnector=ec)
    for name, target in system.system_inputs:  # from the system's own connector: no startElement
        ee, ec = target.split(".", 1)
        _sub(connections, SSD, "Connection", startConnector=name, endElement=ee, endConnector=ec)
    if system.enumerations:
        enums = _sub(root, SSD, "Enumerations")
        for name, items in system.enumerations.items():
            e = _sub(enums, SSC, "Enumeration", name=name)
            for item, value in items:
                _sub(e, SSC, "Item", name=item, value=str(value))
    exp = _sub(root, SSD, "DefaultExperiment", startTime="0.0", stopTime=xml_double(system.duration))
    ann = _sub(_sub(exp, SSD, "Annotations"), SSC, "Annotation", type=OSP_ANNOTATION)
    _sub(_sub(ann, OSP, "Algorithm"), OSP, "FixedStepAlgorithm", baseStepSize=xml_double(system.step))
    ours = _sub(_sub(root, SSD, "Annotations"), SSC, "Annotation", type=ANNOTATION)
    export = _sub(ours, RF_NS, "Export")
    _sub(export, RF_NS, "Master", scheme=system.scheme, order=" ".join(system.order), step=xml_double(system.step))
    for what in system.not_exported:
        _sub(export, RF_NS, "NotExported").text = what
    for what in system.undeclared:
        _sub(export, RF_NS, "NotAConnector").text = what
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)
