"""CMA-ES (agents/cmaes.py) and TPE (agents/tpe.py) beside PSO: the budget is exact, every
evaluated point keeps the prior knowledge (values in [0, 60] deg, amplitudes non-decreasing),
a seed repeats a search, they find a known optimum; `robofish optimize --method cmaes|tpe`
runs the real code on a tiny budget in the default (bounded) configuration and reports an
optimum on a bound with its reason."""
from __future__ import annotations

import json
import re

import numpy as np
import pytest

from agents import cmaes, pso, tpe
from robofish_cosim.cli import main
from robofish_cosim.experiments.optimisation.constraints import active_constraints, bound_reasons

METHODS = {"pso": pso.optimize, "cmaes": cmaes.optimize, "tpe": tpe.optimize}
#: An interior optimum of the feasible set, and one outside it: the tail beyond 60 deg and the
#: head's amplitude above the second's.
INSIDE = np.array([20.0, 25.0, 40.0, 55.0, 40.0, 20.0, 35.0])
OUTSIDE = np.array([30.0, 20.0, 40.0, 80.0, 40.0, 20.0, 35.0])


def quadratic(target):
    return lambda x: -float(np.sum((np.asarray(x) - target) ** 2))


@pytest.mark.parametrize("method", ["cmaes", "tpe"])
def test_budget_constraints_and_seed(method):
    calls = []

    def f(x):
        calls.append(np.array(x))
        return quadratic(OUTSIDE)(x)
    a = METHODS[method](f, budget=37, seed=5)
    assert a.n_evals == len(a.history) == len(calls) == 37
    assert all(pso.is_feasible(x) for x in calls)
    assert a.best_value == max(r["value"] for r in a.history)
    b = METHODS[method](quadratic(OUTSIDE), budget=37, seed=5)
    assert [r["params"] for r in a.history] == [r["params"] for r in b.history]
    c = METHODS[method](quadratic(OUTSIDE), budget=37, seed=6)
    assert [r["params"] for r in a.history] != [r["params"] for r in c.history]


@pytest.mark.parametrize("method", ["cmaes", "tpe"])
def test_the_search_starts_at_the_paper_gait_and_a_known_optimum_is_found(method):
    res = METHODS[method](quadratic(INSIDE), budget=300, seed=0)
    first = np.array(res.history[0]["params"])
    if method == "tpe":   # TPE enqueues the paper gait as its first trial
        assert first.tolist() == pso.INITIAL_PARAMS.tolist()
    else:                 # CMA-ES samples its first generation around the paper gait (its x0)
        assert np.max(np.abs(first - pso.INITIAL_PARAMS)) < 30.0 and first.tolist() != pso.INITIAL_PARAMS.tolist()
    assert np.max(np.abs(res.best_params - INSIDE)) < 4.0, res.best_params
    # outside the feasible set: on the 60 deg bound and on A1 = A2, as the repaired objective says
    out = METHODS[method](quadratic(OUTSIDE), budget=300, seed=0)
    assert out.best_params[3] > 57.0 and abs(out.best_params[0] - out.best_params[1]) < 3.0


def test_cmaes_non_finite_values_count_and_the_search_goes_on():
    def f(x):
        return float("nan") if x[3] > 40 else quadratic(INSIDE)(x)
    res = cmaes.optimize(f, budget=40, seed=0)
    assert res.n_evals == 40 and np.isfinite(res.best_value)
    assert any(r["value"] == -np.inf for r in res.history)


def test_cmaes_batches_a_generation():
    batches = []

    def batch(xs):
        batches.append(len(xs))
        return [quadratic(INSIDE)(x) for x in xs]
    res = cmaes.optimize(quadratic(INSIDE), budget=20, seed=1, evaluate_batch=batch)
    assert sum(batches) == 20 and batches[0] == 9  # cma's default population of 4 + 3 ln 7 for 7 parameters
    assert res.history == cmaes.optimize(quadratic(INSIDE), budget=20, seed=1).history


def test_bound_reasons_name_the_bound_and_why():
    reasons = bound_reasons([10, 20, 20, 60], [0, 15, 60])
    assert active_constraints([10, 20, 20, 60], [0, 15, 60]) == ["A4 = 60", "lag 1 = 0", "lag 3 = 60", "A2 = A3"]
    assert reasons[0] == "A4 = 60: tail joint's amplitude on its 60 deg upper (mechanical, the prior knowledge's " \
                         "[0, 60] deg) bound"
    assert reasons[1].startswith("lag 1 = 0: phase lag 1 on its 0 deg lower bound")
    assert "non-decreasing" in reasons[3]
    assert bound_reasons([10, 15, 20, 25], [30, 15, 15]) == []


@pytest.mark.parametrize("method", ["cmaes", "tpe"])
def test_optimize_method_runs_the_real_env_in_the_default_configuration(tmp_path, capsys, method):
    out = tmp_path / method
    assert main(["optimize", "--method", method, "--budget", "3", "--seed", "0", "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    best = json.loads((out / "best_params.json").read_text())
    assert (best["configuration"], best["protocol"], best["reward_name"]) == ("bounded", "robot", "sustained")
    assert best["method"] == method and best["evaluations"] == 3 and best["seed"] == 0
    assert best["bounds"] == bound_reasons(best["amplitudes_deg"], best["phase_lags_deg"])
    history = (out / f"{method}_history.csv").read_text().splitlines()
    assert len(history) == 4 and history[0].startswith("eval,iteration,particle,value,best_value,A1")
    for name in ("best_params.json", f"{method}_history.csv", f"{method}_convergence.png", "speed_comparison.png"):
        assert f"wrote {out / name}" in printed
    assert printed.startswith({"cmaes": "CMA-ES best", "tpe": "TPE best"}[method])


def test_tpe_refuses_workers(tmp_path, capsys):
    assert main(["optimize", "--method", "tpe", "--budget", "2", "--workers", "2", "--out", str(tmp_path)]) == 2
    assert "TPE proposes one trial after another" in capsys.readouterr().err


@pytest.mark.parametrize("verb", ["train", "optimize"])
def test_help_says_the_default_is_bounded_and_paper_is_asked_by_name(verb, capsys):
    with pytest.raises(SystemExit):
        main([verb, "--help"])
    text = re.sub(r"-\s+", "-", " ".join(capsys.readouterr().out.split()))  # argparse wraps at hyphens
    assert "default: bounded, as `robofish run`" in text and "RoboFish/PikeNCPG-bounded-v0" in text
    assert "paper: the paper reproduction" in text and "RoboFish/PikeNCPG-paper-v0" in text
    assert "--protocol {robot,paper}" in text


def test_the_cli_reward_choices_are_the_env_rewards():
    import argparse

    from robofish_cosim.cli import build_parser
    from robofish_cosim.task.objective import REWARDS
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for verb in ("train", "optimize"):
        action = next(a for a in sub.choices[verb]._actions if a.dest == "reward")
        assert set(action.choices) == set(REWARDS)


def test_dqn_scales_a_thermal_observation():
    import gymnasium as gym

    from agents.dqn import OBS_SCALE, observation_scale
    from robofish_cosim.envs import PikeNCPGEnv
    assert np.array_equal(observation_scale(PikeNCPGEnv().observation_space), OBS_SCALE)
    scale = observation_scale(PikeNCPGEnv(configuration="bounded", observe_thermal=True).observation_space)
    assert scale.shape == (12,) and np.array_equal(scale[:8], OBS_SCALE) and np.all(scale[8:] == 2.0)
    assert isinstance(gym.spaces.Box(0, 1, (3,)), gym.spaces.Box)


def test_sustained_verdict_is_issue_21s_bar():
    from robofish_cosim.experiments.optimisation.optima import sustained_verdict
    paper = {"long": {"net_speed": 0.30, "saturation_fraction": [0.9, 0.9, 0.9, 0.9]}}
    fast = {"long": {"net_speed": 0.36, "saturation_fraction": [0.0, 0.1, 0.2, 0.05]}}
    v = sustained_verdict(fast, paper)
    assert v["gain"] == pytest.approx(0.2) and v["max_saturation"] == 0.2 and v["passes"]
    assert not sustained_verdict({"long": {"net_speed": 0.34, "saturation_fraction": [0] * 4}}, paper)["passes"]  # +13 %
    assert not sustained_verdict({"long": {"net_speed": 0.5, "saturation_fraction": [0, 0, 0.25, 0]}}, paper)["passes"]
    assert sustained_verdict({"long": None}, paper) is None


def test_the_long_table_and_csv_carry_the_verdict_and_the_bounds(tmp_path):
    from robofish_cosim.experiments.optimisation import optima, optima_report, seed_csv
    long = {k: None for k in optima.LONG_KEYS}
    base = {"configuration": "bounded", "seed": 0, "evaluations": 3, "search_reward": 1.0, "wall_time": 1.0,
            "curve": [1.0], "gain_last_third": 0.0, "phase_lags_deg": [30.0, 15.0, 15.0],
            "joint_amplitude_deg": [1.0] * 4, "saturation_fraction": [0.0] * 4, "thermal_equilibrium": [0.5] * 4,
            "thermal_load": [0.1] * 4, **{k: 1.0 for k in seed_csv.CSV_COLUMNS[4:]}}
    def row(method, amps, speed, sat):
        return {**base, "method": method, "amplitudes_deg": amps,
                "long": {**long, "net_speed": speed, "mean_u": speed, "v_range": 0.1, "mean_electrical_power": 5.0,
                         "cost_of_transport_electrical": 0.7, "saturation_fraction": [sat] * 4,
                         "thermal_load": [0.8] * 4, "thermal_equilibrium": [0.85] * 4,
                         "joint_amplitude_deg": [1.0] * 4, "reward": 2.0}}
    rows = [row("initial", [10, 15, 20, 25], 0.3, 0.9), row("cmaes", [10, 15, 20, 60], 0.4, 0.1)]
    table = optima_report.long_seed_table(rows)
    assert "+33%" in table[-1] and "| yes |" in table[-1] and "tail joint's amplitude on its 60 deg upper" in table[-1]
    assert "passes (>= +15%, saturation <= 20%)" in table[0]
    line = optima_report.findings(optima.configuration("bounded"), rows)[0]
    assert line.startswith("- CMA-ES in `bounded`") and "1 of 1 optima beat the paper gait's net speed by at least 15%" in line
    path = seed_csv.write_seed_csv(rows, tmp_path / "rows.csv")
    back = seed_csv.read_seed_csv(path)
    assert back[1]["long"]["thermal_equilibrium"] == [0.85] * 4 and back[1]["method"] == "cmaes"
