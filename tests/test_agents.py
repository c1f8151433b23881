"""DQN and PSO agents against a toy env that follows the RoboFish env contract.

The toy env (no FMU, no co-simulation) has the real env's spaces, action semantics,
prior-knowledge constraints, reset-to-best, negative-speed termination and 30-step
truncation; its reward is a smooth known function of the 7 parameters with a known
optimum, on the real reward's scale (about -5 at the paper's initial parameters).
"""
from __future__ import annotations

import csv
import json
import time

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces

from agents import dqn, pso

INITIAL = np.array([10.0, 15.0, 20.0, 25.0, 30.0, 15.0, 15.0])
OPTIMUM = np.array([15.0, 25.0, 35.0, 45.0, 20.0, 25.0, 30.0])


def toy_metrics(p) -> tuple[float, float]:
    """(mean forward speed u, lateral-velocity range) of a parameter set."""
    d2 = float(np.sum(((np.asarray(p, dtype=float) - OPTIMUM) / 60.0) ** 2))
    return 0.34 - 0.12 * d2, 0.10 + 0.4 * d2


def toy_reward(p) -> float:
    """200 u^2 - 100 range(v): maximal (13.12) at OPTIMUM, -4.9 at INITIAL; strictly
    decreasing in the distance to OPTIMUM while u >= 0."""
    u, vr = toy_metrics(p)
    return 200.0 * u * u - 100.0 * vr


class ToyPikeEnv(gym.Env):
    """Toy stand-in for RoboFish/PikeNCPG-v0 (same spaces, actions, constraints)."""

    metadata = {"render_modes": []}
    PENALTY = -100.0

    def __init__(self, amp_step: float = 5.0, lag_step: float = 5.0, noise: float = 0.0,
                 u_offset: float = 0.0):
        self.observation_space = spaces.Box(
            low=np.array([0.0] * 7 + [-5.0], dtype=np.float32),
            high=np.array([60.0] * 7 + [5.0], dtype=np.float32), dtype=np.float32)
        self.action_space = spaces.Discrete(15)
        self.amp_step, self.lag_step, self.noise = amp_step, lag_step, noise
        self.u_offset = u_offset        # shifts the speed: negative values force termination
        self.params = INITIAL.copy()
        self._clear_best()
        self.n_steps = 0

    def _clear_best(self):
        self.best_params = {"amplitudes_deg": INITIAL[:4].tolist(),
                            "phase_lags_deg": INITIAL[4:].tolist(), "reward": -np.inf}

    def _obs(self) -> np.ndarray:
        u, _ = toy_metrics(self.params)
        u += self.u_offset + (self.noise * self.np_random.standard_normal() if self.noise else 0.0)
        return np.concatenate([self.params, [np.clip(u, -5.0, 5.0)]]).astype(np.float32)

    def _info(self, **extra) -> dict:
        return {"amplitudes_deg": self.params[:4].copy(),
                "phase_lags_deg": self.params[4:].copy(), **extra}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None:            # a seeded reset starts a fresh run: forget the best
            self._clear_best()
        if (options or {}).get("reset_to", "best") == "best" and np.isfinite(self.best_params["reward"]):
            self.params = np.array(self.best_params["amplitudes_deg"] + self.best_params["phase_lags_deg"])
        else:
            self.params = INITIAL.copy()
        self.n_steps = 0
        return self._obs(), self._info()

    def step(self, action):
        action = int(action)
        assert self.action_space.contains(action)
        new = self.params.copy()
        if action < 8:
            new[action // 2] += self.amp_step * (1 if action % 2 == 0 else -1)
        elif action < 14:
            new[4 + (action - 8) // 2] += self.lag_step * (1 if action % 2 == 0 else -1)
        violated = not pso.is_feasible(new)
        if not violated:
            self.params = new
        obs = self._obs()
        u = float(obs[7])
        terminated = u < 0.0
        reward = self.PENALTY if terminated else 200.0 * u * u - 100.0 * toy_metrics(self.params)[1]
        if not terminated and reward > self.best_params["reward"]:
            self.best_params = {"amplitudes_deg": self.params[:4].tolist(),
                                "phase_lags_deg": self.params[4:].tolist(), "reward": reward}
        return obs, reward, terminated, False, self._info(constraint_violated=violated)


def read_csv(path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def make_toy(**kw):
    return lambda: gym.wrappers.TimeLimit(ToyPikeEnv(**kw), max_episode_steps=30)


def tiny_config(**kw) -> dqn.DQNConfig:
    base = dict(episodes=4, learning_starts=20, batch_size=16, progress=False, seed=3)
    base.update(kw)
    return dqn.DQNConfig(**base)


def greedy_mean_reward(agent, start: dict, steps: int = 30) -> float:
    """Mean reward of the greedy agent over one episode started at ``start``."""
    env = ToyPikeEnv()
    env.reset(seed=0)
    env.params = np.array(start["amplitudes_deg"] + start["phase_lags_deg"], dtype=float)
    obs, rewards = env._obs(), []
    for _ in range(steps):
        obs, r, term, _, _ = env.step(agent.act(obs))
        rewards.append(r)
        if term:
            break
    return float(np.mean(rewards))


# ------------------------------------------------------------------- toy env sanity
def test_toy_env_follows_contract():
    from gymnasium.utils.env_checker import check_env
    env = ToyPikeEnv()
    check_env(env, skip_render_check=True)
    assert toy_reward(OPTIMUM) > toy_reward(INITIAL)
    assert -7 < toy_reward(INITIAL) < -3
    env = make_toy()()
    env.reset(seed=0)
    for _ in range(29):
        *_, term, trunc, _ = env.step(14)
        assert not (term or trunc)
    assert env.step(14)[3] is True            # TimeLimit truncation at 30
    env = ToyPikeEnv(u_offset=-1.0)
    env.reset(seed=0)
    _, r, term, _, _ = env.step(14)
    assert term is True and r == ToyPikeEnv.PENALTY   # negative speed terminates


# ------------------------------------------------------------------------------ DQN
def test_dqn_smoke_writes_every_output(tmp_path):
    threads = torch.get_num_threads()
    res = dqn.train(make_toy(), tiny_config(), tmp_path)
    assert torch.get_num_threads() == threads          # train restores the thread count
    for name in ("agent.pt", "training.csv", "best_params.json", "training_curve.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    rows = read_csv(tmp_path / "training.csv")
    assert len(rows) == 4
    assert list(rows[0]) == dqn.CSV_FIELDS
    assert int(rows[-1]["total_steps"]) == res.total_steps == 120
    best = json.loads((tmp_path / "best_params.json").read_text())
    assert len(best["amplitudes_deg"]) == 4 and len(best["phase_lags_deg"]) == 3
    assert best["reward"] == pytest.approx(res.best_params["reward"])
    assert best["reward"] == pytest.approx(toy_reward(best["amplitudes_deg"] + best["phase_lags_deg"]))
    assert best["initial"]["amplitudes_deg"] == INITIAL[:4].tolist()
    assert pso.is_feasible(best["amplitudes_deg"] + best["phase_lags_deg"])


def test_dqn_handles_termination_and_classic_target(tmp_path):
    # Speed always negative: every episode ends after one step with the penalty.
    cfg = tiny_config(episodes=30, double_dqn=True, epsilon_start=1.0, plot=False)
    res = dqn.train(make_toy(u_offset=-1.0), cfg, tmp_path)
    assert res.total_steps == 30
    assert all(r == ToyPikeEnv.PENALTY for r in res.episode_returns)
    rows = read_csv(tmp_path / "training.csv")
    assert all(r["steps"] == "1" for r in rows)


def test_dqn_same_seed_is_bit_identical(tmp_path):
    cfg = tiny_config(episodes=6)
    a = dqn.train(make_toy(noise=0.01), cfg, tmp_path / "a")
    b = dqn.train(make_toy(noise=0.01), cfg, tmp_path / "b")

    def rows(p):
        with open(p / "training.csv") as f:
            return [{k: v for k, v in r.items() if k != "wall_time"} for r in csv.DictReader(f)]

    assert rows(tmp_path / "a") == rows(tmp_path / "b")
    sa = torch.load(tmp_path / "a" / "agent.pt", weights_only=True)["q_state_dict"]
    sb = torch.load(tmp_path / "b" / "agent.pt", weights_only=True)["q_state_dict"]
    assert sa.keys() == sb.keys()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert (tmp_path / "a" / "best_params.json").read_text() == \
        (tmp_path / "b" / "best_params.json").read_text()
    c = dqn.train(make_toy(noise=0.01), tiny_config(episodes=6, seed=4), tmp_path / "c")
    sc = torch.load(tmp_path / "c" / "agent.pt", weights_only=True)["q_state_dict"]
    assert not all(torch.equal(sa[k], sc[k]) for k in sa)
    assert a.episode_returns == b.episode_returns


@pytest.mark.slow
def test_dqn_paper_budget_improves_on_initial(tmp_path):
    """The paper's protocol (60 episodes x 30 actions) on the toy env."""
    t0 = time.perf_counter()
    res = dqn.train(make_toy(), dqn.DQNConfig(episodes=60, progress=False, seed=0), tmp_path)
    assert time.perf_counter() - t0 < 60
    assert res.total_steps == 1800
    r0, r_opt = toy_reward(INITIAL), toy_reward(OPTIMUM)
    best = res.best_params["reward"]
    assert best > r0 + 0.5 * (r_opt - r0), (best, r0, r_opt)
    # The agent learnt a policy, not only a record: started at its best parameters and
    # acting greedily (as in online adaptation) it stays near them for a whole episode.
    assert greedy_mean_reward(res.agent, res.best_params) > r0 + 0.5 * (r_opt - r0)


def test_load_agent_acts_greedily_and_online_update_learns(tmp_path):
    dqn.train(make_toy(), tiny_config(), tmp_path)
    agent = dqn.load_agent(tmp_path / "agent.pt")
    rng = np.random.default_rng(0)
    for _ in range(20):
        obs = np.concatenate([np.sort(rng.uniform(0, 60, 4)), rng.uniform(0, 60, 3),
                              rng.uniform(0, 0.5, 1)]).astype(np.float32)
        q = agent.q_values(obs)
        assert q.shape == (15,)
        assert agent.act(obs) == int(np.argmax(q))
        assert agent.act(obs, epsilon=0.0) == int(np.argmax(q))
    # The loaded net is the trained one.
    saved = torch.load(tmp_path / "agent.pt", weights_only=True)["q_state_dict"]
    assert all(torch.equal(v, agent.q.state_dict()[k]) for k, v in saved.items())

    # Online learning: one continuous swim, greedy, an update per decision.
    online = dqn.load_agent(tmp_path / "agent.pt",
                            online=dqn.OnlineConfig(learning_starts=4, gradient_steps=2))
    before = {k: v.clone() for k, v in online.q.state_dict().items()}
    env = make_toy()()
    obs, _ = env.reset(seed=0)
    losses = []
    for _ in range(10):
        a = online.act(obs)
        next_obs, r, term, _, _ = env.step(a)
        losses.append(online.observe(obs, a, r, next_obs, term))
        obs = next_obs
    assert losses[:3] == [None] * 3 and all(l is not None for l in losses[3:])
    assert online.online_updates == 2 * 7
    after = online.q.state_dict()
    assert any(not torch.equal(before[k], after[k]) for k in before)
    # update(transition) is the same entry point.
    n = online.online_updates
    online.update(dqn.Transition(obs, 14, -1.0, obs, False))
    assert online.online_updates == n + 2
    # A frozen agent (never observes) keeps its weights.
    frozen = dqn.load_agent(tmp_path / "agent.pt")
    obs, _ = env.reset(seed=0)
    for _ in range(10):
        obs, *_ = env.step(frozen.act(obs))
    assert all(torch.equal(saved[k], frozen.q.state_dict()[k]) for k in saved)
    # Saving after online learning round-trips the new weights and online settings.
    online.save(tmp_path / "adapted.pt")
    again = dqn.load_agent(tmp_path / "adapted.pt", online=True)
    assert again.online is not None and again.online.learning_starts == 4
    assert all(torch.equal(v, again.q.state_dict()[k]) for k, v in online.q.state_dict().items())


def test_epsilon_schedule_and_config_roundtrip():
    cfg = dqn.DQNConfig()
    assert dqn.epsilon_at(cfg, 0) == dqn.epsilon_at(cfg, 10_000) == 0.1
    cfg = dqn.DQNConfig(epsilon_start=1.0, exploration_fraction=0.5, episodes=10)
    assert dqn.epsilon_at(cfg, 0) == 1.0
    assert dqn.epsilon_at(cfg, 75) == pytest.approx(0.55)
    assert dqn.epsilon_at(cfg, 1000) == pytest.approx(0.1)
    assert dqn.DQNConfig.from_dict(cfg.to_dict()) == cfg
    net = dqn.QNetwork()
    assert sum(isinstance(m, torch.nn.Linear) for m in net.modules()) == 6


def test_plot_training_curve(tmp_path):
    dqn.train(make_toy(), tiny_config(plot=False), tmp_path)
    png = dqn.plot_training_curve(tmp_path / "training.csv", tmp_path / "curve.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_help(capsys):
    with pytest.raises(SystemExit) as e:
        dqn.main(["--help"])
    assert e.value.code == 0
    assert "--episodes" in capsys.readouterr().out


# ------------------------------------------------------------------------------ PSO
@pytest.mark.parametrize("method", ["sort", "project"])
def test_pso_respects_constraints_and_budget(method):
    calls = []

    def objective(p):
        assert p.shape == (7,)
        calls.append(p.copy())
        return toy_reward(p)

    res = pso.optimize(objective, budget=137, seed=1, n_particles=10, repair_method=method)
    assert len(calls) == res.n_evals == len(res.history) == 137
    assert all(pso.is_feasible(p) for p in calls)
    assert pso.is_feasible(res.best_params)
    np.testing.assert_array_equal(calls[0], INITIAL)
    assert res.initial_value == toy_reward(INITIAL)
    assert res.best_value == max(toy_reward(p) for p in calls)
    bests = [h["best_value"] for h in res.history]
    assert bests == sorted(bests)
    # Budget smaller than the swarm.
    calls.clear()
    assert pso.optimize(objective, budget=3, seed=1, n_particles=10).n_evals == 3 == len(calls)


def test_repair():
    x = np.array([70.0, 20.0, -5.0, 30.0, 61.0, -1.0, 10.0])
    np.testing.assert_array_equal(pso.repair(x, "sort"), [0, 20, 30, 60, 60, 0, 10])
    np.testing.assert_allclose(pso.repair(x, "project"), [28.333333333333332] * 3 + [30, 60, 0, 10])
    feasible = np.array([1.0, 2.0, 2.0, 50.0, 0.0, 60.0, 3.0])
    for m in ("sort", "project"):
        np.testing.assert_array_equal(pso.repair(feasible, m), feasible)
    with pytest.raises(ValueError):
        pso.repair(x, "clip")
    rng = np.random.default_rng(0)
    for _ in range(200):
        y = rng.uniform(-30, 90, 7)
        for m in ("sort", "project"):
            assert pso.is_feasible(pso.repair(y, m))


def test_pso_deterministic_and_improves(tmp_path):
    a = pso.optimize(toy_reward, budget=300, seed=7)
    b = pso.optimize(toy_reward, budget=300, seed=7)
    c = pso.optimize(toy_reward, budget=300, seed=8)
    np.testing.assert_array_equal(a.best_params, b.best_params)
    assert [h["params"] for h in a.history] == [h["params"] for h in b.history]
    assert [h["params"] for h in a.history] != [h["params"] for h in c.history]
    r0, r_opt = toy_reward(INITIAL), toy_reward(OPTIMUM)
    assert a.best_value > r0 + 0.9 * (r_opt - r0)
    np.testing.assert_allclose(a.best_params, OPTIMUM, atol=5.0)
    path = pso.write_history_csv(a, tmp_path / "pso.csv")
    rows = read_csv(path)
    assert len(rows) == 300 and list(rows[0])[:5] == ["eval", "iteration", "particle", "value", "best_value"]
    assert float(rows[-1]["best_value"]) == a.best_value
    d = a.best_params_dict()
    assert d["reward"] == a.best_value and len(d["amplitudes_deg"]) == 4


def test_pso_nonfinite_objective_counts_as_worst():
    res = pso.optimize(lambda p: float("nan") if p[0] > 30 else -float(p[0]), budget=50, seed=0)
    assert np.isfinite(res.best_value) and res.best_params[0] <= 30
