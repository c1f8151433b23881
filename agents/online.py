"""Learning while swimming: the trained DQN agent keeps learning (`OnlineDQNAgent`) and the
paper's reset-to-best carried into one continuous swim (`BestRecord`).

Online Q-learning
=================
``agent = load_agent("agent.pt", online=OnlineConfig(...))``; then, once per decision:
``a = agent.act(obs)`` (greedy), apply it, and ``agent.observe(obs, a, r, next_obs,
terminated)``: the transition goes to the agent's own small replay buffer, then
``OnlineConfig.gradient_steps`` TD updates follow, with an optimiser and learning rate
of their own.  A *frozen* agent is the same object on which ``observe`` is never called.

Reset-to-best
=============
In training the env resets every episode to the best parameters recorded so far (paper
section 4).  A swimming fish has no episodes, so the controller
(`robofish_cosim.experiments.single_run.controllers.AgentController`) does the same inside the swim: when the
reward just measured falls more than `margin` below the best reward on record, the next
decision sends the CPG back to the recorded best parameters instead of applying the
agent's action.  It is not an action of the agent and not exploration: the agent's
actions stay greedy, the revert only undoes a move that made things worse.

Two changes make the record fit a world that changes under the fish:

- a parameter set measured again replaces its old value, so a record made before a
  disturbance is corrected the first time it is measured under the new condition (a
  stale high record would otherwise pull the fish back for ever);
- a measurement stays on record `memory` decisions only.

docs/adaptation.md measures both parts, alone and together.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple, Sequence

import numpy as np

from .checkpoint import agent_from, read_checkpoint
from .dqn import DQNAgent, ReplayBuffer, adam


@dataclass
class OnlineConfig:
    """Settings of online learning: one continuous swim, no episodes, greedy actions.

    Kept apart from the training settings: after a disturbance the best action values
    change, so the buffer only holds recent experience (it forgets the pre-disturbance
    world) and each expensive real transition is replayed several times.  The defaults
    are the ones measured in docs/adaptation.md (the plain alternative -- all layers,
    the training gamma, lr 5e-4 -- did not beat the frozen agent there):

    * ``trainable = "head"``: only the output layer learns.  An update of Q(s, a) then
      leaves the values of every other action untouched, so actions not tried under the
      new condition keep their (optimistic, pre-disturbance) values and the greedy agent
      tries them in turn; updating all layers drags every action's value down together
      and the greedy action never changes.
    * ``gamma = 0``: the online target is the reward the action led to, so a tried
      action's value drops to what it really paid at once instead of bootstrapping from
      stale pre-disturbance values for tens of updates.
    """

    learning_rate: float = 2e-3
    """Adam learning rate of the online updates (a fresh optimiser over the trainable part)."""
    buffer_size: int = 200
    """Online replay capacity: the last 200 decisions (600 periods at every = 3) only."""
    batch_size: int = 32
    """Minibatch size (a batch may repeat transitions while the buffer is small)."""
    learning_starts: int = 8
    """Transitions to collect before the first online update."""
    gradient_steps: int = 4
    """Gradient steps per observed transition."""
    tau: float = 0.05
    """Soft (Polyak) target update after every online gradient step."""
    gamma: float | None = 0.0
    """Discount of the online target; None = the training gamma."""
    trainable: str = "head"
    """What the online updates change: "all" layers, or the output "head" only (the last nn.Linear)."""
    seed: int = 0
    """Seeds the minibatch sampling of the online buffer."""


class Transition(NamedTuple):
    """One decision: raw (un-normalised) observations, the reward as the env gave it."""

    obs: np.ndarray
    action: int
    reward: float
    next_obs: np.ndarray
    terminated: bool


class OnlineDQNAgent(DQNAgent):
    """A DQN agent that can keep learning online (module doc): `enable_online`, then
    `observe` (or `update`) once per decision.  Acts and saves as a `DQNAgent`; its
    checkpoint also holds the online settings."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.online: OnlineConfig | None = None
        self.online_buffer: ReplayBuffer | None = None
        self.online_optimizer = None
        self.online_rng: np.random.Generator | None = None
        self.online_updates = 0

    def enable_online(self, online: OnlineConfig | None = None) -> "OnlineDQNAgent":
        """Prepare online learning: own buffer, own Adam optimiser, own RNG."""
        self.online = online or OnlineConfig()
        if self.online.trainable not in ("all", "head"):
            raise ValueError(f"OnlineConfig.trainable = {self.online.trainable!r}: expected 'all' or 'head'")
        self.online_buffer = ReplayBuffer(self.online.buffer_size, len(self.obs_scale))
        params = self.q.net[-1].parameters() if self.online.trainable == "head" else self.q.parameters()
        self.online_optimizer = adam(params, self.online.learning_rate)
        self.online_rng = np.random.default_rng(self.online.seed)
        self.online_updates = 0
        return self

    def update(self, transition: Transition | Sequence) -> float | None:
        """Online learning step: store ``transition`` (obs, action, reward, next_obs,
        terminated; raw values as the env gives them), then, once the buffer holds
        ``OnlineConfig.learning_starts`` transitions, do ``gradient_steps`` TD updates
        with the online optimiser and a soft target update after each (the default
        online settings if `enable_online` was not called).
        Returns the mean loss, or None if no update was done yet."""
        if self.online is None:
            self.enable_online()
        obs, action, reward, next_obs, terminated = transition
        assert self.online_buffer is not None and self.online is not None
        self.online_buffer.add(self.normalize(obs), int(action),
                               float(reward) * self.config.reward_scale,
                               self.normalize(next_obs), bool(terminated))
        if len(self.online_buffer) < self.online.learning_starts:
            return None
        gamma = self.config.gamma if self.online.gamma is None else self.online.gamma
        losses = []
        for _ in range(self.online.gradient_steps):
            batch = self.online_buffer.sample(self.online.batch_size, self.online_rng)
            losses.append(self.gradient_step(batch, self.online_optimizer, gamma))
            self.update_target(self.online.tau)
            self.online_updates += 1
        return float(np.mean(losses))

    def observe(self, obs, action: int, reward: float, next_obs,
                terminated: bool = False) -> float | None:
        """Same as ``update(Transition(obs, action, reward, next_obs, terminated))``."""
        return self.update(Transition(obs, action, reward, next_obs, terminated))

    def checkpoint(self) -> dict[str, Any]:
        """The `DQNAgent` checkpoint plus the online settings (None if not enabled) and
        the number of online updates done."""
        return dict(super().checkpoint(), online=dataclasses.asdict(self.online) if self.online else None,
                    online_updates=self.online_updates)


def load_agent(path: str | Path, online: OnlineConfig | bool | None = None) -> OnlineDQNAgent:
    """Load ``agent.pt`` as an `OnlineDQNAgent`. ``online``: an OnlineConfig (or True for
    the settings stored in the file, if it has any, else the defaults) to learn online;
    None/False = act only (``update`` still works and then enables the default settings).
    AgentFileError if the file is not an agent (`agents.checkpoint`)."""
    ckpt = read_checkpoint(path)
    with agent_from(path):
        agent = OnlineDQNAgent.from_checkpoint(ckpt)
        if online is True:
            online = OnlineConfig(**ckpt["online"]) if ckpt.get("online") else OnlineConfig()
    if isinstance(online, OnlineConfig):
        agent.enable_online(online)
    return agent


Params = tuple[float, ...]  # 4 amplitudes then 3 phase lags, deg


@dataclass
class RevertSettings:
    """Reset-to-best in a continuous swim (the defaults are measured in docs/adaptation.md)."""

    enabled: bool = True
    """Revert at all (false: the agent's greedy action is always applied)."""
    margin: float = 1.0
    """Revert when the measured reward is more than this below the best on record."""
    memory: int = 30
    """Decisions a measurement stays on record (30 decisions = 90 periods at every = 3)."""


def params_key(amplitudes: Sequence[float], lags: Sequence[float]) -> Params:
    return tuple(float(a) for a in amplitudes) + tuple(float(p) for p in lags)


class BestRecord:
    """The best CPG parameters measured in the last `memory` decisions (module docstring)."""

    def __init__(self, settings: RevertSettings | None = None):
        self.settings = settings or RevertSettings()
        self.entries: dict[Params, tuple[float, int]] = {}  # params -> (latest reward, decision number)
        self.decision = 0

    def add(self, amplitudes: Sequence[float], lags: Sequence[float], reward: float) -> None:
        """Record the reward measured with these parameters (replacing an older value)."""
        self.decision += 1
        self.entries[params_key(amplitudes, lags)] = (float(reward), self.decision)
        oldest = self.decision - self.settings.memory
        for k in [k for k, (_, d) in self.entries.items() if d <= oldest]:
            del self.entries[k]

    def best(self) -> tuple[Params, float] | None:
        """(parameters, reward) of the best entry, or None before the first measurement."""
        if not self.entries:
            return None
        k = max(self.entries, key=lambda k: self.entries[k][0])
        return k, self.entries[k][0]

    def best_params(self) -> dict | None:
        """The best entry as {"amplitudes_deg", "phase_lags_deg", "reward"}."""
        b = self.best()
        if b is None:
            return None
        return {"amplitudes_deg": list(b[0][:4]), "phase_lags_deg": list(b[0][4:]), "reward": b[1]}

    def revert_target(self, amplitudes: Sequence[float], lags: Sequence[float],
                      reward: float) -> tuple[list[float], list[float]] | None:
        """(amplitudes, lags) to go back to after measuring `reward` with these parameters,
        or None to let the agent act."""
        b = self.best()
        if not self.settings.enabled or b is None:
            return None
        key, best_reward = b
        if key == params_key(amplitudes, lags) or reward >= best_reward - self.settings.margin:
            return None
        return list(key[:4]), list(key[4:])
