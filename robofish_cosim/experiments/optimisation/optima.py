"""The DQN, PSO, CMA-ES and TPE optima of a model configuration, re-measured in steady swimming
(studies/results.py writes docs/results.md and docs/data/results_seeds.csv with it: optima_report.py,
seed_csv.py).

    from robofish_cosim.experiments.optimisation.optima import configuration, optimum_of
    row = optimum_of(configuration("standard"), "pso", seed=0)     # a plain, JSON-able dict

A *model configuration* (`ModelConfiguration`, `CONFIGURATIONS`) is what the optimisers
swim in, a named model configuration of cosim/configurations.py with, optionally, other
joints: `paper` (cosim's `paper`: the kinematic paper reproduction, ideal joints that
follow the N-CPG whatever the torque; RoboFish/PikeNCPG-paper-v0), `ideal`, `standard`,
`high_torque` (the `paper` pike, torque-driven behind four servos of that preset of
cosim/servo_system.py), `bounded` (cosim's `bounded`: bounded coefficients, unsteady
fin, standard servo; RoboFish/PikeNCPG-bounded-v0) and `bounded_high_torque` (the same with
the high-torque servo, one that can sustain the paper's gait); or a scenario file whose system, parameters
(a recalibrated pike, a servo table) and comm step are used and whose disturbances are
refused (a steady swim has none).  The env builds each one's system
(`ModelConfiguration.env_kwargs`), and so does the steady swim, through the same env.

Each optimises in its env's protocol and reward: the paper's (snapshot resets, eq. 14) for
the configurations on the `paper` pike, the robot's (only the CPG parameters are reset) and
the sustained reward for `bounded` and `bounded_high_torque` (envs/pike_ncpg.py).

`optimum_of(configuration, method, seed, budget)` is one independent job (a plain
function of its arguments, nothing shared), so that the seeds and configurations can be
mapped over workers.  Its figures come from `steady_figures`: a fresh swim of the final
parameters from rest, `SETTLE_PERIODS` settled and `MEASURE_PERIODS` measured, never a
reading taken during the optimisation.

Figures (`steady_figures`, `METRIC_KEYS`) are the summaries' metrics
(task/metrics.py through `PikeSystem.window_metrics`, via `steady.steady_window`,
the steady swim of `robofish train` / `optimize`; keys of docs/scenarios.md): net speed,
head yaw amplitude, Strouhal number, tail excursion, mean positive / dissipated /
electrical power from the FMUs' running integrals, the two costs of transport and the
servos' saturation fraction, one definition each.  Two figures are this module's own: the
reached joint amplitudes (half the peak-to-peak `pike.joint_angle`) and the winding's
equilibrium thermal load, the mean over the measured periods of the servo's heating term q =
P_cu / P_cont (task.metrics.thermal_equilibrium, from Servo.fmu's exact step of dL/dt = (q - L)
/ T_th, the servo's doc.md; the sustained reward's L_eq): above `derate_start`, 0.9, the
torque limit starts to fall after minutes of swimming, although a 20-period swim from a cold
servo never sees it.  The long swim (`long_swim`)
measures the last `LONG_MEASURE_PERIODS` (a minute) of `LONG_SWIM_PERIODS` (20 minutes) from
rest; `sustained_verdict` holds it against issue 21's bar and `constraints.bound_reasons` says
why an optimum sits on a constraint.
"""
from __future__ import annotations

import csv
import math
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping, Sequence

import numpy as np

from ...cosim.configurations import BOUNDED, BOUNDED_COEFFICIENTS, PAPER
from ...cosim.configurations import configuration as model_configuration
from ...envs import ENV_ID_DEFAULT, ENV_ID_PAPER
from ...errors import InputError
from ...task.paper import JOINTS, PAPER_AMPLITUDES_DEG, PAPER_PHASE_LAGS_DEG

METHODS = ("dqn", "pso", "cmaes", "tpe")
METHOD_LABELS = {"dqn": "DQN", "pso": "PSO", "cmaes": "CMA-ES", "tpe": "TPE"}
SETTLE_PERIODS = 20
MEASURE_PERIODS = 1
#: The length of the long swim of a servo configuration: 20 min, about three thermal time
#: constants of today's windings (390 s), by when the torque limits have settled.
LONG_SWIM_PERIODS = 1200
#: Its measured window: the last minute (60 periods at 1 Hz), so that the saturation and the
#: speed are those of a minute, not of one period.
LONG_MEASURE_PERIODS = 60
#: The figures of the long swim, in the result's "long" entry and the CSV's long_* columns.
LONG_KEYS = ("mean_u", "net_speed", "v_range", "head_yaw_amplitude_deg", "strouhal_number", "mean_electrical_power",
             "cost_of_transport_electrical", "mean_positive_power", "saturation_fraction", "thermal_load",
             "thermal_equilibrium", "joint_amplitude_deg", "reward")
#: Issue 21's bar for an optimum in the default configuration: its net speed over the last
#: minute of the long swim at least this much above the paper gait's, ...
SUSTAINED_GAIN_MIN = 0.15
#: ... with no servo at its torque limit more than this fraction of that minute.
SUSTAINED_SATURATION_MAX = 0.20
#: The paper's budget: 60 episodes x 30 actions; PSO gets as many objective calls.
PAPER_EPISODES = 60
PAPER_EPISODE_STEPS = 30


@dataclass(frozen=True)
class ModelConfiguration:
    """What the optimisers swim in (module docstring): a named model configuration of
    cosim/configurations.py (`model`: the pike's coefficients, fin model and joints) with
    `servo` in place of its joints (None: the model's own; a preset name or a Servo.fmu
    table), or a scenario file (`scenario`: its system, parameters and comm step)."""

    name: str
    description: str
    model: str = PAPER
    servo: str | Mapping[str, Any] | None = None
    scenario: str | None = None
    env_id: str = ENV_ID_PAPER

    def env_kwargs(self) -> dict[str, Any]:
        """The env's keyword arguments that give it this configuration's system."""
        if self.scenario is not None:
            return {"scenario": self.scenario}
        kw: dict[str, Any] = {} if self.model == PAPER else {"configuration": self.model}
        if self.servo is not None:
            kw["servo"] = self.servo if isinstance(self.servo, str) else dict(self.servo)
        return kw

    def steady_scenario(self):
        """The scenario of this configuration's system, as the env builds it (None: the
        paper's kinematic system)."""
        from ...envs import PikeNCPGEnv
        return PikeNCPGEnv(**self.env_kwargs()).system_scenario()

    @property
    def has_servo(self) -> bool:
        sc = self.steady_scenario()
        return sc is not None and "servo" in sc.system.names


def _servo_configuration(preset: str, servo: str) -> ModelConfiguration:
    return ModelConfiguration(preset, f"the `{PAPER}` configuration's pike (its calibrated defaults, quasi-steady fin), "
                              f"torque-driven behind four {servo}", model=PAPER, servo=preset)


CONFIGURATIONS: Mapping[str, ModelConfiguration] = MappingProxyType({
    PAPER: ModelConfiguration(PAPER, model_configuration(PAPER).description, model=PAPER),
    "ideal": _servo_configuration("ideal", "'ideal' servos (a stiff loop without limits; reproduces the kinematic "
                                  "joints)"),
    "standard": _servo_configuration("standard", "'standard' servos (Dynamixel MX-64: 6.0 N m stall, 63 rev/min)"),
    "high_torque": _servo_configuration("high_torque", "'high_torque' servos (Dynamixel MX-106: 8.4 N m stall, "
                                        "45 rev/min)"),
    BOUNDED: ModelConfiguration(BOUNDED, model_configuration(BOUNDED).description
                                + f" (ct = {BOUNDED_COEFFICIENTS['ct']:g}, fin_cd90 = {BOUNDED_COEFFICIENTS['fin_cd90']:g}; "
                                "four 'standard' servos, Dynamixel MX-64: 6.0 N m stall, 63 rev/min)", model=BOUNDED,
                                env_id=ENV_ID_DEFAULT),
    "bounded_high_torque": ModelConfiguration("bounded_high_torque", f"the `{BOUNDED}` configuration with four "
                                              "'high_torque' servos (Dynamixel MX-106: 8.4 N m stall, 45 rev/min)",
                                              model=BOUNDED, servo="high_torque", env_id=ENV_ID_DEFAULT),
})
DEFAULT_CONFIGURATIONS = (PAPER, "ideal", "standard", "high_torque", BOUNDED)


def configuration(spec: str | ModelConfiguration) -> ModelConfiguration:
    """A named configuration (`CONFIGURATIONS`) or a scenario file (a path ending in .toml)."""
    if isinstance(spec, ModelConfiguration):
        return spec
    if spec in CONFIGURATIONS:
        return CONFIGURATIONS[spec]
    if str(spec).endswith(".toml"):
        from ...scenario import load_scenario
        sc = load_scenario(spec)  # a ScenarioError names the file, key and value
        if sc.disturbances.items:
            raise InputError(f"configuration {spec}: expected a scenario without disturbances "
                             f"(a steady swim), found {len(sc.disturbances.items)}")
        return ModelConfiguration(sc.name, sc.description or f"scenario {spec}", scenario=str(spec))
    raise InputError(f"configuration {spec!r}: expected one of {', '.join(CONFIGURATIONS)} or a scenario file (.toml)")


# ---------------------------------------------------------------------- steady swim

#: The figures of a steady swim taken from the summaries' metrics (task/metrics.py, keys of
#: docs/scenarios.md), one definition each.
METRIC_KEYS = ("reward", "mean_u", "v_range", "net_speed", "head_yaw_amplitude_deg", "strouhal_number",
               "tail_excursion_body_lengths", "mean_positive_power", "mean_dissipated_power", "mean_electrical_power",
               "cost_of_transport_mechanical", "cost_of_transport_electrical", "saturation_fraction")


def steady_figures(config: ModelConfiguration, amplitudes_deg: Sequence[float], phase_lags_deg: Sequence[float],
                   settle_periods: int = SETTLE_PERIODS, measure_periods: int = MEASURE_PERIODS) -> dict[str, Any]:
    """The figures of one parameter set in a fresh steady swim (`steady.steady_window`,
    `measure_periods` measured after `settle_periods`): the `METRIC_KEYS` of its window
    metrics (None where the configuration has no servo), the reached joint amplitudes and,
    with servos, the winding's thermal load at the end and at equilibrium
    (task.metrics.thermal_equilibrium: the mean copper loss over the continuous-torque loss)."""
    from .steady import steady_window
    s = steady_window(amplitudes_deg, phase_lags_deg, config.env_kwargs(), settle_periods=settle_periods,
                      measure_periods=measure_periods)
    w = s.window
    angles = np.column_stack([w.signal(f"pike.joint_angle[{i}]")[1:] for i in range(1, JOINTS + 1)])
    return {"amplitudes_deg": [float(a) for a in amplitudes_deg], "phase_lags_deg": [float(p) for p in phase_lags_deg],
            **{k: s.metrics.get(k) for k in METRIC_KEYS},
            "joint_amplitude_deg": [float(x) for x in np.degrees(0.5 * np.ptp(angles, axis=0))],
            "thermal_equilibrium": s.metrics.get("thermal_equilibrium"), "thermal_load": s.metrics.get("thermal_load")}


def long_swim(config: ModelConfiguration, amplitudes_deg, phase_lags_deg) -> dict[str, Any] | None:
    """`LONG_KEYS` of `steady_figures` over the last `LONG_MEASURE_PERIODS` of a swim of
    `LONG_SWIM_PERIODS` periods from rest (None without servos: nothing in the kinematic
    model changes after the 20 periods of the steady swim)."""
    if not config.has_servo:
        return None
    f = steady_figures(config, amplitudes_deg, phase_lags_deg, settle_periods=LONG_SWIM_PERIODS - LONG_MEASURE_PERIODS,
                       measure_periods=LONG_MEASURE_PERIODS)
    return {k: f[k] for k in LONG_KEYS}


def sustained_verdict(row: Mapping[str, Any], initial: Mapping[str, Any] | None) -> dict[str, Any] | None:
    """Issue 21's bar for an optimum `row` against the paper gait's row `initial` of the same
    configuration, from their long swims: `gain` (net speed over the last minute / the paper
    gait's - 1), `max_saturation` (the most saturated servo's fraction of that minute) and
    `passes` (gain >= SUSTAINED_GAIN_MIN and max_saturation <= SUSTAINED_SATURATION_MAX).
    None without long swims."""
    g, g0 = row.get("long"), (initial or {}).get("long")
    if not g or not g0 or g0.get("net_speed") is None or g.get("net_speed") is None or g0["net_speed"] <= 1e-9:
        return None
    gain = g["net_speed"] / g0["net_speed"] - 1.0
    sat = max(g["saturation_fraction"]) if g.get("saturation_fraction") else 0.0
    return {"gain": float(gain), "max_saturation": float(sat),
            "passes": bool(gain >= SUSTAINED_GAIN_MIN and sat <= SUSTAINED_SATURATION_MAX)}


# ---------------------------------------------------------------------- one job

@dataclass(frozen=True)
class Budget:
    """DQN: `episodes` x `episode_steps` env steps; PSO, CMA-ES and TPE: as many objective calls."""

    episodes: int = PAPER_EPISODES
    episode_steps: int = PAPER_EPISODE_STEPS

    @property
    def evaluations(self) -> int:
        return self.episodes * self.episode_steps


def optimum_job(job: tuple) -> dict[str, Any]:
    """`optimum_of(config, method, seed, budget[, out_dir])` for job = (config, method, seed,
    budget[, out_dir]): the unit studies/results.py maps over the execution layer's workers
    (experiments/execution/executor.py); `out_dir` keeps a DQN job's files (the shipped agent's)."""
    config, method, seed, budget, *out_dir = job
    return optimum_of(config, method, seed, budget, out_dir[0] if out_dir else None)


def optimum_of(config: ModelConfiguration | str, method: str, seed: int, budget: Budget = Budget(),
               out_dir: str | Path | None = None) -> dict[str, Any]:
    """One optimisation (`method` of METHODS, `seed`) in `config` and the steady figures
    of its optimum; a plain dict (JSON-able).  `curve`: the best reward found so far
    after each `budget.episode_steps` evaluations.  DQN's files go to `out_dir` (default: a
    temporary folder)."""
    import gymnasium as gym
    config = configuration(config)
    if method not in METHODS:
        raise InputError(f"method {method!r}: expected one of {', '.join(METHODS)}")
    t0 = time.perf_counter()
    if method == "dqn":
        from agents.dqn import DQNConfig, make_env_fn, train
        cfg = DQNConfig(episodes=budget.episodes, max_episode_steps=budget.episode_steps, seed=seed, progress=False)
        with tempfile.TemporaryDirectory() as tmp:
            res = train(make_env_fn(config.env_id, **config.env_kwargs()), cfg, out_dir or tmp)
            with open(res.files["csv"], newline="") as f:
                curve = [float(r["best_reward"]) for r in csv.DictReader(f)]
        best, evaluations = res.best_params, res.total_steps
    else:
        from .optimize import pso_objective, run_optimizer
        env = gym.make(config.env_id, **config.env_kwargs()).unwrapped
        try:
            pr = run_optimizer(method, pso_objective(env), budget.evaluations, seed)
        finally:
            env.close()
        best, evaluations = pr.best_params_dict(), pr.n_evals
        k = budget.episode_steps
        curve = [float(pr.history[min(j + k, evaluations) - 1]["best_value"]) for j in range(0, evaluations, k)]
    wall = time.perf_counter() - t0
    figures = steady_figures(config, best["amplitudes_deg"], best["phase_lags_deg"])
    figures["long"] = long_swim(config, best["amplitudes_deg"], best["phase_lags_deg"])
    return {"configuration": config.name, "method": method, "seed": int(seed), "evaluations": int(evaluations),
            "search_reward": float(best["reward"]), "wall_time": wall, "curve": curve,
            "gain_last_third": last_third_gain(curve), **figures}


def last_third_gain(curve: Sequence[float]) -> float:
    """How much the best reward rose over the last third of the budget (0: flat)."""
    if len(curve) < 2:
        return float("nan")
    i = max(int(math.ceil(2 * len(curve) / 3)) - 1, 0)
    return float(curve[-1] - curve[i])



def initial_row(config: ModelConfiguration | str) -> dict[str, Any]:
    """The paper's initial parameters in `config` (no optimisation)."""
    config = configuration(config)
    return {"configuration": config.name, "method": "initial", "seed": None, "evaluations": 0,
            "search_reward": None, "wall_time": 0.0, "curve": [], "gain_last_third": None,
            **steady_figures(config, PAPER_AMPLITUDES_DEG, PAPER_PHASE_LAGS_DEG),
            "long": long_swim(config, PAPER_AMPLITUDES_DEG, PAPER_PHASE_LAGS_DEG)}


__all__ = ["Budget", "CONFIGURATIONS", "DEFAULT_CONFIGURATIONS", "ModelConfiguration", "configuration",
           "sustained_verdict", "initial_row", "long_swim", "optimum_of", "steady_figures"]
