"""`robofish train` (DQN) and `robofish optimize --method pso` end to end on the real env, and
the training curve (Fig. 6) it draws."""
from __future__ import annotations

import csv
import json

import pytest
import torch

from agents import dqn
from robofish_cosim.cli import main
from robofish_cosim.figures.training import plot_training_curve, read_training_csv
from test_rough_edges import assert_steady
from toy_env import make_toy

OUTPUTS = ("agent.pt", "best_params.json", "training.csv", "training_curve.png", "speed_comparison.png")


def _rows_without_wall_time(path):
    with open(path) as f:
        return [{k: v for k, v in row.items() if k != "wall_time"} for row in csv.DictReader(f)]


def test_dqn_smoke_run_writes_everything_and_is_reproducible(tmp_path, capsys):
    runs = []
    early = tmp_path / "early.json"  # updates from the 21st step: two episodes train
    early.write_text('{"learning_starts": 20}')
    for k in range(2):
        out = tmp_path / f"run{k}"
        # the paper reproduction, whose steady swim assert_steady measures apart
        assert main(["train", "--configuration", "paper", "--episodes", "2", "--hyperparameters", str(early), "--seed", "3", "--out", str(out),
                     "--quiet"]) == 0
        printed = capsys.readouterr().out
        for name in OUTPUTS:
            assert (out / name).stat().st_size > 0, name
            assert f"wrote {out / name}" in printed, name
        runs.append(out)
    assert _rows_without_wall_time(runs[0] / "training.csv") == _rows_without_wall_time(runs[1] / "training.csv")
    a, b = (torch.load(r / "agent.pt", weights_only=False) for r in runs)
    wa, wb = a["q_state_dict"], b["q_state_dict"]
    assert wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)
    best = json.loads((runs[0] / "best_params.json").read_text())
    assert len(best["amplitudes_deg"]) == 4 and len(best["phase_lags_deg"]) == 3
    # speed, range, power and cost of transport of the optimum in a steady swim
    assert_steady(best)
    assert best["seed"] == 3 and best["episodes"] == 2 and best["search_reward"] is not None
    assert f"reward {best['reward']:.2f}, u = {best['mean_u']:#.3g} m/s" in printed


def test_train_defaults_to_the_bounded_configuration_with_the_robot_protocol(tmp_path, capsys):
    out = tmp_path / "default"
    early = tmp_path / "early.json"   # updates from the 11th step: one episode trains
    early.write_text('{"learning_starts": 10}')
    assert main(["train", "--episodes", "1", "--hyperparameters", str(early), "--seed", "0", "--out", str(out),
                 "--quiet"]) == 0
    best = json.loads((out / "best_params.json").read_text())
    assert (best["configuration"], best["protocol"], best["reward_name"]) == ("bounded", "robot", "sustained")
    from robofish_cosim.experiments.optimisation.constraints import bound_reasons
    assert best["bounds"] == bound_reasons(best["amplitudes_deg"], best["phase_lags_deg"])
    # the sustained figures of a servo-driven swim
    assert len(best["saturation_fraction"]) == 4 and len(best["thermal_equilibrium"]) == 4
    assert best["mean_electrical_power"] > 0
    assert "deprecat" not in capsys.readouterr().err.lower()


def test_training_curve_from_the_csv(tmp_path):
    res = dqn.train(make_toy(), dqn.DQNConfig(episodes=6, learning_starts=20, batch_size=16, progress=False),
                    tmp_path)
    cols = read_training_csv(res.files["csv"])
    assert cols["episode"].tolist() == list(range(6)) and cols["return"].tolist() == res.episode_returns
    png = plot_training_curve(res.files["csv"], tmp_path / "fig" / "curve.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_dqn_and_pso_beat_the_initial_parameters(tmp_path):
    from robofish_cosim.envs import PikeNCPGEnv
    env = PikeNCPGEnv()  # the paper reproduction, asked for by name below
    initial, _ = env.evaluate([10, 15, 20, 25], [30, 15, 15])
    env.close()
    assert main(["train", "--configuration", "paper", "--episodes", "15", "--seed", "0", "--out", str(tmp_path / "dqn"),
                 "--quiet"]) == 0
    dqn = json.loads((tmp_path / "dqn" / "best_params.json").read_text())
    assert dqn["reward"] > initial + 5.0, (dqn["reward"], initial)
    assert main(["optimize", "--configuration", "paper", "--method", "pso", "--budget", "150", "--seed", "0",
                 "--out", str(tmp_path / "pso")]) == 0
    pso = json.loads((tmp_path / "pso" / "best_params.json").read_text())
    assert pso["reward"] > initial + 5.0, (pso["reward"], initial)
    assert pso["evaluations"] == 150
