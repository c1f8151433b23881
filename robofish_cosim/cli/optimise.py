"""The verbs that optimise the N-CPG: train (DQN) and optimize (PSO, CMA-ES, TPE)."""
from __future__ import annotations

import argparse

from .arguments import add_execution_arguments, seed_number
from .lazy import lazy_verb


def _configuration_arguments(p: argparse.ArgumentParser) -> None:
    """--configuration, --protocol, --reward of `train` and `optimize`."""
    p.add_argument("--configuration", default=None, choices=["bounded", "paper"],
                   help="model configuration without --scenario (default: bounded, as `robofish run`: "
                        "literature-bounded pike, unsteady fin, standard servos, RoboFish/PikeNCPG-bounded-v0; "
                        "paper: the paper reproduction, kinematic joints, RoboFish/PikeNCPG-paper-v0)")
    p.add_argument("--protocol", default=None, choices=["robot", "paper"],
                   help="between episodes and evaluations: robot (the default but for configuration paper: "
                        "only the CPG parameters are reset, the body, water and windings swim on) or paper "
                        "(a snapshot of the whole co-simulation is restored, heat included)")
    p.add_argument("--reward", default=None, choices=["sustained", "paper", "net_speed", "net_speed_yaw",
                                                      "net_speed_power"],
                   help="the env's reward (task/objective.py REWARDS; default: sustained, eq. 14 on the net "
                        "speed minus the servos' thermal and saturation penalties; paper (eq. 14) for "
                        "configuration paper)")


def add_parsers(sub) -> None:
    """train and optimize, in `robofish --help`'s order."""
    p = sub.add_parser("train", help="optimise the N-CPG with DQN: agent.pt, best_params.json, training.csv, figures")
    p.add_argument("--episodes", type=int, default=None,
                   help="episodes of at most 30 actions (default: DQNConfig.episodes, the paper's)")
    p.add_argument("--seed", type=seed_number, default=0)
    p.add_argument("--out", default="out/train", help="output folder")
    p.add_argument("--scenario", default=None, help="train in a scenario (disturbances, parameter overrides)")
    _configuration_arguments(p)
    p.add_argument("--rest", type=float, default=None, metavar="SECONDS",
                   help="protocol robot: seconds of rest before each episode after the first (the servos cool; "
                        "counted in the experiment's time)")
    p.add_argument("--seeds", default=None, metavar="SEEDS",
                   help="train once per seed (0-31, 0,3,7) into OUT/seed<S>/ on local workers or Ray; OUT/seeds.csv")
    p.add_argument("--hyperparameters", default=None, metavar="FILE",
                   help="DQNConfig fields from a JSON file: `robofish tune`'s best_config.json, or an object of "
                        "fields (--episodes and --seed win over the file's)")
    add_execution_arguments(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=lazy_verb("experiments.optimisation.train", "train_command"))

    p = sub.add_parser("optimize", help="optimise the N-CPG with PSO, CMA-ES or TPE on the env's objective")
    p.add_argument("--method", default="pso", choices=["pso", "cmaes", "tpe"],
                   help="pso (default; the paper's comparator), cmaes (CMA-ES, the cma package) or tpe (Bayesian "
                        "optimisation with Optuna's TPE, the tune extra)")
    p.add_argument("--budget", type=int, default=None,
                   help="objective evaluations, each as many periods as an env step (default: a DQN run's env steps)")
    p.add_argument("--seed", type=seed_number, default=0)
    p.add_argument("--out", default=None, help="output folder (default: out/<method>)")
    p.add_argument("--scenario", default=None)
    _configuration_arguments(p)
    add_execution_arguments(p, default_workers="1: evaluate the swarm in this process")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=lazy_verb("experiments.optimisation.optimize", "optimize_command"))
