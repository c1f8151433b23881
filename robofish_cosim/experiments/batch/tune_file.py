"""Tune files (TOML): a hyperparameter search for DQN (agents/dqn.py, DQNConfig) over
ranges of its fields, run by `robofish tune` (experiments/batch/tune.py).

    name = "dqn_lr_gamma"
    # scenario = "../calm.toml"      # train in a scenario (as `robofish train --scenario`); default: calm water
    trials = 16                      # configurations tried
    batch = 4                        # trials proposed together, then run side by side (the sampler sees
                                     #   their results only after the batch); fixes the search's order
    sampler = "tpe"                  # tpe (Optuna's TPESampler) | random (Optuna's RandomSampler)
    seed = 0                         # the sampler's seed
    startup_trials = 8               # tpe: random trials before the model (n_startup_trials)
    seeds = [0]                      # training seeds of every trial; the objective is their mean
    objective = "reward"             # reward | net_speed | mean_u: of the trained agent's best parameters,
                                     #   re-measured in a steady swim (experiments/optimisation/steady.py)

    [fixed]                          # DQNConfig fields set for every trial
    episodes = 20

    [[param]]
    name = "learning_rate"           # a DQNConfig field (TUNABLE)
    range = [1e-4, 1e-2]             # bounds, with
    log = true                       #   a log scale (lo > 0) or linear (default)
    # values = [32, 64, 128]         # or the choices (categorical)
    # step = 16                      # whole-number fields with range: the grid step (default 1)

Checked when the file is loaded, before any trial runs: every key, type, range and field
gets the scenario error format (file, key, value, what was expected); and every trial the
search may propose must train: its env steps (episodes x max_episode_steps, at most the
env's 30 a episode) must reach DQN's first update after learning_starts steps of random
actions (`training_budget_problem`, also checked by `robofish train`).
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ...scenario.checks import Checker
from ...scenario.loader import load_scenario, read_toml
from ..optimisation.hyperparameters import (BUDGET_FIELDS, TUNABLE, check_value, first_update_step,
                                         training_budget_problem)

SAMPLERS = ("tpe", "random")
OBJECTIVES = {"reward": "1", "net_speed": "m/s", "mean_u": "m/s"}
TUNE_KEYS = {"name": "str", "description": "str", "scenario": "path", "trials": "int", "batch": "int",
             "sampler": "|".join(SAMPLERS), "seed": "int", "startup_trials": "int", "seeds": "list of ints",
             "objective": "|".join(OBJECTIVES), "fixed": "table", "param": "array of tables"}
PARAM_KEYS = {"name": "DQNConfig field", "range": "[lo, hi]", "log": "bool", "values": "list", "step": "int"}
MAX_TRIALS = 100_000


@dataclass
class Param:
    """One searched field: a range (linear or log; whole numbers with `step`) or choices."""

    name: str
    unit: str
    bounds: tuple[float, float] | None = None
    log: bool = False
    step: int | None = None      # whole-number fields with a range
    values: list[Any] | None = None

    def describe(self) -> str:
        if self.values is not None:
            return f"{self.name} in {json.dumps(self.values)}"
        return f"{self.name} in [{self.bounds[0]:g}, {self.bounds[1]:g}]{' (log)' if self.log else ''}"


@dataclass
class TuneSpec:
    name: str
    source: str
    params: list[Param]
    trials: int
    batch: int
    sampler: str
    seed: int
    startup_trials: int
    seeds: list[int]
    objective: str
    fixed: dict[str, Any] = field(default_factory=dict)
    scenario: Path | None = None
    description: str = ""

    @property
    def objective_unit(self) -> str:
        return OBJECTIVES[self.objective]

    def settings(self) -> dict:
        """What decides the trials and their results (the folder's identity for resuming)."""
        return {"name": self.name, "scenario": None if self.scenario is None else str(self.scenario),
                "trials": self.trials, "batch": self.batch, "sampler": self.sampler, "seed": self.seed,
                "startup_trials": self.startup_trials, "seeds": self.seeds, "objective": self.objective,
                "fixed": self.fixed,
                "params": [{"name": p.name, "range": list(p.bounds) if p.bounds else None, "log": p.log,
                            "step": p.step, "values": p.values} for p in self.params]}

    def search_key(self) -> str:
        """A hash of everything but the number of trials: a folder with this key's trials resumes
        (and may be extended with more trials)."""
        s = {k: v for k, v in self.settings().items() if k != "trials"}
        if self.scenario is not None and self.scenario.is_file():
            s["scenario_text"] = self.scenario.read_text(errors="replace")
        return hashlib.sha256(json.dumps(s, sort_keys=True).encode()).hexdigest()[:16]

    def space(self) -> list[str]:
        return [p.describe() for p in self.params]

    def difference(self, space: list[str] | None, settings: dict) -> str:
        """How a search of `space` and `settings` (those of another file) differs from this one."""
        if space != self.space():
            return f"search space {'; '.join(space or ['?'])}, not {'; '.join(self.space())}"
        diff = [f"{k} = {json.dumps(settings.get(k))}, not {json.dumps(v)}" for k, v in self.settings().items()
                if k != "trials" and settings.get(k) != v]
        return f"study {self.name!r} with {', '.join(diff) or 'another scenario file'}"

    def env_kwargs(self) -> dict[str, Any]:
        return {} if self.scenario is None else {"scenario": str(self.scenario)}


def load_tune(path: str | Path) -> TuneSpec:
    doc, _ = read_toml(path, "tune file")
    return parse_tune(doc, str(path), Path(path).parent)


def parse_tune(doc: Any, source: str = "<memory>", base_dir: Path | None = None) -> TuneSpec:
    ctx = Checker(source)
    ctx.table("", doc, TUNE_KEYS)
    name = ctx.string("name", doc.get("name", Path(source).stem))
    scenario = None
    if "scenario" in doc:
        scenario = Path(ctx.string("scenario", doc["scenario"]))
        if not scenario.is_absolute() and base_dir is not None:
            scenario = base_dir / scenario
        if not scenario.is_file():
            ctx.fail("scenario", doc["scenario"], f"a scenario file (relative to the tune file): {scenario} "
                     "does not exist")
        load_scenario(scenario)  # its own errors name the scenario file
    trials = ctx.integer("trials", doc.get("trials", 16), 1, MAX_TRIALS)
    batch = ctx.integer("batch", doc.get("batch", 4), 1, 1024)
    sampler = ctx.string("sampler", doc.get("sampler", "tpe"), SAMPLERS)
    seed = ctx.integer("seed", doc.get("seed", 0), 0, 2 ** 32 - 1)
    startup = ctx.integer("startup_trials", doc.get("startup_trials", min(10, trials)), 0, MAX_TRIALS)
    seeds_doc = doc.get("seeds", [0])
    if not isinstance(seeds_doc, list) or not seeds_doc:
        ctx.fail("seeds", seeds_doc, "a non-empty list of training seeds (whole numbers >= 0)")
    seeds = [ctx.integer(f"seeds[{i}]", s, 0, 2 ** 32 - 1) for i, s in enumerate(seeds_doc)]
    if len(set(seeds)) != len(seeds):
        ctx.fail("seeds", seeds_doc, "each seed once")
    objective = ctx.string("objective", doc.get("objective", "reward"), tuple(OBJECTIVES))

    fixed_doc = ctx.table("fixed", doc.get("fixed", {}), {k: TUNABLE[k].kind for k in TUNABLE})
    fixed = {k: check_value(ctx, f"fixed.{k}", k, v) for k, v in fixed_doc.items()}

    params_doc = doc.get("param")
    if not isinstance(params_doc, list) or not params_doc:
        ctx.fail("param", params_doc if params_doc is not None else "(missing)",
                 "one or more [[param]] tables (name, range or values)")
    params: list[Param] = []
    for i, pd in enumerate(params_doc):
        params.append(parse_param(ctx, f"param[{i}]", pd))
        if params[-1].name in fixed:
            ctx.fail(f"param[{i}].name", params[-1].name, "a field not also in [fixed]")
    names = [p.name for p in params]
    for i, n in enumerate(names):
        if n in names[:i]:
            ctx.fail(f"param[{i}].name", n, "each field searched once")
    check_budget(ctx, fixed, params)
    return TuneSpec(name, source, params, trials, batch, sampler, seed, startup, seeds, objective, fixed, scenario,
                    ctx.string("description", doc.get("description", "")))


def parse_param(ctx: Checker, key: str, pd: Any) -> Param:
    ctx.table(key, pd, PARAM_KEYS)
    if "name" not in pd:
        ctx.fail(f"{key}.name", "(missing)", f"a DQNConfig field: one of {', '.join(TUNABLE)}")
    name = pd["name"]
    if name not in TUNABLE:
        ctx.fail(f"{key}.name", name, f"a DQNConfig field open to tuning: one of {', '.join(TUNABLE)}")
    f = TUNABLE[name]
    has_range, has_values = "range" in pd, "values" in pd
    if has_range == has_values:
        ctx.fail(key, {k: pd[k] for k in ("range", "values") if k in pd} or "(neither)",
                 "either range = [lo, hi] or values = [...]")
    if has_values:
        for k in ("log", "step"):
            if k in pd:
                ctx.fail(f"{key}.{k}", pd[k], f"no {k} with values (only with range)")
        vals = pd["values"]
        if not isinstance(vals, list) or not vals:
            ctx.fail(f"{key}.values", vals, f"a non-empty list of values of {name}")
        checked = [check_value(ctx, f"{key}.values[{j}]", name, v) for j, v in enumerate(vals)]
        if len({json.dumps(v) for v in checked}) != len(checked):
            ctx.fail(f"{key}.values", vals, "each value once")
        return Param(name, f.unit, values=checked)
    if f.kind not in ("float", "int", "float?"):
        what = "true or false" if f.kind == "bool" else "a list of layer widths"
        ctx.fail(f"{key}.range", pd["range"], f"values = [...] ({name} is {what}: no range)")
    r = pd["range"]
    if not isinstance(r, list) or len(r) != 2:
        ctx.fail(f"{key}.range", r, "[lo, hi]: two numbers")
    if f.kind == "int":
        lo, hi = (ctx.integer(f"{key}.range[{j}]", r[j], int(f.lo), int(f.hi)) for j in (0, 1))
    else:
        lo, hi = (ctx.number(f"{key}.range[{j}]", r[j], f.lo, f.hi, f.lo_open) for j in (0, 1))
    if not lo < hi:
        ctx.fail(f"{key}.range", r, "lo < hi")
    log = ctx.boolean(f"{key}.log", pd.get("log", False))
    if log and lo <= 0:
        ctx.fail(f"{key}.range", r, "lo > 0 with log = true")
    step = None
    if "step" in pd:
        if f.kind != "int":
            ctx.fail(f"{key}.step", pd["step"], f"no step ({name} is not a whole number)")
        step = ctx.integer(f"{key}.step", pd["step"], 1, int(hi - lo))
        if log and step != 1:
            ctx.fail(f"{key}.step", step, "1 with log = true (Optuna's rule)")
    elif f.kind == "int":
        step = 1
    return Param(name, f.unit, bounds=(lo, hi), log=log, step=step)


def check_budget(ctx: Checker, fixed: dict[str, Any], params: list[Param]) -> None:
    """Fail unless every trial of the search trains (`training_budget_problem` of the
    worst combination of the budget fields' values); names the first such key."""
    from agents.dqn import DQNConfig
    given: dict[str, tuple[list[int], str]] = {k: ([fixed[k]], f"fixed.{k}") for k in BUDGET_FIELDS if k in fixed}
    for i, prm in enumerate(params):
        if prm.name in BUDGET_FIELDS:
            lo, hi = (int(b) for b in prm.bounds) if prm.bounds else (0, 0)
            given[prm.name] = (prm.values if prm.values is not None else list(range(lo, hi + 1, prm.step or 1))
                               if prm.name == "train_frequency" else [lo, hi], f"param[{i}]")
    choices = {k: given[k][0] if k in given else [getattr(DQNConfig, k)] for k in BUDGET_FIELDS}
    starts = max(choices["learning_starts"])
    worst = {"episodes": min(choices["episodes"]), "max_episode_steps": min(choices["max_episode_steps"]),
             "learning_starts": starts,
             "train_frequency": max(choices["train_frequency"], key=lambda tf: first_update_step(starts, tf))}
    problem = training_budget_problem(worst)
    if problem:
        name = next(k for k in BUDGET_FIELDS if k in given)
        ctx.fail(given[name][1], worst[name], f"every trial to train: {problem}")


def finite(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
