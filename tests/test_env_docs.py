"""docs/env.md keeps to the env's code: every constructor argument with its default, every id, every reward."""
from __future__ import annotations

import ast
import inspect
import re
from pathlib import Path

from robofish_cosim.envs import ENV_IDS, REWARDS, PikeNCPGEnv

DOC = (Path(__file__).resolve().parent.parent / "docs" / "env.md").read_text()


def _section(title: str) -> str:
    return DOC.split(f"\n## {title}\n", 1)[1].split("\n## ", 1)[0]


def test_every_constructor_argument_is_in_the_table_with_the_codes_default():
    signature = inspect.signature(PikeNCPGEnv.__init__).parameters
    table = {}
    for row in _section("Constructor arguments").splitlines():
        if not row.startswith("| `"):
            continue
        names_cell, default_cell = row.split("|")[1:3]
        names = re.findall(r"`(\w+)`", names_cell)
        default_cell = default_cell.strip()
        default = None if default_cell.startswith("None") else ast.literal_eval(default_cell)
        # "`a`, `b` | 200.0, 100.0": one default each; "`a`, `b` | 5.0": the same for both
        defaults = default if len(names) > 1 and isinstance(default, tuple) else (default,) * len(names)
        assert len(defaults) == len(names), row
        table.update(zip(names, defaults))
    arguments = [name for name in signature if name != "self"]
    assert sorted(table) == sorted(arguments)
    for name in arguments:
        code = signature[name].default
        assert table[name] == (tuple(code) if isinstance(code, (list, tuple)) else code), name


def test_every_id_and_reward_is_documented():
    ids = _section("Ids")
    for env_id in ENV_IDS:
        assert f"| `{env_id}` |" in ids, env_id
    rewards = _section("Rewards")
    for name in REWARDS:
        assert f'| "{name}" |' in rewards, name
