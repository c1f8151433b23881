"""The [system] table: which FMUs a scenario couples and how (cosim/system.py).

Without it the system is the paper's (`PIKE_NCPG`, with the [fmus] files).  With it:

    [system]
    base = "pike_ncpg"          # start from the paper's system (default), or "none"

    [[system.fmu]]              # more FMUs, or other files for the base's instances
    name = "lowpass"            # instance name (letters, digits, _)
    path = "lowpass.fmu"        # relative to the scenario file; optional for a project model
    model = "LowPass"           # optional: the modelName the file must have

    [[system.connection]]       # more connections; one that feeds an input the base
    from = "pike.u"             # feeds already replaces the base's (so an actuator can be
    to = "lowpass.u"            # put between the N-CPG and the pike); any FMI types the
                                # master connects (cosim/plan.py COMPATIBLE)

    [system.record]             # more outputs to record per instance (an instance of its own
    lowpass = ["y"]             # records every output unless named here)

    [system]
    order = ["ncpg", "servo", "pike"]   # the Gauss-Seidel stepping order (default: as listed)

A system must keep an instance "pike" of the Pike model and one "ncpg" of the NCPG model
(the CPG command, the currents and the summary's signals are theirs).
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from ..cosim.plan import COMPATIBLE
from ..cosim.servo_system import SERVO_SYSTEM
from ..cosim.system import PIKE_NCPG, FMUSpec, SystemDescription
from .checks import Checker
from .fmu_checks import FMUModel
from .schema import FMU_MODELS

SYSTEM_KEYS = {"base": "'pike_ncpg' | 'none'", "fmu": "array of tables", "connection": "array of tables",
               "record": "table", "order": "list of instance names"}
FMU_KEYS = {"name": "instance name", "path": "the .fmu file", "model": "its modelName"}
CONNECTION_KEYS = {"from": "instance.output", "to": "instance.input"}
BASES = {"pike_ncpg": PIKE_NCPG, "servo": SERVO_SYSTEM}
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*$")


#: parse_system's results by its exact input (`_frozen`), used while every FMU file is the
#: version its model description was read from (`_unchanged`): a sweep's points share one
_PARSED: dict[tuple, tuple[SystemDescription, dict[str, FMUModel]]] = {}


def _frozen(x: Any):
    """`x` (as TOML or JSON gives it) as a hashable key that tells every value and type
    apart (1, 1.0 and true differ); None where it holds anything else (not cached)."""
    if isinstance(x, dict):
        items = [(k, _frozen(v)) for k, v in x.items()]
        return None if any(not isinstance(k, str) or v is None for k, v in items) else ("d", tuple(items))
    if isinstance(x, (list, tuple)):
        items = [_frozen(v) for v in x]
        return None if any(v is None for v in items) else ("l", tuple(items))
    if type(x) in (str, int, float, bool):
        return (type(x).__name__, x if type(x) is not float else x.hex() if x == x else "nan")
    if isinstance(x, Path) and type(x).__module__ == "pathlib":
        return ("path", str(x))
    return ("none",) if x is None else None


def _unchanged(system: SystemDescription, models: dict[str, FMUModel]) -> bool:
    """Whether each instance's file is still the one its model description was read from
    (the same path, and a file of the same device, inode, mtime and size)."""
    import os
    try:
        for spec in system.fmus:
            f = spec.file()
            st = os.stat(f)
            if (str(f), st.st_dev, st.st_ino, st.st_mtime_ns, st.st_size) != models[spec.name].version:
                return False
    except (OSError, ValueError, KeyError):
        return False
    return True


def parse_system(ctx: Checker, tbl: Any, files: dict[str, Path | None], written: dict[str, Any],
                 base_dir: Path | None, servo: bool = False) -> tuple[SystemDescription, dict[str, FMUModel]]:
    """The scenario's system and the model description of each instance; `files`: the
    [fmus] table's files for pike and ncpg (None: the built ones), `written`: that table
    as the file has it; `servo`: the scenario names a servo (the base is `SERVO_SYSTEM`).
    Checked once per input and FMU file version (`_PARSED`): the same input again, with
    every file it read unchanged, gets the same result without the checks."""
    key = _frozen((tbl, files, written, base_dir, servo))
    hit = _PARSED.get(key) if key is not None else None
    if hit is not None and _unchanged(*hit):
        return hit[0], dict(hit[1])
    system, models = _parse_system(ctx, tbl, files, written, base_dir, servo)
    if key is not None:
        if len(_PARSED) >= 32:
            _PARSED.clear()
        _PARSED[key] = (system, dict(models))
    return system, models


def _parse_system(ctx: Checker, tbl: Any, files: dict[str, Path | None], written: dict[str, Any],
                  base_dir: Path | None, servo: bool = False) -> tuple[SystemDescription, dict[str, FMUModel]]:
    tbl = ctx.table("system", tbl, SYSTEM_KEYS)
    if servo:
        if "base" in tbl:
            ctx.fail("system.base", tbl["base"], "no base with a top-level servo (its system is the servo system)")
        base_name = "servo"
    else:
        base_name = ctx.string("system.base", tbl.get("base", "pike_ncpg"), ("pike_ncpg", "none"))
    base = BASES.get(base_name)
    specs: dict[str, FMUSpec] = {f.name: f for f in base.fmus} if base else {}
    given: dict[str, tuple[str, Any]] = {}  # instance -> (key, value as written) of its file
    for i, entry in enumerate(_array(ctx, "system.fmu", tbl.get("fmu", []))):
        key = f"system.fmu[{i}]"
        ctx.table(key, entry, FMU_KEYS)
        if "name" not in entry:
            ctx.fail(f"{key}.name", "(missing)", "an instance name")
        name = ctx.string(f"{key}.name", entry["name"])
        if name in given:
            ctx.fail(f"{key}.name", name, "an instance name not used before in [[system.fmu]]")
        if not _NAME.match(name):
            ctx.fail(f"{key}.name", name, "an instance name of letters, digits and _ (not starting with a digit)")
        old = specs.get(name)
        model = ctx.string(f"{key}.model", entry["model"]) if "model" in entry else (old.model if old else None)
        path = None
        if "path" in entry:
            path = Path(ctx.string(f"{key}.path", entry["path"]))
            if not path.is_absolute() and base_dir is not None:
                path = base_dir / path
            if name in files and files[name] is not None:
                ctx.fail(f"{key}.path", entry["path"], f"no second file for '{name}' (fmus.{name} names one)")
        elif model is None or (old is None and model not in FMU_MODELS.values()):
            ctx.fail(f"{key}.path", "(missing)", f"the .fmu file of '{name}' (only the project's own models "
                     f"{', '.join(FMU_MODELS.values())} are found without one)")
        specs[name] = FMUSpec(name, model, path if path is not None else (old.path if old else None))
        given[name] = (f"{key}.path", entry["path"]) if "path" in entry else (f"{key}.model", model)
    for role, model in FMU_MODELS.items():
        if role not in specs or specs[role].model != model:
            ctx.fail("system.fmu", "(missing)" if role not in specs else specs[role].model,
                     f"an instance '{role}' of the {model} model (the CPG command, the currents and the summary are its)")
        if files.get(role) is not None:
            specs[role] = FMUSpec(role, model, files[role])
            given[role] = (f"fmus.{role}", written.get(role, str(files[role])))
    models = {}
    for name, spec in specs.items():
        key, value = given.get(name, (f"fmus.{name}", None))
        file = spec.file()
        models[name] = FMUModel.load(ctx, key, file, value if value is not None else f"(default: {file})", spec.model)

    connections = dict((t, s) for s, t in (base.connections if base else ()))
    driven = set(PIKE_NCPG.inputs)  # the CPG command and the currents: the system sets them
    fed_here: dict[str, str] = {}
    for i, entry in enumerate(_array(ctx, "system.connection", tbl.get("connection", []))):
        key = f"system.connection[{i}]"
        ctx.table(key, entry, CONNECTION_KEYS)
        ends = {}
        for end, causality in (("from", "output"), ("to", "input")):
            if end not in entry:
                ctx.fail(f"{key}.{end}", "(missing)", f"'instance.variable', an {causality}")
            ends[end] = _variable(ctx, f"{key}.{end}", entry[end], causality, models)
        src, tgt = (_declared(models, ends[e]) for e in ("from", "to"))
        if (src.type, tgt.type) not in COMPATIBLE or (src.type == tgt.type == "Enumeration"
                                                      and _items(src) != _items(tgt)):
            fits = sorted(t for s, t in COMPATIBLE if s == src.type)
            ctx.fail(f"{key}.to", entry["to"], f"an input that {entry['from']} ({src.type}) can feed: of type "
                     f"{' or '.join(fits)}" + (" with the same items" if src.type == "Enumeration" else ""))
        if ends["to"] in driven:
            ctx.fail(f"{key}.to", entry["to"], "an input no controller or disturbance sets (the CPG command and "
                     "the currents are set by the scenario's [cpg], controller and disturbances)")
        if ends["to"] in fed_here:
            ctx.fail(f"{key}.to", entry["to"], f"an input fed once ({fed_here[ends['to']]} feeds it already)")
        fed_here[ends["to"]] = f"system.connection[{i}]"
        connections[ends["to"]] = ends["from"]  # feeding an input the base feeds re-routes it
    record = {n: tuple(v) for n, v in (base.record.items() if base else ())}
    rec = ctx.table("system.record", tbl.get("record", {}), {n: "" for n in specs})
    for name, outputs in rec.items():
        if not isinstance(outputs, list) or not outputs:
            ctx.fail(f"system.record.{name}", outputs, "a list of output names")
        extra = [_variable(ctx, f"system.record.{name}", f"{name}.{o}" if isinstance(o, str) else o,
                           "output", models).split(".", 1)[1] for o in outputs]
        # what the summary, plots and controllers read stays recorded
        kept = record.get(name) or PIKE_NCPG.record.get(name, ())
        record[name] = tuple(kept) + tuple(o for o in extra if o not in kept)
    order = list(specs)
    if "order" in tbl:
        order = tbl["order"]
        if not isinstance(order, list) or sorted(map(str, order)) != sorted(specs):
            ctx.fail("system.order", order, f"every instance once, in stepping order ({', '.join(specs)})")
    inputs = tuple(ref for ref in (base.inputs if base else PIKE_NCPG.inputs) if ref not in connections)
    system = SystemDescription(tuple(specs[n] for n in order), tuple((s, t) for t, s in connections.items()),
                               inputs, record)
    return system, models


def _array(ctx: Checker, key: str, value: Any) -> list:
    if not isinstance(value, list):
        ctx.fail(key, value, f"an array of tables ([[{key}]])")
    return value


def _declared(models: dict[str, FMUModel], ref: str):
    inst, var = ref.split(".", 1)
    return models[inst].variables[var]


def _items(v) -> tuple:
    t = getattr(v, "declaredType", None)
    return tuple(int(it.value) for it in t.items) if t is not None and getattr(t, "items", None) else ()


def _variable(ctx: Checker, key: str, ref: Any, causality: str, models: dict[str, FMUModel]) -> str:
    """'instance.variable' naming a `causality` (of any FMI type) of that instance's FMU."""
    if not isinstance(ref, str) or "." not in ref:
        ctx.fail(key, ref, f"'instance.variable', an {causality}")
    inst, var = ref.split(".", 1)
    if inst not in models:
        ctx.fail(key, ref, f"an instance of the system ({', '.join(models)})")
    v = models[inst].variables.get(var)
    if v is None or v.causality != causality:
        have = [n for n, x in models[inst].variables.items() if x.causality == causality]
        ctx.fail(key, ref, f"an {causality} of {models[inst].name} ({', '.join(have[:6])}"
                 f"{' ...' if len(have) > 6 else ''})")
    return ref
