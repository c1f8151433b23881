"""`robofish export-ssp OUT.ssp [--scenario FILE | --configuration NAME]`: a system as an
SSP 1.0 archive.

Any system a scenario describes (cosim/system.py's `SystemDescription`: the paper's N-CPG
and pike, the servo configuration's N-CPG, Servo and torque-driven pike, a `[system]`
table's own FMUs) goes into the archive as

- SystemStructure.ssd: one component per instance in the master's stepping order, with
  its connectors (io/ssp_system.py says which), the connections, a DefaultExperiment
  (start 0, stop the scenario's duration) carrying the communication step as the OSP
  fixed-step algorithm, and an annotation with the master's own coupling and what is not
  exported (io/ssp_xml.py);
- resources/<file>.fmu: each distinct FMU file once;
- resources/<instance>.ssv bound to its component (what libcosim applies) and
  resources/RoboFish.ssv bound to the system (names "<instance>.<variable>", fmpy's
  parameter_set): every parameter and start value the scenario sets (the configuration's,
  the servo's, [parameters.*], the CPG start command), typed as the FMU declares it;
- resources/README.txt: the same in words, and how to run it in fmpy, libcosim and
  OMSimulator (FMI 3.0 components: OMSimulator only).

A scenario's disturbances (currents, faults), its CPG schedule and an agent controller are
time functions or programs of the scenario, not FMUs: the archive holds the system under
the start command without them, and says so (README.txt, the SSD's annotation, stderr).

    from fmpy.ssp.simulation import simulate_ssp
    from robofish_cosim.io.ssp import fmpy_parameter_set
    res = simulate_ssp("robofish.ssp", stop_time=10, step_size=0.01,
                       parameter_set=fmpy_parameter_set("robofish.ssp"))

    from libcosimpy.CosimExecution import CosimExecution
    ex = CosimExecution.from_ssp_file("robofish.ssp")   # fixed step from the SSD
    ex.simulate_until(10 * 10**9)

fmpy's simulate_ssp does not apply the SSD's parameter bindings itself (hence
`parameter_set`); it sets a value it is given as a string with `value != 0.0` for a
Boolean (so "false" would be set true) and cannot set a String, hence `fmpy_parameter_set`:
the system SSV with Python bools and ints, without Strings (fmpy cannot apply them; libcosim
does).  It steps every component and then copies all connections (a Jacobi scheme), starts
every connector at 0.0 (the first step sees zero on every connected input:
`Master.initialize(connect_initial_values=False)` does the same) and labels each result row
with the time at the *start* of the step whose end values it holds.  libcosim's fixed-step
algorithm is Jacobi too but hands connected inputs the outputs' values after
initialization (the master's default).  tests/test_ssp.py and tests/test_ssp_systems.py
check both against the master.

`export_ssp(..., current_input=True)` writes the fmpy-only variant of the paper system:
system input connectors current_x, current_y connected to the pike, for
`simulate_ssp(input={"current_x": lambda t: -0.1})`; libcosim cannot load that one.
"""
from __future__ import annotations

import sys
import zipfile
from pathlib import Path
from typing import Any, Mapping

from ..cosim.fish import DEFAULT_COMM_STEP
from ..cosim.system import CURRENT_INPUTS, PIKE_NCPG, SystemDescription
from ..errors import InputError
from ..outputs import atomic_path
from ..task.command import CPGCommand, cpg_inputs
from .ssp_system import SSPSystem, ssp_system
from .ssp_xml import ssd_bytes, ssv_bytes

#: The whole system's values, names "<component>.<variable>" (fmpy's parameter_set).
SSV_RESOURCE = "resources/RoboFish.ssv"
README = "resources/README.txt"
PAPER_DESCRIPTION = "N-CPG driving the robotic pike (robofish-cosim)"


def system_values(system: SSPSystem) -> dict[str, tuple[str, Any]]:
    """Every component's start values under "<instance>.<variable>"."""
    return {f"{c.name}.{k}": v for c in system.components.values() for k, v in c.values.items()}


def export_system_ssp(out: str | Path, system: SSPSystem, description: str = "", announce: bool = False) -> Path:
    """Write `system` as an SSP archive at `out` (atomically); `announce`: say on stderr
    what is not exported."""
    out = Path(out)
    if out.is_dir():
        raise InputError(f"{out}: expected the name of the .ssp file to write, but it is a folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    if announce:
        for what in system.not_exported:
            print(f"note: not exported: {what}", file=sys.stderr)
        for a, b in fmpy_prefix_clashes(system):
            print(f"note: instance '{a}' begins instance '{b}': fmpy's simulate_ssp cannot apply the parameters of "
                  "such a system (it matches them by prefix); libcosim can", file=sys.stderr)
    with atomic_path(out) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", ssd_bytes(system, description))
        z.writestr(system.ssv, ssv_bytes(system.name, system_values(system)))
        written: set[str] = set()
        for comp in system.components.values():
            z.writestr(comp.ssv, ssv_bytes(comp.name, comp.values))
            if comp.source not in written:
                z.write(comp.fmu, comp.source)
                written.add(comp.source)
        z.writestr(README, readme_text(system))
    return out


def readme_text(system: SSPSystem) -> str:
    lines = [f"{system.name}: an SSP 1.0 archive written by robofish-cosim (`robofish export-ssp`).", "",
             "Components (the master's stepping order), their FMU and parameter set:"]
    for c in system.components.values():
        lines.append(f"  {c.name}: {c.source} (FMI {c.fmi_version}), {c.ssv}, {len(c.values)} start values, "
                     f"{len(c.connectors)} connectors")
    lines += ["", f"Communication step {system.step!r} s (the SSD's DefaultExperiment, OSP FixedStepAlgorithm), "
                  f"stop time {system.duration!r} s.",
              f"robofish-cosim's master couples this system {system.scheme}"
              + (f" in the order {', '.join(system.order)}" if system.scheme == "gauss-seidel" else "")
              + "; fmpy's simulate_ssp, OSP libcosim's fixed-step algorithm and OMSimulator couple Jacobi",
              "(every component steps from the outputs of the previous communication point).", ""]
    if system.not_exported:
        lines += ["Not exported (time functions or programs of the scenario, not FMUs):"]
        lines += [f"  - {w}" for w in system.not_exported] + [""]
    if system.undeclared:
        lines += ["Recorded outputs not declared as connectors (fmpy cannot read a String, libcosim refuses an "
                  "Enumeration connector, SSP 1.0 has no array connector; read them by variable name):",
                  "  " + ", ".join(system.undeclared), ""]
    prefixed = fmpy_prefix_clashes(system)
    if prefixed:
        lines += ["fmpy's simulate_ssp gives a component every parameter whose name starts with the component's "
                  "name, so it fails on instance names where one begins another: "
                  + ", ".join(f"{a} / {b}" for a, b in prefixed) + ".", ""]
    lines += ["fmpy:", "  from fmpy.ssp.simulation import simulate_ssp",
              "  from robofish_cosim.io.ssp import fmpy_parameter_set",
              f"  simulate_ssp(PATH, stop_time={system.duration!r}, step_size={system.step!r}, "
              "parameter_set=fmpy_parameter_set(PATH))",
              f"  (fmpy's own read_ssv(PATH, '{system.ssv}') sets every Boolean true and fails on a String.)",
              "OSP libcosim:", "  from libcosimpy.CosimExecution import CosimExecution",
              "  CosimExecution.from_ssp_file(PATH).simulate_until(stop_time_in_ns)",
              "OMSimulator 3.0 (its Python API; the step is not read from the SSD):",
              "  from OMSimulator import SSP, CRef",
              f"  m = SSP(PATH).instantiate(); m.setFixedStepSize({system.step!r}); m.setStopTime(STOP)",
              "  m.initialize(); t = 0.0",
              f"  each step: t = t + {system.step!r}; m.stepUntil(t); m.getValue(CRef('{system.name}', 'pike', 'x'))",
              "  (its time is the float sum of its steps: simulate() to a stop time that sum falls short of ends in a",
              "  step of about 1e-13 s, which the pike refuses)", ""]
    if any(c.fmi_version.startswith("3") for c in system.components.values()):
        lines += ["FMI 3.0 components: fmpy's simulate_ssp instantiates FMI 1.0 and 2.0 FMUs only, and libcosim",
                  "crashes adding one; OMSimulator 3.0 runs this archive.", ""]
    return "\n".join(lines)


def fmpy_prefix_clashes(system: SSPSystem) -> list[tuple[str, str]]:
    """Pairs of instance names where the first begins the second ("t1", "t10"): fmpy's
    simulate_ssp hands "t10.x" to t1 as its variable "0.x" and fails."""
    names = list(system.components)
    return [(a, b) for a in names for b in names if a != b and b.startswith(a)]


def fmpy_parameter_set(path: str | Path):
    """The archive's system-level parameter set (fmpy's `read_ssv`) with values fmpy's
    simulate_ssp sets right: Booleans as bool, Integers as int, Reals as float; Strings left
    out (fmpy's set_value cannot set one)."""
    from fmpy.ssp.ssd import read_ssv
    pset = read_ssv(str(path), SSV_RESOURCE)
    cast = {"Real": float, "Integer": int, "Boolean": lambda s: s.strip() in ("true", "1")}
    kept = []
    for p in pset.parameters:
        if p.type in cast:
            p.value = cast[p.type](p.value)
            kept.append(p)
    pset.parameters = kept
    return pset


def _not_exported(sc) -> list[str]:
    out = []
    for i, spec in enumerate(sc.disturbance_specs):
        label = f" '{spec['label']}'" if "label" in spec else ""
        out.append(f"disturbance[{i}] ({spec.get('type')}{label}): a time function of the scenario, applied by its "
                   "master; the exported system runs without it")
    if sc.schedule:
        out.append(f"cpg.schedule: {len(sc.schedule)} change(s) of the CPG command after t = 0; the archive holds "
                   "the start command ([cpg])")
    if sc.controller.type != "fixed":
        out.append(f"controller ({sc.controller.type}): a program of the scenario; the archive holds the start "
                   "command ([cpg])")
    return out


def scenario_ssp_system(sc) -> SSPSystem:
    """The SSP of a loaded scenario's system: its FMUs, connections, stepping order, every
    instance's parameters, the CPG start command, the communication step and duration."""
    parameters = {n: dict(sc.parameters.get(n, {})) for n in sc.system.names}
    parameters["ncpg"].update(cpg_inputs(sc.cpg.amplitudes_deg, sc.cpg.phase_lags_deg, sc.cpg.frequency,
                                         sc.cpg.offsets_deg))
    return ssp_system(sc.system, parameters, sc.comm_step, sc.duration, scheme=sc.scheme,
                      not_exported=_not_exported(sc), where=sc.source)


def configuration_ssp_system(name: str, duration: float = 10.0, step: float = DEFAULT_COMM_STEP) -> SSPSystem:
    """The SSP of a named model configuration (cosim/configurations.py) under the paper's
    start command."""
    from ..cosim.configurations import configuration
    try:
        config = configuration(name)
    except KeyError as e:
        raise InputError(f"--configuration {name}: {e.args[0]}") from None
    args = config.system_arguments()
    description = args.get("description", PIKE_NCPG)
    parameters = {n: dict(args["parameters"].get(n, {})) for n in description.names}
    c = CPGCommand()
    parameters["ncpg"].update(cpg_inputs(c.amplitudes_deg, c.phase_lags_deg, c.frequency, c.offsets_deg))
    return ssp_system(description, parameters, step, duration, where=f"--configuration {name}")


def export_ssp(out: str | Path, pike_fmu: Path | None = None, ncpg_fmu: Path | None = None,
               pike_parameters: Mapping[str, float] | None = None, ncpg_parameters: Mapping[str, float] | None = None,
               cpg: CPGCommand | None = None, duration: float = 10.0, step: float = DEFAULT_COMM_STEP,
               current_input: bool = False, description: SystemDescription = PIKE_NCPG,
               parameters: Mapping[str, Mapping[str, Any]] | None = None) -> Path:
    """Write the SSP of `description` (default: the paper's N-CPG and pike); parameters
    and the CPG start command go into the SSVs.

    ``current_input=True`` writes the fmpy-only variant with system inputs current_x and
    current_y (see the module doc); the default loads in fmpy and in libcosim."""
    text = PAPER_DESCRIPTION if description is PIKE_NCPG else ""
    description = description.with_files({"pike": pike_fmu, "ncpg": ncpg_fmu})
    values = {n: dict((parameters or {}).get(n, {})) for n in description.names}
    values["pike"].update(pike_parameters or {})
    values["ncpg"].update(ncpg_parameters or {})
    cmd = cpg or CPGCommand()
    values["ncpg"].update(cpg_inputs(cmd.amplitudes_deg, cmd.phase_lags_deg, cmd.frequency, cmd.offsets_deg))
    inputs = tuple((c, f"pike.{c}") for c in CURRENT_INPUTS) if current_input else ()
    system = ssp_system(description, values, step, duration, system_inputs=inputs)
    return export_system_ssp(out, system, text)
