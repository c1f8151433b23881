"""What the env pays for a measured window and the best it keeps: its reward (the named
reward and its weights), a step's, the record of the best parameters, and `evaluate` (a
parameter set's reward, the optimisers' objective)."""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from ..task.objective import feasible, named_reward, sustained_penalty


class EnvScoring:
    """The env's rewards and its best record (the class docstring of `PikeNCPGEnv`: Reward,
    Reset).

    A mixin of `PikeNCPGEnv` (envs/pike_ncpg.py): its methods use the env's attributes,
    set in `PikeNCPGEnv.__init__`.
    """

    def _record_best(self, metrics: dict[str, float], obs: np.ndarray) -> None:
        if self.best_params is not None and metrics["reward"] <= self.best_params["reward"]:
            return
        self.best_params = {"amplitudes_deg": self.amplitudes.tolist(), "phase_lags_deg": self.phase_lags.tolist(),
                            "reward": metrics["reward"], "mean_u": metrics["mean_u"], "v_range": metrics["v_range"]}
        if self._best_snapshot is not None:
            self._best_snapshot.free()
            self._best_snapshot = None
        if self.protocol == "paper":  # the robot's reset restores parameters, never a state
            self._best_snapshot = self._system.snapshot()
        self._best_obs = obs.copy()
        self._best_metrics = dict(metrics)

    def _forget_best(self) -> None:
        if self._best_snapshot is not None:
            self._best_snapshot.free()
        self._best_snapshot = None
        self._best_obs = None
        self._best_metrics: dict[str, Any] = {}
        self.best_params = None

    def evaluate(self, amplitudes_deg: Sequence[float], phase_lags_deg: Sequence[float],
                 settle_periods: float | None = None) -> tuple[float, dict[str, float]]:
        """Reward of one parameter set, measured as a step measures it (the objective of
        PSO, CMA-ES and TPE).  Protocol "paper": from the steady swim at the initial
        parameters, the episode state kept (a snapshot restored before and after).
        Protocol "robot": the robot swims on from where it is, heat included, and keeps
        swimming the evaluated parameters (they become the env's)."""
        if self._system is None:
            self._build()
        if not feasible(amplitudes_deg, phase_lags_deg):
            raise ValueError(f"{list(amplitudes_deg)}, {list(phase_lags_deg)}: expected values in [0, 60] deg, "
                             "amplitudes non-decreasing")
        if self.protocol == "robot":
            self._obs, metrics = self._swim_parameters(amplitudes_deg, phase_lags_deg, settle_periods)
            return float(self.step_reward(metrics)[0]), metrics
        keep = self._system.snapshot()
        saved = self.amplitudes, self.phase_lags
        try:
            self._system.restore(self._initial[0])
            _, metrics = self._swim_parameters(amplitudes_deg, phase_lags_deg, settle_periods)
            reward, _ = self.step_reward(metrics)
        finally:
            self.amplitudes, self.phase_lags = saved
            self._system.restore(keep)
            keep.free()
        return float(reward), metrics

    def _swim_parameters(self, amplitudes_deg, phase_lags_deg, settle_periods: float | None):
        """Swim these CPG parameters from the current state and measure them as a step does,
        settling `settle_periods` (None: the env's): the observation and the window's metrics."""
        self.amplitudes, self.phase_lags = np.array(amplitudes_deg, float), np.array(phase_lags_deg, float)
        self._system.set_cpg(amplitudes_deg=self.amplitudes, phase_lags_deg=self.phase_lags)
        old = self.settle_periods
        if settle_periods is not None:
            self.settle_periods = float(settle_periods)
        try:
            return self._measure()
        finally:
            self.settle_periods = old

    def window_reward(self, metrics: Mapping[str, Any]) -> float:
        """This env's reward (its `reward` name and weights) of a measured window's metrics
        (keys of `info`: mean_u, v_range, net_speed, head_yaw_amplitude_deg, and
        mean_electrical_power or mean_positive_power), before the negative-speed penalty."""
        power = metrics.get("mean_electrical_power", metrics["mean_positive_power"])
        penalty = 0.0
        if self.reward == "sustained":
            margin = self.thermal_margin
            if margin is None:
                margin = self._servo_constants[1] if self._servo_constants is not None else 0.0
            penalty = sustained_penalty(metrics.get("thermal_equilibrium"), metrics.get("saturation_fraction"),
                                        self.thermal_weight, margin, self.saturation_weight, self.saturation_limit)
        return named_reward(self.reward, metrics["mean_u"], metrics["v_range"], metrics["net_speed"],
                            float(np.radians(metrics["head_yaw_amplitude_deg"])), power, self.reward_a, self.reward_b,
                            self.yaw_weight, self.power_weight, penalty)

    def use_servo_constants(self, constants: tuple[list[float], float] | None) -> None:
        """The servos' (thermal time constants, derate_start) of a system built outside this
        env (a steady swim of its settings), for `window_reward`'s sustained reward."""
        self._servo_constants = constants

    def step_reward(self, metrics: Mapping[str, Any]) -> tuple[float, bool]:
        """What a step pays for a measured window: (`window_reward`, False), or
        (negative_speed_penalty, True) on a negative mean u (the episode ends)."""
        if metrics["mean_u"] < 0:
            return self.negative_speed_penalty, True
        return float(self.window_reward(metrics)), False
