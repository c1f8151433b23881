"""PPO of Stable-Baselines3 on the RoboFish env, two envs in subprocesses (docs/env.md).

    .venv/bin/python examples/sb3_ppo.py [--out DIR] [--full] [--timesteps N] [--env-id ID]

Needs the `sb3` extra (`pip install -e '.[sb3]'`; `make test` installs it).  First
Gymnasium's and SB3's env checkers, then PPO on a `SubprocVecEnv` of 2 envs; writes
DIR/ppo_robofish.zip (`PPO.load` reads it) and prints the best parameters each env measured.

Budget: by default a smoke test of seconds (16 env steps, a 1-period warm-up, half a
period of settling: the numbers are not meant to mean anything); `--full` trains on the
env's own settings for 1800 steps, the paper's DQN budget (60 episodes x 30 actions):
each step swims 3 simulated seconds in about 0.07 s of wall time, so a few minutes.
"""
from __future__ import annotations

import argparse
from pathlib import Path

#: "module:id": gymnasium.make imports robofish_cosim first, which registers the ids,
#: also inside SubprocVecEnv's fresh worker processes.
ENV_ID = "robofish_cosim:RoboFish/PikeNCPG-bounded-v0"
#: The smoke test's env: short warm-up and settling, so that a step takes a fraction of a second.
TINY_ENV_KWARGS = {"warmup_periods": 1.0, "settle_periods": 0.5}
TINY_TIMESTEPS = 16
FULL_TIMESTEPS = 1800
N_ENVS = 2


def check(env_id: str, env_kwargs: dict) -> None:
    """Gymnasium's and Stable-Baselines3's env checkers on one env (they raise on a breach)."""
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env as gymnasium_check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env
    env = gym.make(env_id, **env_kwargs)
    try:
        gymnasium_check_env(env.unwrapped)  # also renders an rgb_array frame
        sb3_check_env(env.unwrapped, warn=True)
    finally:
        env.close()


def train(env_id: str, env_kwargs: dict, timesteps: int, out: Path, tiny: bool) -> Path:
    """PPO on N_ENVS SubprocVecEnv workers; returns the saved model's path."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv
    venv = make_vec_env(env_id, n_envs=N_ENVS, seed=0, vec_env_cls=SubprocVecEnv, env_kwargs=env_kwargs)
    try:
        # the tiny budget updates once on 2 x 8 steps; the full one every 2 x 30 steps (an episode per env)
        n_steps = 8 if tiny else 30
        model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=n_steps * N_ENVS // 2, n_epochs=1 if tiny else 10,
                    gamma=0.9, seed=0, device="cpu", verbose=0)
        model.learn(total_timesteps=timesteps)
        for i, best in enumerate(venv.get_attr("best_params")):
            print(f"env {i} best: {best}")
        out.mkdir(parents=True, exist_ok=True)
        path = out / "ppo_robofish.zip"
        model.save(path)
    finally:
        venv.close()
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/sb3_ppo"), help="folder of the saved model")
    parser.add_argument("--full", action="store_true", help=f"the env's own settings and {FULL_TIMESTEPS} steps")
    parser.add_argument("--timesteps", type=int, default=None, help="env steps in all (overrides the budget's)")
    parser.add_argument("--env-id", default=ENV_ID, help=f"a registered id (default {ENV_ID})")
    args = parser.parse_args(argv)
    env_kwargs = {} if args.full else dict(TINY_ENV_KWARGS)
    timesteps = args.timesteps or (FULL_TIMESTEPS if args.full else TINY_TIMESTEPS)
    check(args.env_id, env_kwargs)
    print("check_env: passed (gymnasium, stable-baselines3)")
    path = train(args.env_id, env_kwargs, timesteps, args.out, tiny=not args.full)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":  # SubprocVecEnv starts fresh processes that import this file: train only here
    raise SystemExit(main())
