"""What an SSP export holds, as data: the components of a system (cosim/system.py's
`SystemDescription`) with the connectors and the start values the SSP declares for each,
typed as its FMU's model description declares them.

    system = ssp_system(PIKE_NCPG, parameters={"pike": {"rho": 1000.0}}, step=0.01, duration=10.0)
    system.components["pike"].connectors     # (name, kind, SSP type) in the SSD
    system.components["pike"].values         # name -> (SSP type, value) in its SSV

Connectors: both ends of every connection and the outputs the description records (every
output of an instance it does not name), never an unconnected input: fmpy's simulate_ssp
writes every component connector of kind "input" before every step, 0.0 where nothing is
connected, which would overwrite a start value.  An output that is only recorded is
declared where every importer here reads its type (Real, Integer, Boolean); a String one
(fmpy cannot read a String) or an Enumeration one (libcosim refuses an Enumeration
connector) is declared only where it is connected: `undeclared` lists them.

FMI versions: a component is its FMU file and its variables with SSP types; the FMI type
names of both standards map onto SSP 1.0's (`SSP_TYPES`: Float64 a Real, Int32 an Integer),
so an FMI 3.0 FMU is another component, and the archive stays SSP 1.0.  An FMI 3.0 array
variable is not: SSP 1.0's connectors and SSV parameters are scalar and name a variable of
the FMU, which has none per element ("theta[1]" is the master's name of an element, not a
variable of the FMU), and SSP 2.0's array connectors no importer tried reads (OMSimulator
3.0 gets and sets an FMI 3.0 variable as one value).  A connection to or a start value of
an array or an element is refused in one line (`array_refusal`); a recorded array output
is `undeclared`.  So an FMI 3.0 FMU exports where the system touches only its scalars (a
user's FMU fed pike.u); the FMI 3.0 twins, connected by their arrays, do not
(docs/interop.md).
"""
from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from ..cosim.fmu_errors import FMUError
from ..cosim.model_description import read_fmu
from ..cosim.system import SystemDescription
from ..errors import InputError

#: FMI type (2.0 and 3.0 names) -> the SSP 1.0 type of its connector and SSV value (SSP's
#: Integer is 32-bit: FMI 3.0's Int64 and UInt64 have none; nor has a Clock).
SSP_TYPES = {"Real": "Real", "Float64": "Real", "Float32": "Real", "Binary": "Binary",
             "Integer": "Integer", "Int8": "Integer", "Int16": "Integer", "Int32": "Integer",
             "UInt8": "Integer", "UInt16": "Integer", "UInt32": "Integer",
             "Boolean": "Boolean", "String": "String", "Enumeration": "Enumeration"}
#: The connector types of SSP 1.0 (ssc:GTypeChoice).
CONNECTOR_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration", "Binary")
#: Types every importer tested reads as a connector of its own (module doc).
RECORDABLE = ("Real", "Integer", "Boolean")


@dataclass(frozen=True)
class Variable:
    name: str
    causality: str
    type: str
    """SSP type (SSP_TYPES' values)."""
    enumeration: str | None = None
    """The declared type's name of an Enumeration."""
    array: bool = False
    """An FMI 3.0 array variable (it has Dimension elements)."""


@dataclass
class Component:
    """One FMU instance of the SSD."""

    name: str
    fmu: Path
    """The FMU file on disk."""
    source: str
    """Its name in the archive, resources/<file>.fmu (one entry per distinct file)."""
    fmi_version: str
    variables: Mapping[str, Variable]
    connectors: list[tuple[str, str, Variable]] = field(default_factory=list)
    """(name, kind, variable) in the order the SSD lists them."""
    values: dict[str, tuple[str, Any]] = field(default_factory=dict)
    """Start values by variable name: (SSP type, value as Python bool, int, float or str)."""
    ssv: str = ""
    """Its parameter set in the archive, resources/<instance>.ssv."""


@dataclass
class SSPSystem:
    """What export_system_ssp writes: components in stepping order, connections
    ("instance.output", "instance.input"), system inputs (connector name, "instance.input";
    fmpy only), the step and the run's length, the enumerations the connectors name,
    what is not exported and the master's own coupling (for the archive's notes)."""

    name: str
    components: dict[str, Component]
    connections: tuple[tuple[str, str], ...]
    step: float
    duration: float
    system_inputs: tuple[tuple[str, str], ...] = ()
    enumerations: dict[str, tuple[tuple[str, int], ...]] = field(default_factory=dict)
    not_exported: list[str] = field(default_factory=list)
    undeclared: list[str] = field(default_factory=list)
    scheme: str = "gauss-seidel"
    order: tuple[str, ...] = ()
    ssv: str = "resources/RoboFish.ssv"
    """The whole system's values, names "<instance>.<variable>" (fmpy's parameter_set)."""


def ssp_system(description: SystemDescription, parameters: Mapping[str, Mapping[str, Any]] | None = None,
               step: float = 0.01, duration: float = 10.0, name: str = "RoboFish", scheme: str = "gauss-seidel",
               not_exported: Sequence[str] = (), system_inputs: Sequence[tuple[str, str]] = (),
               where: str = "") -> SSPSystem:
    """The SSP of `description` with start values `parameters` (per instance, by variable
    name); `where` prefixes every InputError (the scenario file, say)."""
    prefix = f"{where}: " if where else ""
    parameters = parameters or {}
    unknown = sorted(set(parameters) - set(description.names))
    if unknown:
        raise InputError(f"{prefix}parameters for {unknown}: no such instance in the system "
                         f"({', '.join(description.names)})")
    system = SSPSystem(name, {}, tuple(description.connections), float(step), float(duration), tuple(system_inputs),
                       not_exported=list(not_exported), scheme=scheme, order=tuple(description.names))
    taken: dict[str, str] = {system.ssv.lower(): system.ssv}
    by_digest: dict[str, str] = {}
    for spec in description.fmus:
        path = spec.file()
        md = _model_description(path, f"{prefix}the FMU of instance '{spec.name}'")
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        if digest not in by_digest:
            by_digest[digest] = _unique(f"resources/{path.stem}", ".fmu", taken)
        variables = {v.name: _variable(v) for v in md.modelVariables}
        system.components[spec.name] = Component(spec.name, path, by_digest[digest], md.fmiVersion, variables,
                                                 ssv=_unique(f"resources/{spec.name}", ".ssv", taken))
        for v in md.modelVariables:
            t = getattr(v, "declaredType", None)
            if v.type == "Enumeration" and t is not None:
                system.enumerations[t.name] = tuple((it.name, int(it.value)) for it in t.items)
    for comp in system.components.values():
        for key, value in parameters.get(comp.name, {}).items():
            comp.values[key] = _value(comp, key, value, f"{prefix}parameters.{comp.name}.{key}")
    _declare_connectors(system, description, prefix)
    return system


def _model_description(path: Path, what: str):
    try:
        md = read_fmu(path, test_members=False, fmi3=True)
    except (FMUError, FileNotFoundError) as e:
        raise InputError(f"{what}: {e}") from None
    if md.fmiVersion not in ("2.0", "3.0"):
        raise InputError(f"{what}: {path}: an FMI {md.fmiVersion} FMU: the SSP export takes FMI 2.0 and 3.0 FMUs")
    return md


def _variable(v) -> Variable:
    t = getattr(v, "declaredType", None)
    return Variable(v.name, v.causality, SSP_TYPES.get(v.type, v.type),
                    t.name if v.type == "Enumeration" and t is not None else None, bool(getattr(v, "dimensions", None)))


_ELEMENT = re.compile(r"(?P<array>.+)\[[0-9, ]+\]")


def array_refusal(comp: Component, name: str) -> str | None:
    """Why `name` of `comp` has no SSP 1.0 connector or SSV value, where it is an FMI 3.0
    array variable or one of its elements ("theta[1]"); None otherwise."""
    m = _ELEMENT.fullmatch(name)
    array = name if name in comp.variables else m.group("array") if m else None
    v = comp.variables.get(array) if array else None
    if v is None or not v.array:
        return None
    what = f"'{name}' is an element of" if array != name else f"'{name}' is"
    return (f"{what} the FMI 3.0 array variable '{array}' of {comp.fmu.name}: SSP 1.0 connectors and SSV values "
            "name scalar variables of the FMU (it has none per element), and no SSP importer tried connects an FMI "
            "3.0 array (OMSimulator 3.0 reads it as one value; docs/interop.md); of the twins, export the FMI 2.0 "
            "builds (fmus/*.fmu), whose elements are variables")


def _unique(stem: str, suffix: str, taken: dict[str, str]) -> str:
    """stem + suffix, or stem_2 + suffix ... where an archive entry of that name (compared
    case-insensitively: an archive unpacked on such a file system) is taken."""
    name, n = stem + suffix, 1
    while name.lower() in taken:
        n += 1
        name = f"{stem}_{n}{suffix}"
    taken[name.lower()] = name
    return name


def _value(comp: Component, key: str, value: Any, where: str) -> tuple[str, Any]:
    """A start value as the FMU declares the variable; InputError naming `where` if it has
    no such variable, or the value does not fit its type."""
    refusal = array_refusal(comp, key)
    if refusal:
        raise InputError(f"{where} = {value!r}: {refusal}")
    v = comp.variables.get(key)
    if v is None:
        raise InputError(f"{where} = {value!r}: {comp.fmu.name} has no variable '{key}'")
    if v.causality not in ("parameter", "input"):
        raise InputError(f"{where} = {value!r}: '{key}' of {comp.fmu.name} is an {v.causality}, "
                         "expected a parameter or an input (only those take start values)")
    kinds = {"Real": ((int, float), float), "Integer": ((int,), int), "Enumeration": ((int,), int),
             "Boolean": ((bool,), bool), "String": ((str,), str)}
    if v.type not in kinds:
        raise InputError(f"{where} = {value!r}: '{key}' is of type {v.type}, for which the export writes no "
                         "start value")
    accepted, cast = kinds[v.type]
    if isinstance(value, bool) and v.type != "Boolean" or not isinstance(value, accepted):
        raise InputError(f"{where} = {value!r}: expected a {v.type} value ('{key}' of {comp.fmu.name} is a {v.type})")
    # FMI 2.0 sets an Enumeration through fmi2SetInteger: the SSV holds its integer (module doc of ssp_xml)
    return ("Integer" if v.type == "Enumeration" else v.type), cast(value)


def _declare_connectors(system: SSPSystem, description: SystemDescription, prefix: str) -> None:
    wanted: dict[str, dict[str, str]] = {n: {} for n in system.components}  # instance -> variable -> kind
    for src, tgt in system.connections:
        for ref, kind in ((src, "output"), (tgt, "input")):
            inst, var = ref.split(".", 1)
            refusal = array_refusal(system.components[inst], var)
            if refusal:
                raise InputError(f"{prefix}connection {src} -> {tgt}: instance '{inst}': {refusal}")
            v = system.components[inst].variables.get(var)
            if v is None or v.causality != kind:
                raise InputError(f"{prefix}connection {src} -> {tgt}: {ref} is not an {kind} of "
                                 f"{system.components[inst].fmu.name}")
            if v.type not in CONNECTOR_TYPES:
                raise InputError(f"{prefix}connection {src} -> {tgt}: {ref} is of FMI type {v.type}, which no SSP 1.0 "
                                 f"connector holds (expected one of {', '.join(CONNECTOR_TYPES)})")
            wanted[inst][var] = kind
    for _, tgt in system.system_inputs:
        inst, var = tgt.split(".", 1)
        wanted[inst][var] = "input"
    for inst, comp in system.components.items():
        recorded = description.record.get(inst)
        names = list(recorded) if recorded is not None else [n for n, v in comp.variables.items()
                                                              if v.causality == "output"]
        for var in names:
            if array_refusal(comp, var):
                array = _ELEMENT.fullmatch(var).group("array") if var not in comp.variables else var
                if comp.variables[array].causality == "output" and f"{inst}.{array} (array)" not in system.undeclared:
                    system.undeclared.append(f"{inst}.{array} (array)")
                continue
            v = comp.variables.get(var)
            if v is None or v.causality != "output" or var in wanted[inst]:
                continue
            if v.type in RECORDABLE:
                wanted[inst][var] = "output"
            else:
                system.undeclared.append(f"{inst}.{var} ({v.type})")
        inputs = [n for n, k in wanted[inst].items() if k == "input"]
        outputs = [n for n, k in wanted[inst].items() if k == "output"]
        comp.connectors = [(n, k, comp.variables[n]) for group, k in ((inputs, "input"), (outputs, "output"))
                           for n in group]
    used = {v.enumeration for c in system.components.values() for _, _, v in c.connectors if v.enumeration}
    system.enumerations = {k: v for k, v in system.enumerations.items() if k in used}
