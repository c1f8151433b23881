"""The model description: ``model.toml`` read, checked and expanded into scalar variables.

A model folder's ``model.toml`` has a ``[model]`` table (name, description, version,
can_interpolate_inputs), one ``[[variable]]`` table per variable (an array variable,
``size = n``, becomes n scalars ``name[1]`` .. ``name[n]``) and one ``[[constraint]]``
table per constraint between parameters that their ranges alone do not express
(``expression = "offset_bandwidth * dt <= 0.5"``: a product of parameters and numbers at
most another; an array parameter stands for each of its elements, index by index; and a
``description`` saying why).  Every problem is reported as a `BuildError` naming the file,
the key, the value and what was expected.
"""
from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from .errors import BuildError
from .sources import source_guid

# Units used by the models, as SI base-unit exponents.  "1" is dimensionless.
UNITS: dict[str, dict[str, int]] = {
    "1": {},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "s": {"s": 1},
    "Hz": {"s": -1},
    "1/s": {"s": -1},
    "1/s2": {"s": -2},
    "m": {"m": 1},
    "m2": {"m": 2},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "kg": {"kg": 1},
    "kg/m": {"kg": 1, "m": -1},
    "kg/m3": {"kg": 1, "m": -3},
    "kg.m2": {"kg": 1, "m": 2},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m.s": {"kg": 1, "m": 2, "s": -1},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "N.s/m": {"kg": 1, "s": -1},
    "W": {"kg": 1, "m": 2, "s": -3},
    "J": {"kg": 1, "m": 2, "s": -2},
}
DISPLAY_UNITS = {"rad": ("deg", 180.0 / math.pi), "rad/s": ("deg/s", 180.0 / math.pi),
                 "rad/s2": ("deg/s2", 180.0 / math.pi)}

CAUSALITIES = ("parameter", "calculatedParameter", "input", "output", "local", "independent")
VARIABILITIES = ("constant", "fixed", "tunable", "discrete", "continuous")
TYPES = ("Real", "Integer", "Boolean")
VARIABLE_KEYS = {"name", "size", "type", "causality", "variability", "initial", "start",
                 "unit", "min", "max", "description"}


@dataclass
class Scalar:
    name: str          # structured name, e.g. amplitude[1]
    c_name: str        # C identifier suffix, e.g. amplitude_1
    type: str
    causality: str
    variability: str
    initial: str | None
    start: float | int | bool | None
    unit: str | None
    min: float | None
    max: float | None
    description: str
    vr: int = -1
    # the model.toml variable this scalar is an element of (FMI 3.0 makes it one array
    # variable): its name, its size (None: a scalar) and its description before "{i}" is filled in
    base: str = ""
    size: int | None = None
    base_description: str = ""


@dataclass
class Constraint:
    """``left`` product <= ``right`` product; each factor a parameter's name (an array
    parameter: element by element) or a number."""
    expression: str
    description: str
    left: list[str | float]
    right: list[str | float]

    def names(self) -> list[str]:
        return [f for f in self.left + self.right if isinstance(f, str)]


@dataclass
class Model:
    folder: Path
    name: str
    description: str
    version: str
    can_interpolate_inputs: bool
    scalars: list[Scalar] = field(default_factory=list)
    guid: str = ""
    constraints: list[Constraint] = field(default_factory=list)

    def of_type(self, t: str) -> list[Scalar]:
        return [s for s in self.scalars if s.type == t]

    def by_vr(self) -> list[Scalar]:
        return sorted(self.scalars, key=lambda s: s.vr)


def _fail(path: Path, key: str, value, expected: str):
    raise BuildError(f"{path}: {key} = {value!r}: expected {expected}")


def _default_initial(causality: str, variability: str) -> str | None:
    if causality in ("parameter",) or variability == "constant":
        return "exact"
    if causality == "calculatedParameter":
        return "calculated"
    if causality in ("output", "local"):
        return "calculated"
    return None  # input, independent: no initial attribute


def load_model(folder: Path) -> Model:
    """Read and check ``folder/model.toml``."""
    path = folder / "model.toml"
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise BuildError(f"{path}: not valid TOML: {e}") from None
    meta = data.get("model")
    if not isinstance(meta, dict) or "name" not in meta:
        _fail(path, "model.name", meta, "a [model] table with a name")
    name = meta["name"]
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
        _fail(path, "model.name", name, "a C identifier")
    model = Model(folder, name, meta.get("description", ""), str(meta.get("version", "1.0")),
                  bool(meta.get("can_interpolate_inputs", False)))
    seen: set[str] = set()
    for k, var in enumerate(data.get("variable", [])):
        _add_variable(model, path, k, var, seen)
    if not any(s.name == "dt" and s.type == "Real" and s.causality == "parameter" for s in model.scalars):
        _fail(path, "variable 'dt'", None, "a Real parameter dt (the internal step)")
    for k, c in enumerate(data.get("constraint", [])):
        model.constraints.append(_constraint(model, path, k, c))
    # Value references: Reals first, then Integers, then Booleans; unique over all types.
    vr = 0
    for t in TYPES:
        for s in model.of_type(t):
            s.vr = vr
            vr += 1
    model.guid = source_guid(folder)
    return model


_FACTOR = r"\s*([A-Za-z_][A-Za-z0-9_]*|[0-9.]+(?:[eE][-+]?[0-9]+)?)\s*"
_PRODUCT = rf"{_FACTOR}(?:\*{_FACTOR})*"


def _factors(text: str) -> list[str | float]:
    out: list[str | float] = []
    for f in text.split("*"):
        f = f.strip()
        out.append(f if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", f) else float(f))
    return out


def _constraint(model: Model, path: Path, k: int, c: dict) -> Constraint:
    """Check one ``[[constraint]]`` table: its expression's names are Real parameters of
    the model, array ones of one size."""
    where = f"constraint[{k}]"
    if not isinstance(c, dict) or set(c) != {"expression", "description"}:
        _fail(path, where, c, "a table with an expression and a description")
    expr, desc = c["expression"], c["description"]
    if not isinstance(expr, str) or "<=" not in expr or not all(
            re.fullmatch(_PRODUCT, side) for side in expr.split("<=", 1)):
        _fail(path, f"{where}.expression", expr, "'a * b <= c': products of parameters and numbers")
    if not isinstance(desc, str) or not desc:
        _fail(path, f"{where}.description", desc, "a description")
    left, right = (_factors(side) for side in expr.split("<=", 1))
    sizes = set()
    for name in [f for f in left + right if isinstance(f, str)]:
        scalars = [s for s in model.scalars if s.name == name or s.name.startswith(f"{name}[")]
        if not scalars or any(s.causality != "parameter" or s.type != "Real" for s in scalars):
            _fail(path, f"{where}.expression", expr, f"Real parameters of {model.name} ('{name}' is not one)")
        if len(scalars) > 1:
            sizes.add(len(scalars))
    if len(sizes) > 1:
        _fail(path, f"{where}.expression", expr, "array parameters of one size")
    return Constraint(" ".join(expr.split()), desc, left, right)


def _add_variable(model: Model, path: Path, k: int, var: dict, seen: set[str]) -> None:
    """Check one ``[[variable]]`` table and append its scalars to ``model``."""
    where = f"variable[{k}]"
    unknown = set(var) - VARIABLE_KEYS
    if unknown:
        _fail(path, f"{where}.{sorted(unknown)[0]}", var[sorted(unknown)[0]],
              f"one of the keys {sorted(VARIABLE_KEYS)}")
    vname = var.get("name")
    if not isinstance(vname, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", vname):
        _fail(path, f"{where}.name", vname, "an identifier")
    where = f"variable '{vname}'"
    if vname in seen:
        _fail(path, f"{where}.name", vname, "a name not used before")
    seen.add(vname)
    vtype = var.get("type", "Real")
    if vtype not in TYPES:
        _fail(path, f"{where}.type", vtype, f"one of {TYPES}")
    causality = var.get("causality", "local")
    if causality not in CAUSALITIES:
        _fail(path, f"{where}.causality", causality, f"one of {CAUSALITIES}")
    variability = var.get("variability", "continuous" if vtype == "Real" else "discrete")
    if variability not in VARIABILITIES:
        _fail(path, f"{where}.variability", variability, f"one of {VARIABILITIES}")
    unit = var.get("unit")
    if vtype == "Real" and unit is None:
        _fail(path, f"{where}.unit", None, "a unit (every Real variable has one)")
    if unit is not None and unit not in UNITS:
        _fail(path, f"{where}.unit", unit, f"one of {sorted(UNITS)} (add it to UNITS in fmu_build/schema.py)")
    if not var.get("description"):
        _fail(path, f"{where}.description", var.get("description"), "a description")
    size = var.get("size")
    if size is not None and not (isinstance(size, int) and size >= 1):
        _fail(path, f"{where}.size", size, "a whole number >= 1")
    n = size or 1
    start = var.get("start")
    starts = start if isinstance(start, list) else [start] * n
    if len(starts) != n:
        _fail(path, f"{where}.start", start, f"a list of {n} values or one value")
    initial = var.get("initial", _default_initial(causality, variability))
    if causality in ("parameter", "input") and start is None:
        _fail(path, f"{where}.start", None, "a start value (parameters and inputs need one)")
    for i in range(n):
        sname = f"{vname}[{i + 1}]" if size else vname
        cname = f"{vname}_{i + 1}" if size else vname
        desc = var["description"].replace("{i+1}", str(i + 2)).replace("{i}", str(i + 1))
        s = starts[i]
        if s is not None:
            ok = {"Real": (int, float), "Integer": (int,), "Boolean": (bool,)}[vtype]
            if not isinstance(s, ok) or (vtype != "Boolean" and isinstance(s, bool)):
                _fail(path, f"{where}.start", s, f"a {vtype} value")
        lo, hi = var.get("min"), var.get("max")
        if s is not None and vtype == "Real" and ((lo is not None and s < lo) or (hi is not None and s > hi)):
            _fail(path, f"{where}.start", s, f"a value inside [{lo}, {hi}]")
        model.scalars.append(Scalar(sname, cname, vtype, causality, variability, initial, s,
                                    unit, lo, hi, desc, base=vname, size=size, base_description=var["description"]))


@dataclass
class Fmi3Variable:
    """One FMI 3.0 variable: a model.toml variable, an array of its scalars where it has a
    ``size`` (the per-joint variables), else the one scalar.  ``vr``: its FMI 3.0 value
    reference (0 is the independent variable ``time``)."""
    vr: int
    name: str
    scalars: list[Scalar]

    @property
    def first(self) -> Scalar:
        return self.scalars[0]

    @property
    def is_array(self) -> bool:
        return self.first.size is not None


#: FMI 3.0 value reference of the independent variable ``time``.
FMI3_TIME_VR = 0
#: model.toml's types as FMI 3.0's.
FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}


def fmi3_variables(model: Model) -> list[Fmi3Variable]:
    """The model's FMI 3.0 variables (``time`` apart), in FMI 2.0 value-reference order of
    their first elements, numbered from 1.  Each array's scalars are consecutive FMI 2.0
    value references, which the FMI 3.0 wrapper relies on (checked here)."""
    groups: dict[str, list[Scalar]] = {}
    for s in model.by_vr():
        groups.setdefault(s.base or s.name, []).append(s)
    out = []
    for k, (name, scalars) in enumerate(groups.items()):
        if [s.vr for s in scalars] != list(range(scalars[0].vr, scalars[0].vr + len(scalars))):
            raise BuildError(f"{model.folder / 'model.toml'}: variable '{name}': its elements do not have consecutive "
                             "value references")
        out.append(Fmi3Variable(k + 1, name, scalars))
    return out
