"""The example scripts of docs/env.md run as a user runs them (subprocesses, the tiny budget)
and leave what they promise: a PPO model that acts in the env's action space, a DQN checkpoint."""
from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _run(script: str, out: Path, cwd: Path) -> str:
    done = subprocess.run([sys.executable, str(EXAMPLES / script), "--out", str(out)], cwd=cwd,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, f"{script} failed:\n{done.stdout}\n{done.stderr}"
    return done.stdout


@pytest.mark.slow  # three processes import torch and SB3: 30-60 s on the shared 2 cores
@pytest.mark.skipif(importlib.util.find_spec("stable_baselines3") is None,
                    reason="stable-baselines3 is not installed (the `sb3` extra: pip install -e '.[sb3]')")
def test_sb3_example_checks_the_env_and_trains_ppo_on_two_subprocess_envs(tmp_path):
    import gymnasium as gym
    from stable_baselines3 import PPO

    from robofish_cosim.envs import ENV_ID_DEFAULT
    stdout = _run("sb3_ppo.py", tmp_path / "ppo", tmp_path)
    assert "check_env: passed" in stdout
    assert sum(line.startswith("env ") and "'reward'" in line for line in stdout.splitlines()) == 2  # two workers
    model = PPO.load(tmp_path / "ppo" / "ppo_robofish.zip", device="cpu")
    env = gym.make(ENV_ID_DEFAULT, warmup_periods=1.0, settle_periods=0.5)
    try:
        assert model.observation_space == env.observation_space and model.action_space == env.action_space
        obs, _ = env.reset(seed=0)
        action, _ = model.predict(obs, deterministic=True)
        assert env.action_space.contains(int(action))
        env.step(int(action))
    finally:
        env.close()


def test_dqn_example_trains_the_projects_dqn_and_writes_its_checkpoint(tmp_path):
    from agents.dqn import load_agent
    from robofish_cosim.task.objective import N_ACTIONS
    stdout = _run("dqn.py", tmp_path / "dqn", tmp_path)
    out = tmp_path / "dqn"
    assert "6 steps" in stdout                                   # 2 episodes x 3 steps
    agent = load_agent(out / "agent.pt")
    assert agent.config.episodes == 2 and agent.config.max_episode_steps == 3
    assert 0 <= agent.act(np.zeros(8, np.float32)) < N_ACTIONS
    best = json.loads((out / "best_params.json").read_text())
    assert len(best["amplitudes_deg"]) == 4 and np.isfinite(best["reward"])
    assert len((out / "training.csv").read_text().splitlines()) == 1 + 2   # a header and one row per episode
