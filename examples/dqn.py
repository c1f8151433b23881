"""The project's DQN (agents/dqn.py) on the RoboFish env (docs/env.md).

    .venv/bin/python examples/dqn.py [--out DIR] [--full] [--env-id ID]

Trains with `agents.dqn.train` and writes into DIR: agent.pt (`agents.dqn.load_agent`
reads it), training.csv and best_params.json; then loads the agent back and prints the
action it takes at the env's first observation.

Budget: by default a smoke test of seconds (2 episodes of 3 steps, a 1-period warm-up,
half a period of settling: the numbers mean nothing); `--full` trains with `DQNConfig()`,
the paper's budget, on the env's own settings (60 episodes x 30 actions, each action 3
simulated seconds in about 0.07 s of wall time: a few minutes).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from agents.dqn import DQNConfig, load_agent, make_env_fn, train
from robofish_cosim.envs import ENV_ID_DEFAULT

TINY_ENV_KWARGS = {"warmup_periods": 1.0, "settle_periods": 0.5}
#: learning starts after 2 random steps so that even the smoke test takes gradient steps
TINY_CONFIG = {"episodes": 2, "max_episode_steps": 3, "learning_starts": 2, "batch_size": 4, "progress": False}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/dqn_example"), help="folder of agent.pt and its logs")
    parser.add_argument("--full", action="store_true",
                        help="DQNConfig(), the paper's 60 episodes x 30 actions, on the env's own settings")
    parser.add_argument("--env-id", default=ENV_ID_DEFAULT, help=f"a registered id (default {ENV_ID_DEFAULT})")
    args = parser.parse_args(argv)
    env_kwargs = {} if args.full else TINY_ENV_KWARGS
    config = DQNConfig() if args.full else DQNConfig(**TINY_CONFIG)
    result = train(make_env_fn(args.env_id, **env_kwargs), config, args.out)
    print(f"{result.total_steps} steps in {result.wall_time:.1f} s; best: {json.dumps(result.best_params)}")
    agent = load_agent(result.files["agent"])
    env = make_env_fn(args.env_id, **env_kwargs)()
    try:
        obs, _ = env.reset(seed=0)
        print(f"the trained agent's action at the first observation: {agent.act(obs)}")
    finally:
        env.close()
    for name, path in result.files.items():
        print(f"wrote {name}: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
