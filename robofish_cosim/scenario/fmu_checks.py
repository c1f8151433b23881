"""Checking a scenario against what its FMUs declare (their model descriptions: parameter
ranges and constraints, the N-CPG's input ranges for the [cpg] values, the pike's current
inputs for the worst case of all currents together, the amplitude inputs for the actuator
faults' lowest efficiency products)."""
from __future__ import annotations

import difflib
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

import numpy as np
from lxml import etree

from ..cosim.fmu3_access import scalar_variables
from ..cosim.fmu_errors import FMUError
from ..cosim.model_description import read_fmu
from ..task.command import cpg_inputs
from .checks import Checker, range_text
from .disturbances import ActuatorFault, Current
if TYPE_CHECKING:
    from .scenario import Scenario
from .schema import CPG_DEG_FIELDS, CURRENT_INPUTS, CURRENT_KEY, FMU_MODELS, FMU_NAMES, REQUIRED_VARIABLES


def deg(x: float | None) -> float | None:
    return None if x is None else float(np.rad2deg(x))


def interval_text(lo: float | None, hi: float | None) -> str:
    return range_text(lo, hi, False).removeprefix(" in ").strip() or "(unbounded)"


def limits_of(v) -> tuple[float | None, float | None]:
    return (float(v.min) if v.min is not None else None), (float(v.max) if v.max is not None else None)


class FMUModel:
    """An FMU file's model description, for the checks (read once per file version)."""

    _cache: dict[tuple, "FMUModel"] = {}

    def __init__(self, path: Path, md):
        self.path = path
        self.version: tuple | None = None
        self.name = path.name
        self.md = md
        #: by scalar name (an FMI 3.0 array's elements "theta[1]" ... as FMI 2.0 names them)
        self.variables = scalar_variables(md)
        self.constraints = declared_constraints(path)
        #: array name -> its elements' count ("theta" -> 4 for theta[1] .. theta[4])
        self.array_sizes: dict[str, int] = {}
        for name in self.variables:
            if "[" in name:
                base = name.split("[", 1)[0]
                self.array_sizes[base] = self.array_sizes.get(base, 0) + 1

    def var(self, name: str):
        return self.variables[name]

    @classmethod
    def load(cls, ctx: Checker, key: str, path: Path, given: Any, model: str | None = None) -> "FMUModel":
        """The FMU file at `path` (`given` as it was written under `key`), checked: a loadable
        FMI 2.0 or 3.0 co-simulation FMU (cosim/model_description.py, read_fmu), of `model` (modelName or modelIdentifier)
        if one is named, with the variables the system relies on for the project's models."""
        try:
            st = path.stat()
            ck = (str(path), st.st_dev, st.st_ino, st.st_mtime_ns, st.st_size)  # (the file itself, this version)
            found = cls._cache.get(ck)
            if found is None:
                found = cls(path, read_fmu(path, fmi3=True))
                found.version = ck  # (the file's version it was read from: scenario/system_table.py)
                if len(cls._cache) >= 32:
                    cls._cache.clear()
                cls._cache[ck] = found
        except (FMUError, OSError) as e:
            ctx.fail(key, given, f"an FMI 2.0 or 3.0 co-simulation FMU ({e})")
        md = found.md
        mid = md.coSimulation.modelIdentifier
        if model is not None and model not in (md.modelName, mid):
            other = [w for w in FMU_NAMES if FMU_MODELS[w] != model and FMU_MODELS[w] in (md.modelName, mid)]
            ctx.fail(key, given, f"the {model} FMU (modelName '{model}'): {path} has modelName "
                     f"'{md.modelName}' (modelIdentifier '{mid}')"
                     + (f", the {other[0]} FMU: are fmus.pike and fmus.ncpg swapped?" if other else ""))
        role = next((w for w in FMU_NAMES if FMU_MODELS[w] == model), None)
        missing = [n for n in REQUIRED_VARIABLES.get(role, ()) if n not in found.variables]
        if missing:
            ctx.fail(key, given, f"the {model} FMU with the variables the system connects: {path} has no "
                     f"{', '.join(missing[:4])}{' ...' if len(missing) > 4 else ''}")
        return found

@dataclass(frozen=True)
class DeclaredConstraint:
    """A constraint between parameters an FMU declares (the project's FMUs: model.toml's
    [[constraint]], in modelDescription.xml's VendorAnnotations, tool "RoboFish"; FMI 3.0:
    Annotations, type "RoboFish"): the product of `left` at most the product of `right`,
    each factor a parameter's name (an array parameter: element by element) or a number."""
    expression: str
    description: str
    left: tuple[str | float, ...]
    right: tuple[str | float, ...]


#: A model description longer than this is not read for constraints (fmpy read it already)
_MAX_DESCRIPTION_BYTES = 64 << 20


def declared_constraints(path: Path) -> list[DeclaredConstraint]:
    """The constraints `path`'s modelDescription.xml declares; none where it declares none
    or they cannot be read (a malformed entry is not one of the project's)."""
    def factors(text: str | None) -> tuple[str | float, ...] | None:
        out: list[str | float] = []
        for f in (text or "").split():
            try:
                out.append(float(f))
            except ValueError:
                if not f.replace("_", "a").isalnum():
                    return None
                out.append(f)
        return tuple(out) or None
    try:
        with zipfile.ZipFile(path) as z:
            info = z.getinfo("modelDescription.xml")
            if info.file_size > _MAX_DESCRIPTION_BYTES:
                return []
            root = etree.fromstring(z.read(info), etree.XMLParser(resolve_entities=False, no_network=True))
    except (OSError, KeyError, zipfile.BadZipFile, etree.XMLSyntaxError, ValueError):
        return []
    found = []
    # FMI 2.0 keeps them in VendorAnnotations, the FMI 3.0 twins in Annotations
    for c in [*root.iterfind("VendorAnnotations/Tool[@name='RoboFish']/Constraint"),
              *root.iterfind("Annotations/Annotation[@type='RoboFish']/Constraint")]:
        left, right = factors(c.get("left")), factors(c.get("right"))
        if left and right and c.get("expression"):
            found.append(DeclaredConstraint(c.get("expression"), c.get("description") or "", left, right))
    return found


def check_constraints(ctx: Checker, which: str, params: Mapping[str, Any], model: FMUModel,
                      written: Mapping[str, Mapping[str, Any]]) -> None:
    """Every constraint `model` declares, at the parameters the FMU will be initialized
    with (`params`, else the start values), refused here with the key that set a value of
    it (`written`: prefix -> the table as written, e.g. "parameters.ncpg"), before the
    FMU's initialization would refuse it."""
    variables = model.variables
    for c in model.constraints:
        names = [f for f in c.left + c.right if isinstance(f, str)]
        size = max((model.array_sizes.get(n, 0) for n in names), default=0)
        for k in range(1, size + 1) if size else (None,):
            def name_of(n: str) -> str:
                return f"{n}[{k}]" if k is not None and n not in variables else n

            values: dict[str, float] = {}
            for n in names:
                v = variables.get(name_of(n))
                x = params.get(name_of(n), v.start if v is not None else None)
                try:
                    values[n] = float(x)
                except (TypeError, ValueError):
                    break
            else:
                product = lambda fs: math.prod(values[f] if isinstance(f, str) else f for f in fs)  # noqa: E731
                lhs, rhs = product(c.left), product(c.right)
                if lhs <= rhs:
                    continue
                where = ", ".join(f"{name_of(n)} = {values[n]:g}" for n in dict.fromkeys(names))
                expected = (f"{c.expression}{f' for index {k}' if k is not None else ''}, a constraint "
                            f"{model.name} declares ({where}: {lhs:g} > {rhs:g}): {c.description}")
                for prefix, tbl in written.items():
                    for n in dict.fromkeys(names):
                        for key in (name_of(n), n):
                            if key in tbl:
                                ctx.fail(f"{prefix}.{key}", tbl[key], expected)
                ctx.fail(f"parameters.{which}", "(start values)", expected)


def check_cpg(ctx: Checker, key: str, field: str, raw: Any, values, ncpg: FMUModel, default: bool = False) -> None:
    """The [cpg] `field` (degrees or Hz) against the N-CPG inputs it sets, converted as
    the system converts it (task.command.cpg_inputs)."""
    note = " (the default: the file does not set it)" if default else ""
    if field == "frequency":
        lo, hi = limits_of(ncpg.var("frequency"))
        lo_open = lo is None or lo <= 0.0  # a CPG needs a frequency > 0
        lo = 0.0 if lo_open else lo
        x = cpg_inputs(frequency=values)["frequency"]
        if x < lo or (lo_open and x == lo) or (hi is not None and x > hi):
            ctx.fail(key, raw, f"a number{range_text(lo, hi, lo_open)} (Hz; {ncpg.name}'s frequency input){note}")
        return
    var, n = CPG_DEG_FIELDS[field]
    fmu_values = cpg_inputs(**{field: values})
    for i in range(n):
        name = f"{var}[{i + 1}]"
        lo, hi = limits_of(ncpg.var(name))
        x = fmu_values[name]
        if (lo is not None and x < lo) or (hi is not None and x > hi):
            ctx.fail(f"{key}[{i}]", raw[i] if isinstance(raw, (list, tuple)) else raw,
                     f"a number{range_text(deg(lo), deg(hi), False)} (deg; {ncpg.name}'s {name} accepts "
                     f"{interval_text(lo, hi)} {ncpg.var(name).unit or ''}){note}")


def cpg_values(ctx: Checker, key: str, tbl: dict, ncpg: FMUModel) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for field in ("amplitudes_deg", "phase_lags_deg", "frequency", "offsets_deg"):
        if field not in tbl:
            continue
        if field == "frequency":
            out[field] = ctx.number(f"{key}.frequency", tbl["frequency"], what=" (Hz)")
        else:
            out[field] = ctx.vector(f"{key}.{field}", tbl[field], CPG_DEG_FIELDS[field][1], what=" (deg)")
        check_cpg(ctx, f"{key}.{field}", field, tbl[field], out[field], ncpg)
    return out


def fmu_parameters(ctx: Checker, tbl: Any, models: dict[str, "FMUModel"]) -> dict[str, dict[str, float]]:
    tbl = ctx.table("parameters", tbl, {n: "" for n in models})
    out: dict[str, dict[str, float]] = {n: {} for n in models}
    for which, params in tbl.items():
        params = ctx.table(f"parameters.{which}", params, None)
        if not params:
            continue
        for name, value in params.items():
            out[which][name] = check_parameter(ctx, f"parameters.{which}.{name}", name, value, models[which])
    return out


def check_parameter(ctx: Checker, key: str, name: str, value: Any, model: "FMUModel", per_joint: bool = False):
    """`value` for the parameter `name` of `model`, checked against its declared range;
    `per_joint`: an unindexed name stands for all its elements ("stall_torque": stall_torque[1..])."""
    variables = model.variables
    v = variables.get(name)
    if v is None and per_joint and "[" not in name:
        v = variables.get(f"{name}[1]")
    if v is None:
        params_ = [n for n in variables if variables[n].causality == "parameter"]
        close = sorted(n for n in params_ if n.split("[")[0] == name.split("[")[0]) or \
            difflib.get_close_matches(name, params_, n=3)
        ctx.fail(key, value, f"a parameter of {model.name}"
                 + (f" (did you mean {', '.join(close[:4])}?)" if close
                    else " (quote indexed names: \"link_mass[1]\")"))
    if v.causality != "parameter":
        ctx.fail(key, value, f"a parameter ('{name}' is a{'n' if v.causality[0] in 'aeio' else ''} "
                 f"{v.causality}; CPG inputs go in [cpg])")
    if v.type == "Boolean":
        return ctx.boolean(key, value)
    if v.type == "String":
        value = ctx.string(key, value)
        if "\0" in value:
            ctx.fail(key, value, "a string without NUL characters")
        return value
    if v.type == "Enumeration":
        items = tuple(int(it.value) for it in v.declaredType.items) if v.declaredType is not None else ()
        value = ctx.integer(key, value)
        if items and value not in items:
            ctx.fail(key, value, f"one of the items of {v.declaredType.name}: "
                     + ", ".join(f"{it.value} ({it.name})" for it in v.declaredType.items))
        return value
    lo = float(v.min) if v.min is not None else None
    hi = float(v.max) if v.max is not None else None
    unit = f" ({v.unit})" if v.unit else ""
    if v.type == "Integer":
        return ctx.integer(key, value, None if lo is None else int(lo), None if hi is None else int(hi))
    return ctx.number(key, value, lo, hi, what=unit)


def check_currents(ctx: Checker, sc: Scenario, pike: FMUModel) -> None:
    """The worst case of all currents together, every envelope at full strength at once,
    per world component, against the pike's current inputs.  A turbulence counts as its
    mean +- 10 sigma; only where that breaks the range is its seeded path over the run
    traced (Turbulence.extremes), and the run reuses the knots drawn."""
    currents = [(i, d) for i, d in enumerate(sc.disturbances.items) if isinstance(d, Current)]
    if not currents:
        return
    limits = [limits_of(pike.var(name)) for name in CURRENT_INPUTS]

    def first_out(trace: bool):
        lo, hi = np.zeros(2), np.zeros(2)
        parts: list[tuple[int, np.ndarray, np.ndarray, str]] = []
        for i, d in currents:
            blo, bhi, how = d.bounds(sc.duration, trace)
            lo, hi = lo + blo, hi + bhi
            parts.append((i, blo, bhi, how))
            for c, (vmin, vmax) in enumerate(limits):
                if (vmin is not None and lo[c] < vmin) or (vmax is not None and hi[c] > vmax):
                    return i, c, lo[c] if vmin is not None and lo[c] < vmin else hi[c], parts
        return None

    if first_out(trace=False) is None:
        return
    found = first_out(trace=True)
    if found is None:
        return
    i, c, total, parts = found
    comp = "xy"[c]
    vmin, vmax = limits[c]
    low = vmin is not None and total < vmin
    terms = ", ".join(f"disturbance[{j}] {(blo if low else bhi)[c]:+.6g}"
                      + (f" ({sc.disturbances.items[j].kind}: {how})" if how not in ("steady",) else "")
                      for j, blo, bhi, how in parts)
    spec = sc.disturbance_specs[i]
    name = CURRENT_KEY[spec["type"]]
    if name not in spec:
        name = "sigma"
    ctx.fail(f"disturbance[{i}].{name}", spec.get(name),
             f"currents that stay within {pike.name}'s {CURRENT_INPUTS[c]} range {interval_text(vmin, vmax)} (m/s) "
             f"together: their worst case, every envelope at full strength at once, is {total:.6g} m/s in {comp} "
             f"({terms})")


def check_faults(ctx: Checker, sc: Scenario, cpg: dict, ncpg: FMUModel) -> None:
    """Each joint's commanded amplitudes times the lowest product of its actuator faults'
    efficiencies (all at full strength at once), as the system computes the N-CPG's
    amplitude input, against that input's range."""
    faults: dict[int, list[tuple[int, ActuatorFault]]] = {}
    for i, d in enumerate(sc.disturbances.items):
        if isinstance(d, ActuatorFault):
            faults.setdefault(d.joint, []).append((i, d))
    for joint, lst in faults.items():
        name = f"amplitude[{joint}]"
        lo, hi = limits_of(ncpg.var(name))
        commanded = [(f"cpg.amplitudes_deg[{joint - 1}]" if "amplitudes_deg" in cpg
                      else f"cpg.amplitudes_deg[{joint - 1}] (default)", sc.cpg.amplitudes_deg[joint - 1])]
        commanded += [(f"cpg.schedule[{k}].amplitudes_deg[{joint - 1}]", ch.changes["amplitudes_deg"][joint - 1])
                      for k, ch in enumerate(sc.schedule) if "amplitudes_deg" in ch.changes]
        product = 1.0
        for n, (i, d) in enumerate(lst):
            product = product * d.lowest_factor()  # Disturbances.efficiency multiplies in this order
            for key, a in commanded:
                x = cpg_inputs(amplitudes_deg=[a], efficiency=[product])["amplitude[1]"]  # as the system does
                if (lo is not None and x < lo) or (hi is not None and x > hi):
                    others = ", ".join(f"disturbance[{j}]" for j, _ in lst[:n + 1])
                    ctx.fail(f"disturbance[{i}].efficiency", d.efficiency,
                             f"faults that keep joint {joint}'s amplitude within {ncpg.name}'s {name} range "
                             f"{interval_text(deg(lo), deg(hi))} (deg): with {others} at full strength at once "
                             f"(efficiency product {product:.6g}), {key} = {a:g} deg gives {a * product:.6g} deg")
