"""Regenerate the tables of docs/adaptation.md (about 4 minutes on 2 cores).

    .venv/bin/python -m studies.adaptation AGENTS_DIR [--seeds 0 1 2] [--workers N | --ray [ADDRESS]]

AGENTS_DIR/seed<S>/agent.pt must come from `robofish train --seed S --out AGENTS_DIR/seed<S>`
(60 episodes).  Prints Markdown: the comparison per scenario and seed, the ablation of
the online method on the actuator fault, and the PSO reference optima before / after.
The comparisons (scenario x seed, independent) run on the execution layer: --workers N
local processes or --ray; the printed tables are the same in any case.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

from robofish_cosim.experiments.adaptation.compare import compare
from robofish_cosim.paths import SCENARIO_DIR

SCENARIOS = ["adapt_actuator_fault", "adapt_head_on_current", "adapt_cross_current", "adapt_gusts",
             "adapt_turbulence"]
#: ablation on the actuator fault: (name, [controller] online table, revert table, online on?)
ABLATION = [
    ("frozen, no reset-to-best", {}, {"enabled": False}, False),
    ("frozen + reset-to-best (default)", {}, {}, False),
    ("online as first written: all layers, gamma 0.9, lr 5e-4, no reset-to-best",
     {"trainable": "all", "gamma": 0.9, "learning_rate": 5e-4}, {"enabled": False}, True),
    ("online all layers, gamma 0.9, lr 5e-4 + reset-to-best",
     {"trainable": "all", "gamma": 0.9, "learning_rate": 5e-4}, {}, True),
    ("online all layers, gamma 0, lr 2e-3 + reset-to-best", {"trainable": "all"}, {}, True),
    ("online head only, gamma 0.9 + reset-to-best", {"gamma": 0.9}, {}, True),
    ("online head only, gamma 0, no reset-to-best", {}, {"enabled": False}, True),
    ("online head only, gamma 0 + reset-to-best (default)", {}, {}, True),
]


def compare_phases(job: tuple) -> list[dict]:
    """One comparison (scenario name, seed, agents folder) on a worker: its phases."""
    name, seed, agents = job
    return compare(SCENARIO_DIR / f"{name}.toml", Path(agents) / f"seed{seed}" / "agent.pt", seed=seed).phases


def comparison_rows(agents: Path, seeds, executor) -> None:
    from robofish_cosim.experiments.execution.executor import map_jobs
    jobs = [(name, seed, str(agents)) for name in SCENARIOS for seed in seeds]
    phases = dict(zip(((n, s) for n, s, _ in jobs), map_jobs(compare_phases, jobs, executor)))
    print("| scenario | seed | phase | controller | mean reward | mean u | range v | recovery (s) |")
    print("|---|---:|---|---|---:|---:|---:|---:|")
    wins = {}
    for name in SCENARIOS:
        for seed in seeds:
            res_phases = phases[name, seed]
            for ph in res_phases[1:]:
                for ctl, m in ph["rows"].items():
                    rec = m.get("recovery_time", "")
                    rec = "-" if rec is None else rec if rec == "" else f"{rec:.0f}"
                    print(f"| {name} | {seed} | {ph['label']} | {ctl} | {m['mean_reward']:.2f} | {m['mean_u']:.3f} | "
                          f"{m['v_range']:.3f} | {rec} |")
            final = res_phases[-1]["rows"]
            wins.setdefault(name, []).append(final["online-agent"]["mean_reward"] - final["frozen-agent"]["mean_reward"])
    print()
    print("| scenario | online - frozen, final 90 periods, per seed | online wins |")
    print("|---|---|---|")
    for name, d in wins.items():
        print(f"| {name} | {', '.join(f'{x:+.2f}' for x in d)} | {sum(x > 0 for x in d)} of {len(d)} |")


def ablation(agents: Path, seeds) -> None:
    from robofish_cosim.experiments.adaptation.adapt import agent_controller_table
    from robofish_cosim.experiments.adaptation.compare import PeriodLog
    from robofish_cosim.experiments.single_run.controllers import AgentController
    from robofish_cosim.experiments.single_run.run import run_scenario
    from robofish_cosim.scenario import load_scenario, parse_controller
    import tempfile
    sc = load_scenario(SCENARIO_DIR / "adapt_actuator_fault.toml")
    print("| variant (actuator fault) | " + " | ".join(f"seed {s}" for s in seeds) + " |")
    print("|---|" + "---:|" * len(seeds))
    for label, online, revert, learn in ABLATION:
        cells = []
        for seed in seeds:
            table = agent_controller_table(agents / f"seed{seed}" / "agent.pt", learn, seed)
            table["online"] = dict(online, seed=seed)
            table["revert"] = revert
            log = PeriodLog(AgentController(parse_controller(table, "ablation")))
            with tempfile.TemporaryDirectory() as tmp:
                run_scenario(sc, tmp, trace=False, plots=False, controller=log)
            cells.append(f"{np.mean(log.arrays()['reward'][-90:]):.2f}")
        print(f"| {label} | " + " | ".join(cells) + " |")


def references(agents: Path, seeds, budget: int = 600) -> None:
    """PSO optimum of the steady condition before and under each steady disturbance."""
    from agents.pso import optimize
    from robofish_cosim.envs import PikeNCPGEnv
    from robofish_cosim.experiments.optimisation.optimize import pso_objective
    from robofish_cosim.scenario import load_scenario, parse_scenario
    conditions = {
        "calm": [],
        "joint 4 at 40 %": [{"type": "actuator_fault", "joint": 4, "efficiency": 0.4}],
        "0.1 m/s head-on current": [{"type": "current", "velocity": [-0.1, 0.0]}],
        "0.08 m/s cross-current": [{"type": "cross_current", "speed": 0.08}],
    }
    # the configuration of the adaptation scenarios (and of the agents they run), not the default
    configuration = load_scenario(SCENARIO_DIR / f"{SCENARIOS[0]}.toml").configuration
    envs = {k: PikeNCPGEnv(scenario=parse_scenario({"name": k, "duration": 100.0, "configuration": configuration,
                                                    "disturbance": d}))
            for k, d in conditions.items()}
    optima = {}
    print("| condition | PSO optimum A (deg) | lags (deg) | reward | " +
          " | ".join(f"DQN seed {s} params" for s in seeds) + " | calm optimum here |")
    print("|---|---|---|---:|" + "---:|" * (len(seeds) + 1))
    for k, env in envs.items():
        res = optimize(pso_objective(env), budget=budget, seed=0)
        b = res.best_params_dict()
        optima[k] = b
        dqn = [env.evaluate(*_params(agents / f"seed{s}"))[0] for s in seeds]
        calm = env.evaluate(optima["calm"]["amplitudes_deg"], optima["calm"]["phase_lags_deg"])[0]
        print(f"| {k} | {_fmt(b['amplitudes_deg'])} | {_fmt(b['phase_lags_deg'])} | {b['reward']:.2f} | "
              + " | ".join(f"{x:.2f}" for x in dqn) + f" | {calm:.2f} |")


def _params(d: Path):
    b = json.loads((d / "best_params.json").read_text())
    return b["amplitudes_deg"], b["phase_lags_deg"]


def _fmt(v) -> str:
    return "[" + ", ".join(f"{x:.0f}" for x in v) + "]"


if __name__ == "__main__":
    ap = argparse.ArgumentParser(prog="python -m studies.adaptation", description=__doc__.split("\n\n")[0])
    ap.add_argument("agents", type=Path)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--part", choices=["all", "compare", "ablation", "references"], default="all")
    ap.add_argument("--workers", type=int, default=1,
                    help="the comparisons on this many local worker processes (experiments/execution/executor.py)")
    ap.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                    help="the comparisons on Ray (a local Ray, or a cluster's address)")
    a = ap.parse_args()
    from robofish_cosim.experiments.execution.executor import executor_for
    executor = executor_for(a.workers, a.ray)
    if a.part in ("all", "references"):
        references(a.agents, a.seeds)
        print()
    if a.part in ("all", "ablation"):
        ablation(a.agents, a.seeds)
        print()
    if a.part in ("all", "compare"):
        comparison_rows(a.agents, a.seeds, executor)
