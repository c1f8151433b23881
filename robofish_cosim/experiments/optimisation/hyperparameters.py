"""DQN's hyperparameters as values a file may give: the DQNConfig fields open to a file and
what each admits (`TUNABLE`), a value checked against them, whether a training budget
updates the network at all (`training_budget_problem`), and the hyperparameter file of
`robofish train --hyperparameters FILE` (`load_hyperparameters`).  Tune files
(experiments/batch/tune_file.py) search the same fields."""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ...scenario.checks import Checker, ScenarioError

@dataclass(frozen=True)
class Field:
    """A DQNConfig field open to the tune file: its kind, its admissible interval and unit."""

    kind: str                 # "float" | "int" | "bool" | "sizes" | "float?" (float or None)
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    unit: str = "1"


#: The DQNConfig fields a tune file may set or search, with what each admits.  Left out:
#: seed (the file's `seeds`), progress, tensorboard and reset_options (not hyperparameters).
TUNABLE: dict[str, Field] = {
    "episodes": Field("int", 1, 100_000, unit="episodes"),
    "max_episode_steps": Field("int", 1, 100_000, unit="steps"),
    "gamma": Field("float", 0.0, 1.0),
    "learning_rate": Field("float", 0.0, 1.0, lo_open=True),
    "buffer_size": Field("int", 1, 10 ** 7, unit="transitions"),
    "batch_size": Field("int", 1, 65_536, unit="transitions"),
    "learning_starts": Field("int", 0, 10 ** 7, unit="steps"),
    "train_frequency": Field("int", 1, 100_000, unit="steps"),
    "gradient_steps": Field("int", 1, 1000),
    "target_network_frequency": Field("int", 1, 10 ** 7, unit="steps"),
    "tau": Field("float", 0.0, 1.0, lo_open=True),
    "double_dqn": Field("bool"),
    "epsilon": Field("float", 0.0, 1.0),
    "epsilon_start": Field("float?", 0.0, 1.0),
    "exploration_fraction": Field("float", 0.0, 1.0, lo_open=True),
    "hidden_sizes": Field("sizes", 1, 4096, unit="units"),
    "reward_scale": Field("float", 0.0, 1e6, lo_open=True),
    "huber_delta": Field("float", 0.0, 1e6, lo_open=True),
    "max_grad_norm": Field("float", 0.0, 1e9, lo_open=True),
}


#: the DQNConfig fields that decide whether a training updates its network at all
BUDGET_FIELDS = ("episodes", "max_episode_steps", "learning_starts", "train_frequency")


def first_update_step(learning_starts: int, train_frequency: int) -> int:
    """The env step after which DQN makes its first gradient step (agents/dqn.py: after a
    step k > learning_starts with k % train_frequency == 0)."""
    return (learning_starts // train_frequency + 1) * train_frequency


def training_budget_problem(fields: dict[str, Any]) -> str | None:
    """What makes a DQN training with these DQNConfig `fields` (the others: the defaults)
    learn nothing (None: it updates its network at least once)."""
    import gymnasium
    from agents.dqn import DQNConfig
    from ...task.paper import ENV_ID
    v = {k: fields.get(k, getattr(DQNConfig, k)) for k in BUDGET_FIELDS}
    per_episode = min(v["max_episode_steps"], gymnasium.spec(ENV_ID).max_episode_steps or v["max_episode_steps"])
    steps = v["episodes"] * per_episode
    first = first_update_step(v["learning_starts"], v["train_frequency"])
    if steps >= first:
        return None
    return (f"{v['episodes']} episodes of at most {per_episode} actions are {steps} env steps, fewer than the {first} "
            f"that come before DQN's first update (learning_starts = {v['learning_starts']} steps of random actions, "
            f"train_frequency = {v['train_frequency']}): nothing would be learnt; more episodes or a smaller "
            "learning_starts")


def check_value(ctx: Checker, key: str, name: str, v: Any) -> Any:
    """A value of DQNConfig field `name`, checked against TUNABLE (returned as JSON-able data)."""
    f = TUNABLE[name]
    if f.kind == "bool":
        return ctx.boolean(key, v)
    if f.kind == "int":
        return ctx.integer(key, v, int(f.lo), int(f.hi))
    if f.kind == "float?" and v == "none":
        return None
    if f.kind in ("float", "float?"):
        what = " (or \"none\": no schedule)" if f.kind == "float?" else ""
        x = ctx.number(key, v, f.lo, f.hi, f.lo_open, what)
        return x
    if not isinstance(v, list) or not v:  # sizes
        ctx.fail(key, v, "a non-empty list of layer widths (whole numbers >= 1)")
    return [ctx.integer(f"{key}[{j}]", w, int(f.lo), int(f.hi)) for j, w in enumerate(v)]


#: DQNConfig fields a config file may hold that are not hyperparameters (best_config.json
#: keeps reset_options): `robofish train`'s own options decide them, the file's are ignored
NOT_HYPERPARAMETERS = ("seed", "progress", "tensorboard", "reset_options")


def load_hyperparameters(path: str | Path) -> dict[str, Any]:
    """The DQNConfig fields of `robofish train --hyperparameters FILE`: `robofish tune`'s
    best_config.json (its "config") or a JSON object of fields, each checked as a tune
    file's [fixed] values are (TUNABLE); ScenarioError naming the file, key and value."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"{path}: no such hyperparameter file")
    try:
        doc = json.loads(path.read_bytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ScenarioError(f"{path}: not a JSON file ({e})") from None
    ctx = Checker(str(path))
    prefix = ""
    if isinstance(doc, dict) and "config" in doc:  # a best_config.json
        doc, prefix = doc["config"], "config."
    if not isinstance(doc, dict):
        ctx.fail(prefix.rstrip(".") or "(the file)", doc, "a JSON object of DQNConfig fields, or tune's "
                                                          "best_config.json")
    out: dict[str, Any] = {}
    for name, v in doc.items():
        if name in NOT_HYPERPARAMETERS:
            continue
        if name not in TUNABLE:
            ctx.fail(prefix + name, v, f"a DQNConfig hyperparameter: one of {', '.join(TUNABLE)}")
        out[name] = None if v is None and TUNABLE[name].kind == "float?" else check_value(ctx, prefix + name, name, v)
    return out
