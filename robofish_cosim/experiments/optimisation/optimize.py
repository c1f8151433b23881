"""`robofish optimize --method pso|cmaes|tpe`: PSO (the paper's comparator), CMA-ES and
Bayesian optimisation with TPE on the Gymnasium env's objective, its optimum re-measured in
a steady swim (steady.py), with its convergence figure and the paper's Fig. 7 speed
comparison.  It defaults to the bounded configuration (as `robofish run`), with the robot's
protocol and the sustained reward; `--configuration paper` is the paper reproduction.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ...envs import PikeNCPGEnv
from ...errors import InputError
from ...outputs import OutputFolder, atomic_path, write_json
from .env_options import env_kwargs, env_settings
from .steady import format_deg, speed_comparison, steady_line, steady_record

#: `robofish optimize --method`: the optimisers on the env's objective (agents/pso.py, cmaes.py, tpe.py)
OPTIMIZE_METHODS = {"pso": "PSO", "cmaes": "CMA-ES", "tpe": "TPE"}


def optimize_outputs(method: str) -> tuple[str, ...]:
    return ("best_params.json", f"{method}_history.csv", "speed_comparison.png", f"{method}_convergence.png")


PSO_OUTPUTS = optimize_outputs("pso")


def pso_evaluation(job: tuple) -> float:
    """One objective call in a worker: job = (the env's keyword arguments, params (7,) in
    degrees); the worker keeps one env per set of arguments (with the robot's protocol, each
    worker is a robot of its own, swimming on from its last evaluation)."""
    from ..execution.worker_process import worker_resource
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
    from .constraints import bound_reasons
    label = OPTIMIZE_METHODS[method]
    out = Path(args.out) if args.out is not None else Path(f"out/{method}")
    budget = args.budget
    if budget is None:  # a DQN run's budget: as many evaluations as its env steps
        from agents.dqn import DQNConfig
        budget = DQNConfig.episodes * DQNConfig.max_episode_steps
    if budget < 1:
        raise InputError(f"--budget {budget}: expected a whole number of evaluations >= 1")
    kw = env_kwargs(args)
    from ..execution.executor import Workers, executor_for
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
