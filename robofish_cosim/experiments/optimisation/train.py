"""`robofish train`: DQN (paper section 4-5) on the Gymnasium env, one training or one per
seed (`--seeds`, on the execution layer), its optimum re-measured in a steady swim
(steady.py).  It defaults to the bounded configuration (as `robofish run`), with the robot's
protocol and the sustained reward; `--configuration paper` is the paper reproduction (its
protocol, eq. 14).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ...errors import InputError, report_error
from ...outputs import OutputFolder, atomic_path, write_json
from .env_options import env_id_of, env_kwargs, env_settings
from .steady import format_deg, speed_comparison, steady_line, steady_record

TRAIN_OUTPUTS = ("agent.pt", "best_params.json", "training.csv", "training.csv.part", "training_curve.png",
                 "speed_comparison.png", "tb")


def train_one(out: Path, seed: int, episodes: int, kw: dict[str, Any], progress: bool,
              hyperparameters: dict[str, Any] | None = None) -> dict:
    """One DQN training into `out` (locked): agent.pt, best_params.json (re-measured steady),
    training.csv, the training curve and the speed comparison.  `hyperparameters`: DQNConfig
    fields other than the defaults (`hyperparameters.load_hyperparameters`).  Returns
    best_params.json's content and the training's steps and wall time."""
    from agents.dqn import DQNConfig, make_env_fn, train
    from ...figures.training import plot_training_curve
    cfg = DQNConfig.from_dict({**(hyperparameters or {}), "episodes": episodes, "seed": seed, "progress": progress})
    with OutputFolder(out, TRAIN_OUTPUTS):
        result = train(make_env_fn(env_id_of(kw), **kw), cfg, out)
        # train's record (parameters, its reward, initial, seed, episodes) with the steady figures
        best = steady_record(json.loads(result.files["best_params"].read_text()), kw)
        from .constraints import bound_reasons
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
    from ..execution.executor import run_jobs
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
        from .hyperparameters import load_hyperparameters
        hyperparameters = load_hyperparameters(args.hyperparameters)
    episodes = hyperparameters.get("episodes", DQNConfig_episodes()) if args.episodes is None else args.episodes
    if episodes < 1:
        raise InputError(f"--episodes {episodes}: expected a whole number >= 1")
    from .hyperparameters import training_budget_problem
    problem = training_budget_problem({**hyperparameters, "episodes": episodes})
    if problem:
        where = f"--episodes {episodes}" + (f" with the hyperparameters of {args.hyperparameters}" if hyperparameters
                                            else "")
        raise InputError(f"{where}: {problem}")
    if hyperparameters:
        print(f"hyperparameters from {args.hyperparameters}: " + ", ".join(f"{k} = {json.dumps(v)}"
                                                                         for k, v in hyperparameters.items()))
    if getattr(args, "seeds", None) is not None:
        from ..execution.executor import executor_for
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
