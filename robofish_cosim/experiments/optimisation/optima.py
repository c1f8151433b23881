"""The DQN, PSO, CMA-ES and TPE optima of a model configuration, re-measured in steady swimming
(studies/results.py writes docs/results.md and docs/data/results_seeds.csv with it).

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
(task/metrics.py through `PikeSystem.window_metrics`, via `optimisation.steady_window`,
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
rest; `sustained_verdict` holds it against issue 21's bar and `bound_reasons` says why an
optimum sits on a constraint.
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
from ...task.paper import JOINTS, MAX_DEG, PAPER_AMPLITUDES_DEG, PAPER_PHASE_LAGS_DEG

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
#: An amplitude at least this close to the 60 deg bound counts as on the bound.
BOUND_TOLERANCE_DEG = 0.5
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
    """The figures of one parameter set in a fresh steady swim (`optimisation.steady_window`,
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
    (experiments/batch/execution.py); `out_dir` keeps a DQN job's files (the shipped agent's)."""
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


def on_bound(amplitudes_deg: Sequence[float]) -> int:
    """How many amplitudes are on the 60 deg bound (within `BOUND_TOLERANCE_DEG`)."""
    return int(sum(a >= MAX_DEG - BOUND_TOLERANCE_DEG for a in amplitudes_deg))


def initial_row(config: ModelConfiguration | str) -> dict[str, Any]:
    """The paper's initial parameters in `config` (no optimisation)."""
    config = configuration(config)
    return {"configuration": config.name, "method": "initial", "seed": None, "evaluations": 0,
            "search_reward": None, "wall_time": 0.0, "curve": [], "gain_last_third": None,
            **steady_figures(config, PAPER_AMPLITUDES_DEG, PAPER_PHASE_LAGS_DEG),
            "long": long_swim(config, PAPER_AMPLITUDES_DEG, PAPER_PHASE_LAGS_DEG)}


# ---------------------------------------------------------------------- tables

#: Per-seed CSV columns (lists: one column per joint).
CSV_COLUMNS = ("configuration", "method", "seed", "evaluations", "search_reward", "reward", "mean_u", "net_speed",
               "v_range", "head_yaw_amplitude_deg", "strouhal_number", "tail_excursion_body_lengths",
               "mean_positive_power", "mean_dissipated_power", "mean_electrical_power", "cost_of_transport_mechanical",
               "cost_of_transport_electrical", "gain_last_third", "wall_time")
CSV_LIST_COLUMNS = {"amplitudes_deg": JOINTS, "phase_lags_deg": JOINTS - 1, "joint_amplitude_deg": JOINTS,
                    "saturation_fraction": JOINTS, "thermal_equilibrium": JOINTS, "thermal_load": JOINTS}
#: The long swim's columns: long_KEY (lists: long_KEY[i]).
LONG_LIST = {"saturation_fraction": JOINTS, "thermal_load": JOINTS, "thermal_equilibrium": JOINTS,
             "joint_amplitude_deg": JOINTS}
#: The best reward found so far after each episode's worth of evaluations, space-separated.
CURVE_COLUMN = "curve"
_TEXT_COLUMNS = ("configuration", "method")
_INT_COLUMNS = ("seed", "evaluations")


def csv_header() -> list[str]:
    head = list(CSV_COLUMNS[:3])
    head += [f"{k}[{i}]" for k, n in CSV_LIST_COLUMNS.items() for i in range(1, n + 1)]
    head += list(CSV_COLUMNS[3:])
    for k in LONG_KEYS:
        head += [f"long_{k}[{i}]" for i in range(1, LONG_LIST[k] + 1)] if k in LONG_LIST else [f"long_{k}"]
    return head + [CURVE_COLUMN]


def csv_row(r: Mapping[str, Any]) -> dict[str, Any]:
    row = {k: r.get(k) for k in CSV_COLUMNS}
    for k, n in CSV_LIST_COLUMNS.items():
        vals = r.get(k) or [None] * n
        row.update({f"{k}[{i}]": vals[i - 1] for i in range(1, n + 1)})
    long = r.get("long") or {}
    for k in LONG_KEYS:
        if k in LONG_LIST:
            vals = long.get(k) or [None] * LONG_LIST[k]
            row.update({f"long_{k}[{i}]": vals[i - 1] for i in range(1, LONG_LIST[k] + 1)})
        else:
            row[f"long_{k}"] = long.get(k)
    row[CURVE_COLUMN] = " ".join(repr(float(x)) for x in r.get("curve") or [])
    return {k: "" if v is None else v for k, v in row.items()}


def write_seed_csv(rows: Sequence[Mapping[str, Any]], path: str | Path) -> Path:
    """One row per (configuration, method, seed), written atomically."""
    from ...outputs import atomic_path
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, csv_header())
            w.writeheader()
            for r in rows:
                w.writerow(csv_row(r))
    return Path(path)


def read_seed_csv(path: str | Path) -> list[dict[str, Any]]:
    """The rows `write_seed_csv` wrote, as `optimum_of` and `initial_row` return them (an
    empty cell: None; a column this version does not write is refused, naming the file)."""
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        unknown = sorted(set(reader.fieldnames or ()) - set(csv_header()))
        missing = sorted(set(("configuration", "method", "seed")) - set(reader.fieldnames or ()))
        if unknown or missing:
            raise InputError(f"{path}: columns {unknown or missing} {'unknown' if unknown else 'missing'}: expected "
                             "the columns studies/results.py writes (regenerate the file with it)")
        raw = list(reader)

    def value(text: str, key: str):
        if text == "":
            return None
        if key in _TEXT_COLUMNS:
            return text
        return int(text) if key in _INT_COLUMNS else float(text)

    def joints(r, prefix: str, n: int):
        vals = [r.get(f"{prefix}[{i}]", "") for i in range(1, n + 1)]
        return None if all(v == "" for v in vals) else [float(v) for v in vals]
    rows = []
    for r in raw:
        row: dict[str, Any] = {k: value(r.get(k, ""), k) for k in CSV_COLUMNS}
        row.update({k: joints(r, k, n) for k, n in CSV_LIST_COLUMNS.items()})
        long = {k: joints(r, f"long_{k}", LONG_LIST[k]) if k in LONG_LIST else value(r.get(f"long_{k}", ""), k)
                for k in LONG_KEYS}
        row["long"] = long if any(v is not None for v in long.values()) else None
        row["curve"] = [float(x) for x in r.get(CURVE_COLUMN, "").split()]
        rows.append(row)
    return rows


def _vals(rows, key):
    return [r[key] for r in rows if r.get(key) is not None]


def _pm(values, fmt: str) -> str:
    """mean ± standard deviation over the seeds (ddof 1; the value alone for one seed; - for none)."""
    values = [v for v in values if v is not None and np.isfinite(v)]
    if not values:
        return "-"
    if len(values) == 1:
        return format(values[0], fmt)
    return f"{format(float(np.mean(values)), fmt)} ± {format(float(np.std(values, ddof=1)), fmt)}"


def _fmt(x, fmt: str) -> str:
    return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else format(x, fmt)


def _list(xs, fmt: str = ".3g") -> str:
    return "-" if xs is None else "[" + ", ".join(format(float(x), fmt) for x in xs) + "]"


SUMMARY_HEADER = ("method", "amplitudes (deg)", "phase lags (deg)", "amplitudes on the 60 deg bound",
                  "mean u (m/s)", "net speed (m/s)", "range v (m/s)", "head yaw (deg)", "Strouhal number",
                  "electrical P (W)", "positive mech. P (W)",
                  "CoT electrical", "CoT mechanical", "saturation (max joint)", "thermal load, equilibrium (max joint)",
                  "reward (steady)", "best-reward gain in the last third", "wall time (s)")
SEED_HEADER = ("method", "seed", "amplitudes (deg)", "phase lags (deg)", "reached amplitudes (deg)", "mean u (m/s)",
               "net speed (m/s)", "range v (m/s)", "head yaw (deg)", "Strouhal number", "electrical P (W)", "positive mech. P (W)", "CoT electrical",
               "CoT mechanical", "saturation per joint", "thermal load, equilibrium (max joint)", "reward (steady)",
               "reward (search)", "gain last third", "wall time (s)")


def _table(header, rows) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + ["| " + " | ".join(r) + " |" for r in rows]


def summary_table(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Mean ± sd over seeds per method of one configuration's rows."""
    out = []
    for method in METHODS:
        rs = [r for r in rows if r["method"] == method]
        if not rs:
            continue
        amps = " / ".join(_pm([r["amplitudes_deg"][i] for r in rs], ".0f") for i in range(JOINTS))
        lags = " / ".join(_pm([r["phase_lags_deg"][i] for r in rs], ".0f") for i in range(JOINTS - 1))
        bound = sum(on_bound(r["amplitudes_deg"]) for r in rs)
        interior = sum(on_bound(r["amplitudes_deg"]) == 0 for r in rs)
        out.append([METHOD_LABELS[method], amps, lags, f"{bound} of {JOINTS * len(rs)} (interior in {interior} of {len(rs)} seeds)",
                    _pm(_vals(rs, "mean_u"), ".3f"), _pm(_vals(rs, "net_speed"), ".3f"), _pm(_vals(rs, "v_range"), ".3f"),
                    _pm(_vals(rs, "head_yaw_amplitude_deg"), ".1f"), _pm(_vals(rs, "strouhal_number"), ".2f"),
                    _pm(_vals(rs, "mean_electrical_power"), ".2f"), _pm(_vals(rs, "mean_positive_power"), ".2f"),
                    _pm(_vals(rs, "cost_of_transport_electrical"), ".2f"),
                    _pm(_vals(rs, "cost_of_transport_mechanical"), ".2f"),
                    _pm([max(r["saturation_fraction"]) for r in rs if r["saturation_fraction"]], ".2f"),
                    _pm([max(r["thermal_equilibrium"]) for r in rs if r["thermal_equilibrium"]], ".2f"),
                    _pm(_vals(rs, "reward"), ".1f"), _pm(_vals(rs, "gain_last_third"), ".2f"),
                    _pm(_vals(rs, "wall_time"), ".0f")])
    return _table(SUMMARY_HEADER, out)


def seed_table(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    out = []
    for r in rows:
        te = r.get("thermal_equilibrium")
        out.append([METHOD_LABELS.get(r["method"], r["method"]), "-" if r["seed"] is None else str(r["seed"]),
                    _list(r["amplitudes_deg"]), _list(r["phase_lags_deg"]), _list(r["joint_amplitude_deg"]),
                    _fmt(r["mean_u"], ".3f"), _fmt(r["net_speed"], ".3f"), _fmt(r["v_range"], ".3f"),
                    _fmt(r["head_yaw_amplitude_deg"], ".1f"), _fmt(r["strouhal_number"], ".2f"),
                    _fmt(r["mean_electrical_power"], ".2f"), _fmt(r["mean_positive_power"], ".2f"),
                    _fmt(r["cost_of_transport_electrical"], ".2f"), _fmt(r["cost_of_transport_mechanical"], ".2f"),
                    _list(r["saturation_fraction"], ".2f"), "-" if not te else format(max(te), ".2f"),
                    _fmt(r["reward"], ".1f"), _fmt(r["search_reward"], ".1f"), _fmt(r["gain_last_third"], ".2f"),
                    _fmt(r["wall_time"], ".0f")])
    return _table(SEED_HEADER, out)


LONG_SUMMARY_HEADER = ("method", "mean u (m/s)", "net speed (m/s)", "range v (m/s)", "head yaw (deg)",
                       "Strouhal number", "electrical P (W)",
                       "CoT electrical", "saturation (max joint)", "thermal load (max joint)", "reward",
                       "net speed, long / 20-period swim")
LONG_SEED_HEADER = ("method", "seed", "reached amplitudes (deg)", "mean u (m/s)", "net speed (m/s)", "range v (m/s)",
                    "head yaw (deg)", "Strouhal number", "electrical P (W)", "CoT electrical", "saturation per joint",
                    "thermal load per joint", "thermal load, equilibrium (max joint)", "reward",
                    "net speed vs the paper gait's", f"passes (>= +{SUSTAINED_GAIN_MIN:.0%}, saturation <= "
                    f"{SUSTAINED_SATURATION_MAX:.0%})", "on a bound")


def _long(rs, key):
    return [r["long"][key] for r in rs if r.get("long") and r["long"].get(key) is not None]


def long_summary_table(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Mean ± sd over seeds of the long swim (`LONG_SWIM_PERIODS`), per method."""
    out = []
    for method in METHODS:
        rs = [r for r in rows if r["method"] == method and r.get("long")]
        if not rs:
            continue
        ratio = [r["long"]["net_speed"] / r["net_speed"] for r in rs if r["net_speed"] > 1e-9]
        out.append([METHOD_LABELS[method], _pm(_long(rs, "mean_u"), ".3f"), _pm(_long(rs, "net_speed"), ".3f"),
                    _pm(_long(rs, "v_range"), ".3f"), _pm(_long(rs, "head_yaw_amplitude_deg"), ".1f"),
                    _pm(_long(rs, "strouhal_number"), ".2f"), _pm(_long(rs, "mean_electrical_power"), ".2f"),
                    _pm(_long(rs, "cost_of_transport_electrical"), ".2f"),
                    _pm([max(x) for x in _long(rs, "saturation_fraction")], ".2f"),
                    _pm([max(x) for x in _long(rs, "thermal_load")], ".2f"), _pm(_long(rs, "reward"), ".1f"),
                    _pm(ratio, ".2f")])
    return _table(LONG_SUMMARY_HEADER, out)


def long_seed_table(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Per row, the long swim's figures, its net speed against the paper gait's (the row of
    method "initial" in `rows`), whether it passes issue 21's bar, and why it is on a bound."""
    initial = next((r for r in rows if r["method"] == "initial"), None)
    out = []
    for r in rows:
        g = r.get("long")
        if not g:
            continue
        v = sustained_verdict(r, initial) if r["method"] != "initial" else None
        te = g.get("thermal_equilibrium")
        reasons = bound_reasons(r["amplitudes_deg"], r["phase_lags_deg"])
        out.append([METHOD_LABELS.get(r["method"], r["method"]), "-" if r["seed"] is None else str(r["seed"]),
                    _list(g["joint_amplitude_deg"]), _fmt(g["mean_u"], ".3f"), _fmt(g["net_speed"], ".3f"),
                    _fmt(g["v_range"], ".3f"), _fmt(g.get("head_yaw_amplitude_deg"), ".1f"),
                    _fmt(g.get("strouhal_number"), ".2f"), _fmt(g["mean_electrical_power"], ".2f"),
                    _fmt(g["cost_of_transport_electrical"], ".2f"), _list(g["saturation_fraction"], ".2f"),
                    _list(g["thermal_load"], ".2f"), "-" if not te else format(max(te), ".2f"), _fmt(g["reward"], ".1f"),
                    "-" if v is None else f"{v['gain']:+.0%}", "-" if v is None else ("yes" if v["passes"] else "no"),
                    "; ".join(reasons) or "-"])
    return _table(LONG_SEED_HEADER, out)


def findings(config: ModelConfiguration, rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Sentences computed from one configuration's rows: where the optima lie, whether they
    saturate the servos, whether the search was still climbing."""
    lines = []
    for method in METHODS:
        rs = [r for r in rows if r["method"] == method]
        if not rs:
            continue
        n_bound = [on_bound(r["amplitudes_deg"]) for r in rs]
        interior = sum(b == 0 for b in n_bound)
        lags = sum(any(p <= BOUND_TOLERANCE_DEG or p >= MAX_DEG - BOUND_TOLERANCE_DEG for p in r["phase_lags_deg"])
                   for r in rs)
        free = sum(not active_constraints(r["amplitudes_deg"], r["phase_lags_deg"]) for r in rs)
        where = (f"an interior optimum (no amplitude within {BOUND_TOLERANCE_DEG:g} deg of 60 deg) in {interior} of "
                 f"{len(rs)} seeds; {sum(n_bound)} of {JOINTS * len(rs)} amplitudes on the bound; a phase lag on its "
                 f"0 or 60 deg bound in {lags} of {len(rs)} seeds; no parameter on any constraint of the search "
                 f"space (bounds, non-decreasing amplitudes) in {free} of {len(rs)} seeds")
        sat = [max(r["saturation_fraction"]) for r in rs if r["saturation_fraction"]]
        sat_s = f"; the most saturated servo is at its torque limit {np.mean(sat):.0%} of the time on average" if sat else ""
        climbing = sum(r["gain_last_third"] is not None and r["gain_last_third"] > 1.0 for r in rs)
        initial = next((r for r in rows if r["method"] == "initial"), None)
        verdicts = [v for v in (sustained_verdict(r, initial) for r in rs) if v is not None]
        gains = ", ".join(f"{v['gain']:+.0%}" for v in verdicts)
        bar = (f"; over the last minute of a {LONG_SWIM_PERIODS}-period swim {sum(v['passes'] for v in verdicts)} of "
               f"{len(verdicts)} optima beat the paper gait's net speed by at least {SUSTAINED_GAIN_MIN:.0%} with no "
               f"servo saturated more than {SUSTAINED_SATURATION_MAX:.0%} of the time (gain {gains})"
               if verdicts else "")
        longs = [r for r in rs if r.get("long") and r["net_speed"] > 1e-9]
        long_s = (f"; after {LONG_SWIM_PERIODS} periods of swimming the net speed is {np.mean([r['long']['net_speed'] for r in longs]):.3f} m/s "
                  f"({np.mean([r['long']['net_speed'] / r['net_speed'] for r in longs]):.0%} of the 20-period swim's)"
                  if longs else "")
        lines.append(f"- {METHOD_LABELS[method]} in `{config.name}`: {where}{sat_s}{long_s}{bar}; the best reward still rose by more "
                     f"than 1 in the last third of the budget in {climbing} of {len(rs)} seeds.  {best_sentence(rs)}")
    return lines


def active_constraints(amplitudes_deg: Sequence[float], phase_lags_deg: Sequence[float]) -> list[str]:
    """The constraints of the search space (task/objective.py `feasible`: every value in
    [0, 60] deg, amplitudes non-decreasing) that a parameter set sits on, within
    `BOUND_TOLERANCE_DEG`: "A4 = 60", "lag 1 = 0", "A2 = A3", ..."""
    tol, out = BOUND_TOLERANCE_DEG, []
    for label, values in (("A", amplitudes_deg), ("lag ", phase_lags_deg)):
        for i, v in enumerate(values, 1):
            if v >= MAX_DEG - tol:
                out.append(f"{label}{i} = {MAX_DEG:g}")
            elif v <= tol:
                out.append(f"{label}{i} = 0")
    for i in range(1, len(amplitudes_deg)):
        a, b = amplitudes_deg[i - 1], amplitudes_deg[i]
        if abs(b - a) <= tol and tol < a < MAX_DEG - tol:
            out.append(f"A{i} = A{i + 1}")
    return out


def bound_reasons(amplitudes_deg: Sequence[float], phase_lags_deg: Sequence[float]) -> list[str]:
    """`active_constraints` of a parameter set, each with its reason: the 60 deg bound is the
    paper's prior knowledge on the joints' travel (a mechanical bound), 0 the lower end of
    the search space, A_i = A_i+1 the non-decreasing amplitudes."""
    out = []
    for c in active_constraints(amplitudes_deg, phase_lags_deg):
        left, _, right = c.partition(" = ")
        if right.startswith("A"):
            out.append(f"{c}: amplitudes {left[1:]} and {right[1:]} equal, on the prior knowledge's non-decreasing "
                       "amplitudes (head to tail)")
            continue
        kind = "upper (mechanical, the prior knowledge's [0, 60] deg)" if right == f"{MAX_DEG:g}" else "lower"
        if left.startswith("lag "):
            out.append(f"{c}: phase lag {left[4:]} on its {right} deg {kind} bound")
        else:
            i = int(left[1:])
            joint = ("head", "second", "third", "tail")[i - 1] if i <= 4 else str(i)
            out.append(f"{c}: {joint} joint's amplitude on its {right} deg {kind} bound")
    return out


def best_sentence(rows: Sequence[Mapping[str, Any]]) -> str:
    """Where the best of `rows` (highest steady reward) lies and how it swims."""
    rs = [r for r in rows if r.get("reward") is not None]
    if not rs:
        return ""
    b = max(rs, key=lambda r: r["reward"])
    active = active_constraints(b["amplitudes_deg"], b["phase_lags_deg"])
    where = ("interior (no parameter within {:g} deg of a bound or of the non-decreasing amplitude constraint)"
             .format(BOUND_TOLERANCE_DEG) if not active else
             "on the constraints " + "; ".join(bound_reasons(b["amplitudes_deg"], b["phase_lags_deg"])))
    yaw, st = b.get("head_yaw_amplitude_deg"), b.get("strouhal_number")
    return (f"Highest steady reward ({b['reward']:.1f}): seed {b['seed']}, A = {_list(b['amplitudes_deg'])} deg, "
            f"lags {_list(b['phase_lags_deg'])} deg, {where}; net speed {b['net_speed']:.3f} m/s, head yaw "
            f"{'-' if yaw is None else f'+-{yaw:.1f}'} deg, Strouhal number {_fmt(st, '.2f')}.")


def plot_convergence(rows: Sequence[Mapping[str, Any]], png: str | Path, episode_steps: int) -> Path:
    """Best reward so far against evaluations, per configuration (colour) and method (panel), every seed."""
    from ...figures import pyplot, write_figure
    plt = pyplot()
    configs = list(dict.fromkeys(r["configuration"] for r in rows if r["method"] in METHODS and r.get("curve")))
    methods = [m for m in METHODS if any(r["method"] == m and r.get("curve") for r in rows)] or list(METHODS[:1])
    fig, axes = plt.subplots(1, len(methods), figsize=(5.5 * len(methods), 4), sharey=True, squeeze=False)
    axes = axes[0]
    colours = dict(zip(configs, plt.rcParams["axes.prop_cycle"].by_key()["color"]))
    for ax, method in zip(axes, methods):
        for c in configs:
            for k, r in enumerate(x for x in rows if x["method"] == method and x["configuration"] == c and x.get("curve")):
                step = r["evaluations"] / len(r["curve"]) if r.get("evaluations") else episode_steps
                n = step * (1 + np.arange(len(r["curve"])))
                ax.plot(n, r["curve"], color=colours[c], lw=0.9, alpha=0.8, label=c if k == 0 else None)
        ax.set_title(f"{METHOD_LABELS[method]}: best reward so far, every seed", fontsize=9)
        ax.set_xlabel("evaluations (env steps / objective calls)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("reward (the configuration's: eq. 14 or sustained)")
    return write_figure(fig, png, dpi=100)


__all__ = ["Budget", "CONFIGURATIONS", "DEFAULT_CONFIGURATIONS", "ModelConfiguration", "configuration", "findings",
           "active_constraints", "bound_reasons", "sustained_verdict", "initial_row", "long_seed_table", "long_summary_table", "long_swim", "optimum_of", "plot_convergence",
           "read_seed_csv", "seed_table", "steady_figures", "summary_table", "write_seed_csv"]
