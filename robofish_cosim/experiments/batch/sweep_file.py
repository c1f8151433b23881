"""Sweep files (TOML): a base scenario and axes over any of its keys, expanded into points.

    name = "frequency_amplitude"
    scenario = "../calm.toml"        # the base scenario, relative to this file (required)
    method = "grid"                  # grid (every combination) | list (the axes zipped) |
                                     # random (uniform draws) | lhs (Latin hypercube, scipy.stats.qmc)
    samples = 32                     # random and lhs: the number of points
    seed = 0                         # random and lhs: the draws' seed
    trace = false                    # keep each point's trace.mcap in points/<id>/

    [set]                            # fixed changes to the base scenario, any key (as axis keys)
    duration = 3.0

    [[axis]]
    key = "cpg.frequency"            # a scenario key: cpg.amplitudes_deg[3], parameters.pike.rho,
                                     # parameters.pike.link_mass[1], servo.stall_torque,
                                     # disturbance[0].velocity[0], disturbance[0].seed, duration, ...
    values = [0.6, 0.8, 1.0]         # the values (grid, list; random and lhs draw among them)
    # range = [0.5, 1.5]             # or bounds: grid and list take `steps` evenly spaced values,
    # steps = 5                      #   random and lhs draw within them
    # integer = true                 # whole numbers (seeds)
    # name = "frequency"             # the table's column (default: the key)
    # unit = "Hz"                    # the column's unit (default: known for the scenario's keys)

Every point's scenario is validated (scenario/loader.py) when the file is loaded, before
any point runs: a bad sweep file or a point whose scenario would be refused gets a
`ScenarioError` naming the sweep file, the key, the value and what was expected.
"""
from __future__ import annotations

import copy
import hashlib
import itertools
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ...cosim.fmu_errors import FMUError
from ...cosim.model_description import read_fmu
from ...scenario import Scenario, ScenarioError, parse_scenario
from ...scenario.checks import Checker
from ...scenario.loader import load_scenario, read_toml
from ...task.paper import PAPER_AMPLITUDES_DEG, PAPER_PHASE_LAGS_DEG

METHODS = ("grid", "list", "random", "lhs")
SWEEP_KEYS = {"name": "str", "description": "str", "scenario": "path of the base scenario", "method": "|".join(METHODS),
              "samples": "int", "seed": "int", "trace": "bool", "set": "table", "axis": "array of tables"}
AXIS_KEYS = {"key": "scenario key", "values": "list", "range": "[lo, hi]", "steps": "int", "integer": "bool",
             "name": "str", "unit": "str"}
MAX_POINTS = 10 ** 6

#: list-valued scenario keys an index may address when the base scenario leaves them out
LIST_DEFAULTS = {("cpg", "amplitudes_deg"): list(PAPER_AMPLITUDES_DEG), ("cpg", "phase_lags_deg"): list(PAPER_PHASE_LAGS_DEG),
                 ("cpg", "offsets_deg"): [0.0] * 4}
#: units of scenario keys by their last name (docs/scenarios.md); FMU parameters take theirs from the FMU
KEY_UNITS = {"duration": "s", "comm_step": "s", "frequency": "Hz", "amplitudes_deg": "deg", "phase_lags_deg": "deg",
             "offsets_deg": "deg", "phase_deg": "deg", "velocity": "m/s", "speed": "m/s", "amplitude": "m/s",
             "sigma": "m/s", "mean": "m/s", "correlation_time": "s", "resolution": "s", "start": "s", "ramp": "s",
             "end": "s", "time": "s", "efficiency": "1", "stall_torque_factor": "1", "speed_factor": "1",
             "settle_periods": "1", "seed": "1", "joint": "1"}

_SEGMENT = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")


@dataclass
class Axis:
    key: str
    name: str
    unit: str
    values: list[Any] | None = None
    bounds: tuple[float, float] | None = None
    steps: int | None = None
    integer: bool = False

    def grid_values(self) -> list[Any]:
        if self.values is not None:
            return list(self.values)
        lo, hi = self.bounds
        xs = np.linspace(lo, hi, self.steps)
        return [int(round(x)) for x in xs] if self.integer else [float(x) for x in xs]

    def at(self, u: float) -> Any:
        """The value at u in [0, 1): among `values` or within `bounds`."""
        if self.values is not None:
            return self.values[min(int(u * len(self.values)), len(self.values) - 1)]
        lo, hi = self.bounds
        if self.integer:
            return int(min(np.floor(lo + u * (hi - lo + 1)), hi))
        return float(lo + u * (hi - lo))


@dataclass
class Point:
    index: int
    values: dict[str, Any]  # axis name -> value
    doc: dict                # the point's scenario document
    id: str


@dataclass
class Sweep:
    name: str
    source: str
    base_path: Path
    base: Scenario
    method: str
    axes: list[Axis]
    points: list[Point]
    seed: int = 0
    samples: int | None = None
    trace: bool = False
    description: str = ""
    fixed: dict = field(default_factory=dict)

    def settings(self) -> dict:
        return {"name": self.name, "source": self.source, "scenario": str(self.base_path), "method": self.method,
                "seed": self.seed, "samples": self.samples, "trace": self.trace, "set": self.fixed,
                "axes": [{"key": a.key, "name": a.name, "unit": a.unit, "values": a.values,
                          "range": list(a.bounds) if a.bounds else None, "steps": a.steps, "integer": a.integer}
                         for a in self.axes], "points": len(self.points)}


# ---------------------------------------------------------------------- keys

def parse_key(ctx: Checker, where: str, key: Any) -> list[str | int]:
    """"disturbance[0].velocity[1]" -> ["disturbance", 0, "velocity", 1]; an FMU parameter's
    indexed name ("parameters.pike.link_mass[1]") stays one name (see set_key)."""
    if not isinstance(key, str) or not key:
        ctx.fail(where, key, "a scenario key such as 'cpg.frequency' or 'parameters.pike.rho'")
    out: list[str | int] = []
    for seg in key.split("."):
        m = _SEGMENT.match(seg)
        if not m:
            ctx.fail(where, key, "a scenario key: names separated by '.', each with optional [index] "
                                 f"(cannot read {seg!r})")
        out.append(m.group(1))
        out.extend(int(i) for i in re.findall(r"\[(\d+)\]", m.group(2)))
    return out


def set_key(doc: dict, path: list[str | int], value: Any) -> None:
    """Set `path` in the scenario document; raises KeyError with what is missing."""
    # an FMU parameter (parameters.X.name[i], servo.name[i]) keeps its index in its name
    if len(path) >= 3 and path[0] == "parameters" and isinstance(path[2], str) and len(path) > 3:
        path = path[:2] + [f"{path[2]}" + "".join(f"[{i}]" for i in path[3:])]
    elif len(path) >= 2 and path[0] == "servo" and len(path) > 2:
        path = path[:1] + [f"{path[1]}" + "".join(f"[{i}]" for i in path[2:])]
    if path[0] == "servo" and len(path) > 1:
        if "servo" not in doc:
            raise KeyError("the base scenario has no servo (set servo = 'standard' in [set] or the scenario first)")
        if isinstance(doc["servo"], str):
            doc["servo"] = {"preset": doc["servo"]}
    node: Any = doc
    for depth, part in enumerate(path[:-1]):
        nxt = path[depth + 1]
        if isinstance(part, int):
            if not isinstance(node, list) or part >= len(node):
                raise KeyError(f"{_show(path[:depth + 1])} does not exist in the base scenario "
                               f"({len(node) if isinstance(node, list) else 0} entries)")
            node = node[part]
            continue
        if not isinstance(node, dict):
            raise KeyError(f"{_show(path[:depth])} is not a table")
        if part not in node:
            default = LIST_DEFAULTS.get(tuple(path[:depth + 1]))
            if isinstance(nxt, int) and default is not None:
                node[part] = list(default)
            elif isinstance(nxt, str):
                node[part] = {}
            else:
                raise KeyError(f"{_show(path[:depth + 1])} does not exist in the base scenario")
        node = node[part]
    last = path[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            raise KeyError(f"{_show(path)} does not exist in the base scenario")
        node[last] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        raise KeyError(f"{_show(path[:-1])} is not a table")


def _show(path: list[str | int]) -> str:
    s = ""
    for p in path:
        s += f"[{p}]" if isinstance(p, int) else (("." if s else "") + p)
    return s


def key_unit(base: Scenario, path: list[str | int]) -> str:
    """The unit of a scenario key: an FMU parameter's from its model description, else KEY_UNITS."""
    names = [p for p in path if isinstance(p, str)]
    if path[0] == "parameters" and len(names) >= 3 or (path[0] == "servo" and len(names) >= 2):
        inst = names[1] if path[0] == "parameters" else "servo"
        var = names[2] if path[0] == "parameters" else names[1]
        try:
            spec = base.system.fmu(inst)
            variables = {v.name: v for v in read_fmu(spec.file()).modelVariables}
        except (FMUError, OSError, KeyError, ValueError):
            return ""
        idx = "".join(f"[{p}]" for p in path[len(names) + (1 if path[0] == "parameters" else 0):] if isinstance(p, int))
        v = variables.get(var + idx) or variables.get(var) or variables.get(f"{var}[1]")
        return (v.unit or "1") if v is not None else ""
    return KEY_UNITS.get(names[-1], "")


# ---------------------------------------------------------------------- the file

def load_sweep(path: str | Path) -> Sweep:
    """Read a sweep file, expand and validate its points (every point's scenario parsed)."""
    doc, _ = read_toml(path, "sweep file")
    return parse_sweep(doc, str(path), Path(path).parent)


def parse_sweep(doc: Any, source: str = "<memory>", base_dir: Path | None = None) -> Sweep:
    ctx = Checker(source)
    ctx.table("", doc, SWEEP_KEYS)
    if "scenario" not in doc:
        ctx.fail("scenario", "(missing)", "the base scenario file (a path relative to the sweep file)")
    base_path = ctx.existing_file("scenario", doc["scenario"], base_dir, "an existing scenario file")
    base = load_scenario(base_path)
    base_doc = read_toml(base_path)[0]
    name = ctx.string("name", doc.get("name", Path(source).stem))
    method = ctx.string("method", doc.get("method", "grid"), METHODS)
    seed = ctx.integer("seed", doc.get("seed", 0), 0, 2 ** 63 - 1)
    samples = None
    if method in ("random", "lhs"):
        if "samples" not in doc:
            ctx.fail("samples", "(missing)", f"the number of points to draw (method = '{method}')")
        samples = ctx.integer("samples", doc["samples"], 1, MAX_POINTS)
    elif "samples" in doc:
        ctx.fail("samples", doc["samples"], f"no samples with method = '{method}' (random and lhs draw samples)")
    trace = ctx.boolean("trace", doc.get("trace", False))
    fixed = ctx.table("set", doc.get("set", {}), None)
    fixed_paths = _flatten(fixed)

    axes_doc = doc.get("axis", [])
    if not isinstance(axes_doc, list) or not axes_doc:
        ctx.fail("axis", axes_doc, "at least one [[axis]] table (key and values, or key and range)")
    axes: list[Axis] = []
    paths: list[list[str | int]] = []
    for i, a in enumerate(axes_doc):
        where = f"axis[{i}]"
        ctx.table(where, a, AXIS_KEYS)
        if "key" not in a:
            ctx.fail(f"{where}.key", "(missing)", "the scenario key the axis varies, e.g. 'cpg.frequency'")
        p = parse_key(ctx, f"{where}.key", a["key"])
        axis = Axis(key=a["key"], name=ctx.string(f"{where}.name", a.get("name", a["key"])),
                    unit=ctx.string(f"{where}.unit", a.get("unit", key_unit(base, p))),
                    integer=ctx.boolean(f"{where}.integer", a.get("integer", False)))
        if ("values" in a) == ("range" in a):
            ctx.fail(where, a, "either values = [...] or range = [lo, hi] (with steps for grid and list)")
        if "values" in a:
            vals = a["values"]
            if not isinstance(vals, list) or not vals:
                ctx.fail(f"{where}.values", vals, "a non-empty list of values")
            if axis.integer:
                for j, v in enumerate(vals):
                    ctx.integer(f"{where}.values[{j}]", v)
            axis.values = list(vals)
            if "steps" in a:
                ctx.fail(f"{where}.steps", a["steps"], "no steps with values (steps divide a range)")
        else:
            lo, hi = ctx.vector(f"{where}.range", a["range"], 2)
            if not lo < hi:
                ctx.fail(f"{where}.range", a["range"], "[lo, hi] with lo < hi")
            if axis.integer and (lo != int(lo) or hi != int(hi)):
                ctx.fail(f"{where}.range", a["range"], "whole-number bounds (integer = true)")
            axis.bounds = (int(lo), int(hi)) if axis.integer else (lo, hi)
            if method in ("grid", "list"):
                if "steps" not in a:
                    ctx.fail(f"{where}.steps", "(missing)", f"the number of values in the range (method = '{method}')")
                axis.steps = ctx.integer(f"{where}.steps", a["steps"], 1, MAX_POINTS)
            elif "steps" in a:
                ctx.fail(f"{where}.steps", a["steps"], f"no steps with method = '{method}' (it draws within the range)")
        if axis.name in (x.name for x in axes):
            ctx.fail(f"{where}.name", axis.name, "a column name of its own (another axis has it)")
        if any(q == p for q in paths) or tuple(p) in fixed_paths:
            ctx.fail(f"{where}.key", a["key"], "a key no other axis or [set] entry sets")
        axes.append(axis)
        paths.append(p)

    combos = _combinations(ctx, method, axes, samples, seed)
    base_text = base.text
    sweep = Sweep(name=name, source=source, base_path=base_path, base=base, method=method, axes=axes, points=[],
                  seed=seed, samples=samples, trace=trace, description=ctx.string("description", doc.get("description", "")),
                  fixed=fixed)
    seen: dict[str, int] = {}
    for index, combo in enumerate(combos):
        values = {a.name: v for a, v in zip(axes, combo)}
        pdoc = copy.deepcopy(base_doc)
        for fp, v in fixed_paths.items():
            _apply(ctx, pdoc, fp, v, "set." + _show(list(fp)), v)
        for i, (a, p, v) in enumerate(zip(axes, paths, combo)):
            _apply(ctx, pdoc, p, v, f"axis[{i}].key", a.key)
        desc = ", ".join(f"{a.key} = {v!r}" for a, v in zip(axes, combo))
        try:
            parse_scenario(pdoc, f"{source}: point {index} ({desc}) of {base_path}", base_path.parent)
        except ScenarioError as e:
            raise ScenarioError(str(e)) from None
        pid = hashlib.sha256(json.dumps({"base": base_text, "set": fixed, "values": [[a.key, v] for a, v in zip(axes, combo)]},
                                        sort_keys=True, default=str).encode()).hexdigest()[:12]
        if pid in seen:  # a repeated value (values = [1.0, 1.0]): one id, so one record, for two points
            ctx.fail("axis", desc, f"every point once (point {index} repeats point {seen[pid]}: "
                                   "an axis lists a value twice)")
        seen[pid] = index
        sweep.points.append(Point(index, values, pdoc, pid))
    return sweep


def _flatten(tbl: dict, prefix: tuple = ()) -> dict:
    """[set]'s entries as scenario key paths -> values (nested tables followed down to a value)."""
    out: dict = {}
    for k, v in tbl.items():
        path = prefix + (k,)
        if isinstance(v, dict) and path != ("servo",):  # servo = { preset = ... } is one value
            out.update(_flatten(v, path))
        else:
            out[path] = v
    return out


def _apply(ctx: Checker, doc: dict, path, value, where: str, key) -> None:
    try:
        set_key(doc, list(path), copy.deepcopy(value))  # a table value ([set.servo]) is each point's own
    except KeyError as e:
        ctx.fail(where, key, f"a key the base scenario can take: {e.args[0]}")


def _combinations(ctx: Checker, method: str, axes: list[Axis], samples: int | None, seed: int) -> list[tuple]:
    if method == "grid":
        n = 1
        for a in axes:
            n *= len(a.grid_values())
        if n > MAX_POINTS:
            ctx.fail("axis", f"{n} points", f"a grid of at most {MAX_POINTS} points")
        return list(itertools.product(*(a.grid_values() for a in axes)))
    if method == "list":
        lengths = {a.name: len(a.grid_values()) for a in axes}
        if len(set(lengths.values())) > 1:
            ctx.fail("axis", lengths, "axes of one length (method = 'list' zips them: point i takes value i of each)")
        return list(zip(*(a.grid_values() for a in axes)))
    if method == "random":
        u = np.random.default_rng(seed).random((samples, len(axes)))
    else:
        from scipy.stats import qmc
        u = qmc.LatinHypercube(d=len(axes), seed=seed).random(samples)
    return [tuple(a.at(float(x)) for a, x in zip(axes, row)) for row in u]
