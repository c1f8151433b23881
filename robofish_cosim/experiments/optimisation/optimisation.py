"""`robofish train` (DQN, paper section 4-5) and `robofish optimize --method pso|cmaes|tpe`
(PSO, the paper's comparator; CMA-ES; Bayesian optimisation with TPE) on the Gymnasium env,
with the paper's Fig. 7 speed comparison.  Both default to the bounded configuration (as
`robofish run`), with the robot's protocol and the sustained reward; `--configuration paper`
is the paper reproduction (its protocol, eq. 14).

Every number these verbs report about an optimum (best_params.json, the console, the
figures) is re-measured in a fresh steady swim of those parameters (`steady_swim`: from
rest, `STEADY_SETTLE_PERIODS` periods settled, `STEADY_MEASURE_PERIODS` measured, as
studies/results.py does), not the optimiser's own reading: that one was taken while the
swim still settled from the previous candidate and is kept as `search_reward`.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ...cosim.configurations import BOUNDED
from ...envs import ENV_ID_DEFAULT, ENV_ID_PAPER, PikeNCPGEnv
from ...errors import InputError, report_error
from ...task.paper import PAPER_AMPLITUDES_DEG, PAPER_PHASE_LAGS_DEG
from ...outputs import OutputFolder, atomic_path, write_json

TRAIN_OUTPUTS = ("agent.pt", "best_params.json", "training.csv", "training.csv.part", "training_curve.png",
                 "speed_comparison.png", "tb")
#: `robofish optimize --method`: the optimisers on the env's objective (agents/pso.py, cmaes.py, tpe.py)
OPTIMIZE_METHODS = {"pso": "PSO", "cmaes": "CMA-ES", "tpe": "TPE"}


def optimize_outputs(method: str) -> tuple[str, ...]:
    return ("best_params.json", f"{method}_history.csv", "speed_comparison.png", f"{method}_convergence.png")


PSO_OUTPUTS = optimize_outputs("pso")
STEADY_SETTLE_PERIODS = 20.0
STEADY_MEASURE_PERIODS = 1.0
#: The steady figures of a parameter set, in best_params.json and on the console.
STEADY_KEYS = ("reward", "mean_u", "v_range", "net_speed", "head_yaw_amplitude_deg", "lateral_velocity_range_imu",
               "strouhal_number", "tail_excursion_body_lengths", "mean_power", "mean_positive_power",
               "mean_dissipated_power", "mean_electrical_power", "saturation_fraction", "thermal_equilibrium",
               "cost_of_transport", "cost_of_transport_basis")


def env_kwargs(args) -> dict[str, Any]:
    """The env's keyword arguments of `train` / `optimize`: --scenario, or --configuration
    (default bounded; a scenario names its own configuration), --protocol and --reward
    where given (else the configuration's: PikeNCPGEnv.protocol, .reward)."""
    kw: dict[str, Any] = {}
    if getattr(args, "scenario", None):
        kw["scenario"] = str(args.scenario)
    configuration = getattr(args, "configuration", None)
    if configuration is not None:
        if "scenario" in kw:
            raise InputError(f"--configuration {configuration} with --scenario {args.scenario}: give the "
                             "configuration in the scenario (its top-level configuration key)")
        kw["configuration"] = configuration
    elif "scenario" not in kw:
        kw["configuration"] = BOUNDED
    for key in ("protocol", "reward"):
        if getattr(args, key, None) is not None:
            kw[key] = getattr(args, key)
    if getattr(args, "rest", None) is not None:
        kw["rest_seconds"] = float(args.rest)
    try:
        PikeNCPGEnv(**kw)  # the settings checked before anything runs; it builds no FMU
    except ValueError as e:
        raise InputError(f"{' '.join(_flags(kw))}: {e}") from None
    return kw


def _flags(kw: dict[str, Any]) -> list[str]:
    names = {"configuration": "--configuration", "protocol": "--protocol", "reward": "--reward",
             "rest_seconds": "--rest", "scenario": "--scenario"}
    return [f"{names[k]} {v}" for k, v in kw.items() if k in names]


def env_settings(kw: dict[str, Any]) -> dict[str, str]:
    """What an output records of the env it optimised in: configuration, protocol, reward name."""
    env = PikeNCPGEnv(**kw)  # its settings only: it builds no FMU
    return {"configuration": env.model_configuration, "protocol": env.protocol, "reward_name": env.reward}


def env_id_of(kw: dict[str, Any]) -> str:
    """The registered id of the env's keyword arguments: the bounded one, else the paper's
    (which also takes a scenario: it names its own configuration)."""
    return ENV_ID_DEFAULT if kw.get("configuration") == BOUNDED else ENV_ID_PAPER


def format_deg(values) -> str:
    """Angles in degrees for the console: one decimal, none when whole."""
    return "[" + ", ".join(f"{float(v):.1f}".removesuffix(".0") for v in values) + "]"


@dataclass
class SteadyWindow:
    """What `steady_window` measured: `metrics`, the env's `info` metrics of the measured
    whole periods (`PikeSystem.window_metrics`: net speed, yaw, Strouhal number, powers
    from the energy integrals, cost of transport, saturation) with `mean_u`, `v_range` and
    `reward` (as an env step pays it); `window`, the measured samples, the first row the
    state at the window's start; `extra`, the samples swum after it (None without extra
    periods); `probed`, what `probe(fish)` returned before the system was closed."""

    metrics: dict[str, Any]
    window: Any
    extra: Any = None
    probed: Any = None


def steady_window(amplitudes_deg, phase_lags_deg, env_kw: dict[str, Any] | None = None,
                  settle_periods: float = STEADY_SETTLE_PERIODS, extra_periods: float = 0.0,
                  probe=None, measure_periods: float = STEADY_MEASURE_PERIODS) -> SteadyWindow:
    """A fresh swim of one parameter set in the env's system (its scenario or named
    configuration, servo, parameters, frequency): from rest, `settle_periods` settled,
    `measure_periods` measured (default `STEADY_MEASURE_PERIODS`), then `extra_periods`
    more for a figure.  With servos the metrics also hold `thermal_load` (at the end) and
    `thermal_equilibrium` (task.metrics.thermal_equilibrium) per joint."""
    from ...cosim.fish import PikeSystem, Swim
    from ...envs.pike_ncpg import servo_constants
    from ...task.command import CPGCommand
    from ...task.metrics import thermal_equilibrium
    from ...task.paper import JOINTS

    env = PikeNCPGEnv(**(env_kw or {}))  # its settings; it builds no FMU
    try:
        sc = env.system_scenario()
        kwargs: dict[str, Any] = sc.system_arguments() if sc is not None else {}
        if env.comm_step is not None:
            kwargs["comm_step"] = env.comm_step
        kwargs["cpg"] = CPGCommand(tuple(float(a) for a in amplitudes_deg), tuple(float(p) for p in phase_lags_deg),
                                   env.frequency)
        with PikeSystem(pike_parameters=env.pike_parameters, ncpg_parameters=env.ncpg_parameters, **kwargs) as fish:
            if sc is not None and sc.disturbances:
                sc.disturbances.attach(fish)
            fish.run_periods(settle_periods, record=False)
            t0, before = fish.time, fish.master.signals.copy()
            swim = fish.run_periods(measure_periods)
            extra = fish.run_periods(extra_periods) if extra_periods > 0 else None
            imu = env.imu_distance if env.imu_distance is not None else getattr(sc, "imu_distance", None)
            t, rows = np.concatenate([[t0], swim.t]), np.vstack([before, swim.rows])
            metrics = fish.window_metrics(t, rows, *(() if imu is None else (imu,)))
            constants = servo_constants(fish)
            if constants is not None:  # the sustained reward's equilibrium thermal loads, as the env measures them
                index = fish.master.signal_index
                loads = rows[:, [index[f"servo.thermal_load[{i}]"] for i in range(1, JOINTS + 1)]]
                metrics.update(thermal_load=[float(x) for x in loads[-1]],
                               thermal_equilibrium=thermal_equilibrium(t, loads, constants[0]))
                env.use_servo_constants(constants)
            window = Swim(t, rows, fish.master.signal_index)
            probed = probe(fish) if probe is not None else None
    finally:
        env.close()
    metrics.update(mean_u=float(np.mean(swim.u)), v_range=float(np.ptp(swim.v)))
    metrics["reward"] = env.step_reward(metrics)[0]
    return SteadyWindow(metrics, window, extra, probed)


def steady_swim(amplitudes_deg, phase_lags_deg, env_kw: dict[str, Any] | None = None,
                extra_periods: float = 0.0):
    """`steady_window` with `STEADY_SETTLE_PERIODS` settled.  Returns (figures, swim) with
    figures the `STEADY_KEYS` of the measured period and swim the measured plus the extra
    periods (None without extra periods)."""
    s = steady_window(amplitudes_deg, phase_lags_deg, env_kw, extra_periods=extra_periods)
    figures = {k: s.metrics[k] for k in STEADY_KEYS if k in s.metrics}
    if s.extra is None:
        return figures, None
    swim, extra = s.window, s.extra
    t = np.concatenate([swim.t[1:], extra.t])
    signals = {k: np.concatenate([getattr(swim, k)[1:], getattr(extra, k)]) for k in ("u", "v", "power")}
    return figures, dict(signals, t=t)


def steady_record(best: dict, env_kw: dict[str, Any] | None = None) -> dict:
    """`best` (amplitudes_deg, phase_lags_deg, reward of the search, anything else) with
    the steady figures of those parameters in place of the search's (which stays as
    `search_reward`) and how they were measured."""
    figures, _ = steady_swim(best["amplitudes_deg"], best["phase_lags_deg"], env_kw)
    out = {k: v for k, v in best.items() if k not in STEADY_KEYS}
    out.update(figures, search_reward=best.get("reward"),
               measured={"settle_periods": STEADY_SETTLE_PERIODS, "measure_periods": STEADY_MEASURE_PERIODS,
                         "from": "rest, a fresh swim of these parameters"})
    return out


def steady_line(best: dict) -> str:
    """The console's line of a steady record: reward 2 decimals, speeds 3 significant digits."""
    cot = best.get("cost_of_transport")
    return (f"steady swim ({STEADY_SETTLE_PERIODS:g} periods settled, {STEADY_MEASURE_PERIODS:g} measured): "
            f"reward {best['reward']:.2f}, u = {best['mean_u']:#.3g} m/s, v range = {best['v_range']:#.3g} m/s, "
            f"net speed = {best['net_speed']:#.3g} m/s, head yaw = +-{best['head_yaw_amplitude_deg']:.1f} deg, "
            f"P = {best['mean_power']:#.3g} W, cost of transport {'-' if cot is None else f'{cot:#.3g}'}")


def speed_comparison(best: dict, out_png: Path, env_kw: dict[str, Any] | None = None, periods: float = 3.0) -> Path:
    """Fig. 7: u(t), v(t) and the motor power of steady swimming under the initial and the
    optimised parameters (`steady_swim`; the legend's numbers are its measured period)."""
    from ...figures import pyplot, write_figure
    plt = pyplot()
    sets = {"initial": (PAPER_AMPLITUDES_DEG, PAPER_PHASE_LAGS_DEG),
            "optimised": (best["amplitudes_deg"], best["phase_lags_deg"])}
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for (label, (amps, lags)), color in zip(sets.items(), ("tab:blue", "tab:red")):
        m, swim = steady_swim(amps, lags, env_kw, extra_periods=max(periods - STEADY_MEASURE_PERIODS, 0.0))
        t = swim["t"] - swim["t"][0]
        a1.plot(t, swim["u"], color=color, lw=0.9,
                label=f"{label}: A = {format_deg(amps)}, lags = {format_deg(lags)} deg, mean u = {m['mean_u']:.3f} m/s, "
                      f"reward {m['reward']:.2f}")
        a2.plot(t, swim["v"], color=color, lw=0.9, label=f"{label}: range of v = {m['v_range']:.3f} m/s")
        cot = m["cost_of_transport"]
        a3.plot(t, swim["power"], color=color, lw=0.9,
                label=f"{label}: mean P = {m['mean_power']:#.3g} W, cost of transport "
                      f"{'-' if cot is None else f'{cot:#.3g}'}")
    a1.set_ylabel("u (m/s)")
    a2.set_ylabel("v (m/s)")
    a3.set_ylabel("motor power (W)")
    a3.set_xlabel(f"t (s), steady swimming after {STEADY_SETTLE_PERIODS:g} periods (legend: the first period)")
    for a in (a1, a2, a3):
        a.legend(fontsize=7)
    a1.set_title("Fig. 7: forward and lateral head velocity and power, initial vs optimised CPG parameters",
                 fontsize=9)
    return write_figure(fig, out_png, dpi=110)


def train_one(out: Path, seed: int, episodes: int, kw: dict[str, Any], progress: bool,
              hyperparameters: dict[str, Any] | None = None) -> dict:
    """One DQN training into `out` (locked): agent.pt, best_params.json (re-measured steady),
    training.csv, the training curve and the speed comparison.  `hyperparameters`: DQNConfig
    fields other than the defaults (`tune_file.load_hyperparameters`).  Returns
    best_params.json's content and the training's steps and wall time."""
    from agents.dqn import DQNConfig, make_env_fn, train
    from ...figures.training import plot_training_curve
    cfg = DQNConfig.from_dict({**(hyperparameters or {}), "episodes": episodes, "seed": seed, "progress": progress})
    with OutputFolder(out, TRAIN_OUTPUTS):
        result = train(make_env_fn(env_id_of(kw), **kw), cfg, out)
        # train's record (parameters, its reward, initial, seed, episodes) with the steady figures
        best = steady_record(json.loads(result.files["best_params"].read_text()), kw)
        from .optima import bound_reasons
        best.update(env_settings(kw), bounds=bound_reasons(best["amplitudes_deg"], best["phase_lags_deg"]))
        write_json(out / "best_params.json", best)
        plot_training_curve(result.files["csv"], out / "training_curve.png")
        speed_comparison(best, out / "speed_comparison.png", kw)
    return {**best, "total_steps": result.total_steps, "wall_time": result.wall_time}


def train_seed(job: tuple) -> dict:
    """`train_one` for one seed of `robofish train --seeds` in a worker (one torch thread:
    the workers share the CPUs)."""
    out, seed, episodes, kw, hyperparameters = job
    import torch
    torch.set_num_threads(1)
    return train_one(Path(out), seed, episodes, kw, progress=False, hyperparameters=hyperparameters)


def parse_seeds(text: str) -> list[int]:
    """--seeds "0-31", "0,3,7" or "0-3,8": whole numbers >= 0, each once."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            lo, _, hi = part.strip().partition("-")
            a, b = int(lo), int(hi) if hi else int(lo)
            if a < 0 or b < a:
                raise ValueError
            seeds += range(a, b + 1)
    except ValueError:
        raise InputError(f"--seeds {text!r}: expected seeds such as 0-31, 0,3,7 or 0-3,8 (whole numbers >= 0, "
                         "ranges low-high)") from None
    if len(set(seeds)) != len(seeds):
        raise InputError(f"--seeds {text!r}: expected each seed once")
    return seeds


SEEDS_OUTPUTS = ("seeds.csv",)


def train_seeds_command(args, seeds: list[int], episodes: int, executor,
                        hyperparameters: dict[str, Any] | None = None) -> int:
    """`robofish train --seeds`: one training per seed into OUT/seed<S>/ on the execution
    layer, and OUT/seeds.csv (one row per seed: status, the steady figures of its optimum)."""
    import csv
    import io
    from tqdm import tqdm
    from ..batch.execution import run_jobs
    out = Path(args.out)
    kw = env_kwargs(args)
    jobs = [(str(out / f"seed{s}"), s, episodes, kw, hyperparameters) for s in seeds]
    rows: dict[int, dict] = {}
    interrupted = False
    with OutputFolder(out, SEEDS_OUTPUTS):
        with tqdm(total=len(seeds), desc="DQN seeds", unit="seed", disable=args.quiet) as bar:
            try:
                for done in run_jobs(train_seed, jobs, executor):
                    s = seeds[done.index]
                    r = done.result or {}
                    rows[s] = {"seed": s, "status": "complete" if done.ok else "failed", "error": done.error or "",
                               **{k: r.get(k, "") for k in ("reward", "mean_u", "v_range", "cost_of_transport",
                                                            "total_steps", "wall_time")},
                               "amplitudes_deg": json.dumps(r.get("amplitudes_deg", "")),
                               "phase_lags_deg": json.dumps(r.get("phase_lags_deg", ""))}
                    bar.update(1)
            except KeyboardInterrupt:
                interrupted = True
        buf = io.StringIO()
        cols = ["seed", "status", "error", "reward", "mean_u [m/s]", "v_range [m/s]", "cost_of_transport [1]",
                "total_steps", "wall_time [s]", "amplitudes_deg", "phase_lags_deg"]
        w = csv.writer(buf)
        w.writerow(cols)
        for s in seeds:
            if s in rows:
                w.writerow(list(rows[s].values()))
        with atomic_path(out / "seeds.csv") as tmp:
            Path(tmp).write_text(buf.getvalue())
    ok = [r for r in rows.values() if r["status"] == "complete"]
    print(f"{len(ok)} of {len(seeds)} seeds trained on {executor.describe()}"
          + (f"; steady reward {min(r['reward'] for r in ok):.2f} .. {max(r['reward'] for r in ok):.2f}" if ok else ""))
    for r in rows.values():
        if r["status"] != "complete":
            print(f"  seed {r['seed']} failed: {r['error']}")
    print(f"wrote {out / 'seeds.csv'} and {out}/seed<S>/")
    if interrupted:
        report_error("robofish train: interrupted; the seeds finished are in seeds.csv")
        return 130
    return 0 if len(ok) == len(seeds) else 1


def train_command(args) -> int:
    out = Path(args.out)
    hyperparameters = {}
    if getattr(args, "hyperparameters", None) is not None:
        from ..batch.tune_file import load_hyperparameters
        hyperparameters = load_hyperparameters(args.hyperparameters)
    episodes = hyperparameters.get("episodes", DQNConfig_episodes()) if args.episodes is None else args.episodes
    if episodes < 1:
        raise InputError(f"--episodes {episodes}: expected a whole number >= 1")
    from ..batch.tune_file import training_budget_problem
    problem = training_budget_problem({**hyperparameters, "episodes": episodes})
    if problem:
        where = f"--episodes {episodes}" + (f" with the hyperparameters of {args.hyperparameters}" if hyperparameters
                                            else "")
        raise InputError(f"{where}: {problem}")
    if hyperparameters:
        print(f"hyperparameters from {args.hyperparameters}: " + ", ".join(f"{k} = {json.dumps(v)}"
                                                                         for k, v in hyperparameters.items()))
    if getattr(args, "seeds", None) is not None:
        from ..batch.execution import executor_for
        seeds = parse_seeds(args.seeds)
        return train_seeds_command(args, seeds, episodes, executor_for(args.workers, args.ray), hyperparameters)
    kw = env_kwargs(args)
    best = train_one(out, args.seed, episodes, kw, progress=not args.quiet, hyperparameters=hyperparameters)
    print(f"best parameters: A = {format_deg(best['amplitudes_deg'])} deg, lags = {format_deg(best['phase_lags_deg'])} deg "
          f"(reward {best['search_reward']:.2f} while training); {best['total_steps']} steps in "
          f"{best['wall_time']:.1f} s")
    print(steady_line(best))
    for reason in best["bounds"]:
        print(f"on a bound: {reason}")
    for name in ("agent.pt", "best_params.json", "training.csv", "training_curve.png", "speed_comparison.png"):
        print(f"wrote {out / name}")
    return 0


def DQNConfig_episodes() -> int:
    from agents.dqn import DQNConfig
    return DQNConfig.episodes


def pso_evaluation(job: tuple) -> float:
    """One objective call in a worker: job = (the env's keyword arguments, params (7,) in
    degrees); the worker keeps one env per set of arguments (with the robot's protocol, each
    worker is a robot of its own, swimming on from its last evaluation)."""
    from ..batch.worker_process import worker_resource
    kw, params = job
    env = worker_resource(("PikeNCPGEnv", json.dumps(kw, sort_keys=True)), lambda: PikeNCPGEnv(**kw))
    return pso_objective(env)(np.asarray(params, float))


def pso_objective(env: PikeNCPGEnv):
    """The objective of PSO, CMA-ES and TPE: the reward of a parameter set, measured as an
    env step measures it (`PikeNCPGEnv.evaluate`)."""
    def objective(x: np.ndarray) -> float:
        reward, _ = env.evaluate(x[:4], x[4:])
        return reward
    return objective


def run_optimizer(method: str, objective, budget: int, seed: int, callback=None, evaluate_batch=None):
    """`method` of OPTIMIZE_METHODS on `objective` for `budget` calls: a PSOResult.
    `evaluate_batch` (a swarm or a generation at once) is used by PSO and CMA-ES."""
    if method == "pso":
        from agents.pso import optimize
        return optimize(objective, budget=budget, seed=seed, callback=callback, evaluate_batch=evaluate_batch)
    if method == "cmaes":
        from agents.cmaes import optimize
        return optimize(objective, budget=budget, seed=seed, callback=callback, evaluate_batch=evaluate_batch)
    if method == "tpe":
        from agents.tpe import optimize
        return optimize(objective, budget=budget, seed=seed, callback=callback)
    raise InputError(f"method {method!r}: expected one of {', '.join(OPTIMIZE_METHODS)}")


def plot_pso_convergence(history: list[dict], steady_reward: float, png: Path, label: str = "PSO") -> Path:
    """The best reward so far against objective evaluations (and every evaluation's), with
    the steady re-measured reward of the optimum."""
    from ...figures import pyplot, write_figure
    plt = pyplot()
    n = np.arange(1, len(history) + 1)
    fig, ax = plt.subplots(figsize=(8, 4))
    values = np.array([r["value"] for r in history], float)
    ok = np.isfinite(values)
    ax.plot(n[ok], values[ok], ".", ms=2, color="0.6", label="reward of each evaluation")
    ax.step(n, [r["best_value"] for r in history], where="post", color="tab:red", lw=1.2, label="best so far")
    ax.axhline(steady_reward, color="tab:blue", ls="--", lw=0.9,
               label=f"the optimum in a steady swim: {steady_reward:.2f}")
    ax.set_xlabel("objective evaluations")
    ax.set_ylabel("reward")
    ax.set_title(f"{label} convergence", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return write_figure(fig, png, dpi=110)


def optimize_command(args) -> int:
    method = args.method
    if method not in OPTIMIZE_METHODS:
        raise InputError(f"--method {method!r}: expected one of {', '.join(OPTIMIZE_METHODS)} "
                         "(DQN is `robofish train`)")
    from tqdm import tqdm
    from agents.pso import write_history_csv
    from .optima import bound_reasons
    label = OPTIMIZE_METHODS[method]
    out = Path(args.out) if args.out is not None else Path(f"out/{method}")
    budget = args.budget
    if budget is None:  # a DQN run's budget: as many evaluations as its env steps
        from agents.dqn import DQNConfig
        budget = DQNConfig.episodes * DQNConfig.max_episode_steps
    if budget < 1:
        raise InputError(f"--budget {budget}: expected a whole number of evaluations >= 1")
    kw = env_kwargs(args)
    from ..batch.execution import Workers, executor_for
    ray = getattr(args, "ray", None)
    workers = getattr(args, "workers", None)
    if method == "tpe" and ((workers is not None and workers > 1) or ray):
        raise InputError("--method tpe with --workers/--ray: TPE proposes one trial after another "
                         "(each proposal depends on every result before it); run it without workers")
    executor = executor_for(workers if workers is not None or ray else 1, ray)  # default: this process
    env = PikeNCPGEnv(**kw)
    try:
        with OutputFolder(out, optimize_outputs(method)), Workers(executor) as workers:
            batch = None if executor.kind == "serial" else \
                (lambda xs: workers.map(pso_evaluation, [(kw, x.tolist()) for x in xs]))
            t0 = time.perf_counter()
            with tqdm(total=budget, desc=label, unit="eval", disable=getattr(args, "quiet", False)) as bar:
                def progress(rec):
                    bar.update(1)
                    bar.set_postfix(best=f"{rec['best_value']:.2f}", refresh=False)
                result = run_optimizer(method, pso_objective(env), budget, args.seed, progress, batch)
            wall = time.perf_counter() - t0
            best = steady_record(result.best_params_dict(), kw)
            best.update(env_settings(kw), method=method, evaluations=result.n_evals,
                        periods_per_evaluation=env.settle_periods + env.measure_periods,
                        bounds=bound_reasons(best["amplitudes_deg"], best["phase_lags_deg"]),
                        wall_time=wall, seed=args.seed)
            files = [write_json(out / "best_params.json", best)]
            with atomic_path(out / f"{method}_history.csv") as tmp:
                write_history_csv(result, tmp)
            files.append(out / f"{method}_history.csv")
            files.append(plot_pso_convergence(result.history, best["reward"], out / f"{method}_convergence.png", label))
            files.append(speed_comparison(best, out / "speed_comparison.png", kw))
    finally:
        env.close()
    print(f"{label} best: A = {format_deg(best['amplitudes_deg'])} deg, lags = {format_deg(best['phase_lags_deg'])} deg "
          f"(reward {best['search_reward']:.2f} in the search); {result.n_evals} evaluations in {wall:.1f} s")
    print(steady_line(best))
    for reason in best["bounds"]:
        print(f"on a bound: {reason}")
    for p in files:
        print(f"wrote {p}")
    return 0
