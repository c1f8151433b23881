"""N robotic pikes in one process: a `gymnasium.vector.VectorEnv` whose fish swim together,
their co-simulations stepped by one call of the compiled kernel per stretch."""
from __future__ import annotations

import os
from typing import Any, Sequence

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..cosim.batch import drive_together, project_fmus_only
from .pike_ncpg import PikeNCPGEnv

#: `max_episode_steps` of the registered ids (their `TimeLimit`)
MAX_EPISODE_STEPS = 30


class PikeNCPGVectorEnv(VectorEnv):
    """`num_envs` `PikeNCPGEnv`s made with the same arguments, stepped together.

    The same observations, rewards, terminations, truncations and infos as
    `gymnasium.vector.SyncVectorEnv` over `num_envs` envs of a registered id
    (`gymnasium.make(id)`: its `TimeLimit` of `max_episode_steps` included), seeded alike
    (`reset(seed=s)`: env i gets s + i), bit for bit: each env's step and reset are its
    own (`PikeNCPGEnv.step_requests`, `reset_requests`), only their swims are batched
    (cosim/batch.py: one kernel call for all fish whose stretch has no hook due, split over
    `threads` threads, each stepping its share of the fish in C without the GIL; the
    project's FMU instances share nothing).  Fish with a disturbance (a hook every step) or without the
    compiled kernel swim one after the other, with the same results.

    ## Spaces

    `single_observation_space`, `single_action_space`: the env's (its docstring);
    `observation_space`: `Box((num_envs, 8), float32)`; `action_space`:
    `MultiDiscrete([15] * num_envs)`.

    ## Autoreset

    `autoreset_mode` "NextStep" (Gymnasium's default): the step after an env's episode
    ended resets it (reward 0, not terminated, not truncated, the reset's observation
    and info); "Disabled": the caller resets (`reset(options={"reset_mask": mask})`).

    ## Arguments

    - `num_envs` (default 8), `max_episode_steps` (default 30, as the registered ids),
      `autoreset_mode`, `threads` (default None: the CPUs this process may use, at most
      `num_envs`, where every FMU is one the project built, else 1; 1 steps every fish on
      the calling thread; more for a user's FMU only where it is known to keep no global
      state);
    - any other keyword: `PikeNCPGEnv`'s (e.g. `configuration="bounded"`).
    """

    def __init__(self, num_envs: int = 8, max_episode_steps: int | None = MAX_EPISODE_STEPS,
                 autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP, threads: int | None = None,
                 **env_kwargs: Any):
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs = {num_envs!r}: expected a whole number >= 1")
        mode = AutoresetMode(autoreset_mode)
        if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.DISABLED):
            raise ValueError(f"autoreset_mode = {autoreset_mode!r}: expected 'NextStep' or 'Disabled'")
        if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
            raise ValueError(f"threads = {threads!r}: expected a whole number >= 1 (or None: decided per system)")
        self._threads = threads
        self.envs = [PikeNCPGEnv(**env_kwargs) for _ in range(num_envs)]
        self.num_envs = num_envs
        self.max_episode_steps = max_episode_steps
        first = self.envs[0]
        self.single_observation_space, self.single_action_space = first.observation_space, first.action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.metadata = {**first.metadata, "autoreset_mode": mode}
        self.render_mode = first.render_mode
        self.spec = None
        self._elapsed = np.zeros(num_envs, dtype=np.int64)
        self._autoreset = np.zeros(num_envs, dtype=np.bool_)

    @property
    def threads(self) -> int:
        """The threads the fish step on: `threads` as given, else (None) the CPUs this
        process may use where every FMU is one of the project's own (`batch.project_fmus_only`;
        decided once the systems are built), else 1."""
        if self._threads is not None:
            return min(self._threads, self.num_envs)
        systems = [env.system for env in self.envs]
        if any(s is None for s in systems) or not project_fmus_only(systems):
            return 1
        cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        return min(cpus, self.num_envs)

    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict | None = None):
        if seed is None:
            seeds: list[int | None] = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"reset(seed = {seed!r}): expected one seed per env ({self.num_envs})")
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is not None and not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_
                                     and mask.shape == (self.num_envs,) and mask.any()):
            raise ValueError(f"reset options['reset_mask'] = {mask!r}: expected a bool array of shape "
                             f"({self.num_envs},) with at least one True")
        which = range(self.num_envs) if mask is None else [i for i in range(self.num_envs) if mask[i]]
        results = drive_together([self.envs[i].reset_requests(seed=seeds[i], options=options or None)
                                  for i in which], self.threads)
        obs = getattr(self, "_obs", None)
        obs = np.zeros(self.observation_space.shape, self.observation_space.dtype) if obs is None else obs.copy()
        infos: dict[str, Any] = {}
        for i, (o, info) in zip(which, results):
            obs[i] = o
            self._elapsed[i] = 0
            self._autoreset[i] = False
            infos = self._add_info(infos, info, i)
        self._obs = obs
        return obs.copy(), infos

    def step(self, actions):
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,):
            raise ValueError(f"actions of shape {actions.shape}: expected ({self.num_envs},), one per env")
        resetting = self._autoreset.copy() if self.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP else \
            np.zeros(self.num_envs, dtype=np.bool_)
        results = drive_together([env.reset_requests() if resetting[i] else env.step_requests(actions[i].item())
                                  for i, env in enumerate(self.envs)], self.threads)
        obs = self._obs.copy()
        rewards = np.zeros(self.num_envs, dtype=np.float64)
        terminated = np.zeros(self.num_envs, dtype=np.bool_)
        truncated = np.zeros(self.num_envs, dtype=np.bool_)
        infos: dict[str, Any] = {}
        for i, res in enumerate(results):
            if resetting[i]:
                obs[i], info = res
                self._elapsed[i] = 0
            else:
                obs[i], rewards[i], terminated[i], truncated[i], info = res
                self._elapsed[i] += 1
                if self.max_episode_steps is not None and self._elapsed[i] >= self.max_episode_steps:
                    truncated[i] = True
            infos = self._add_info(infos, info, i)
        self._autoreset = terminated | truncated
        self._obs = obs
        return obs.copy(), rewards, terminated, truncated, infos

    def render(self) -> tuple:
        return tuple(env.render() for env in self.envs)

    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple:
        """Each env's `name` (called with the arguments where it is callable)."""
        out = []
        for env in self.envs:
            f = getattr(env, name)
            out.append(f(*args, **kwargs) if callable(f) else f)
        return tuple(out)

    def get_attr(self, name: str) -> tuple:
        return tuple(getattr(env, name) for env in self.envs)

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.envs:
            env.close()
