"""`robofish adapt` and `robofish compare`: outputs, and the regression guard of the online
method on the actuator fault (docs/adaptation.md)."""
from __future__ import annotations

import json
import re

import pytest
import torch

from agents.online import load_agent
from robofish_cosim.cli import main as cli
from robofish_cosim.experiments.adaptation.compare import CONTROLLER_NAMES, recovery_time
from robofish_cosim.envs import PikeNCPGEnv
from robofish_cosim.paths import SCENARIO_DIR
from robofish_cosim.scenario import parse_scenario
from robofish_cosim.io.trace_reader import read_trace

AGENT = SCENARIO_DIR.parent / "agents" / "trained" / "seed0" / "agent.pt"  # `robofish train --seed 0`


def short_fault_scenario(tmp_path, duration=45.0):
    p = tmp_path / "short_fault.toml"
    p.write_text(f'name = "short_fault"\nduration = {duration}\nconfiguration = "paper"\n'
                 '[[disturbance]]\ntype = "actuator_fault"\njoint = 4\nefficiency = 0.4\nstart = 20.0\n')
    return p


def test_adapt_writes_trace_agent_and_best_parameters(tmp_path, capsys):
    out = tmp_path / "out"
    assert cli(["adapt", str(short_fault_scenario(tmp_path)), "--agent", str(AGENT), "--out", str(out),
                "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "online updates" in printed
    assert re.search(r"best at the end: A = \[[\d., ]+\] deg, lags = \[[\d., ]+\] deg, reward -?\d+\.\d\d$", printed,
                     re.M), printed
    for f in ("trace.mcap", "summary.json", "agent_adapted.pt", "best_params.json", "adaptation.png"):
        assert (out / f).stat().st_size > 300, f
    tr = read_trace(out / "trace.mcap")
    assert tr.complete
    dec = tr.table("/agent/decision")
    assert len(dec["t"]) == 12 and all(dec["online_learning"])
    assert sum(x is not None for x in dec["loss"]) >= 3 and dec["online_updates"][-1] > 0
    assert dec["q_values"].shape == (12, 15) and dec["amplitudes_deg"].shape == (12, 4)
    settings = json.loads(tr.metadata["adaptation"]["online"])
    assert settings["trainable"] == "head" and settings["learning_rate"] == 2e-3
    # the adapted agent is the one that learned, and it reloads with its online settings
    adapted = load_agent(out / "agent_adapted.pt", online=True)
    assert adapted.online.gamma == 0.0 and adapted.online_updates == 0
    original = load_agent(AGENT)
    assert any(not torch.equal(v, original.q.state_dict()[k]) for k, v in adapted.q.state_dict().items())
    best = json.loads((out / "best_params.json").read_text())
    # the best on record is at least the latest measurement of each of the last three decisions'
    # parameters (a parameter set measured again keeps its latest reward, agents/online.py BestRecord)
    latest = {tuple(o[:7]): r for o, r in zip(dec["observation"].tolist(), dec["reward"].tolist())}
    last = [latest[tuple(o[:7])] for o in dec["observation"][-3:].tolist()]
    assert len(best["amplitudes_deg"]) == 4 and best["reward"] >= max(last) - 1e-9


def test_adapt_names_a_missing_agent(tmp_path, capsys):
    assert cli(["adapt", str(short_fault_scenario(tmp_path)), "--agent", "nowhere/agent.pt", "--out",
                str(tmp_path / "o"), "--quiet"]) == 2
    assert "--agent: controller.agent = 'nowhere/agent.pt': expected an agent file" in capsys.readouterr().err


def test_the_best_parameters_differ_under_the_actuator_fault():
    """Adaptation has something to win: the calm optimum (PSO, docs/adaptation.md) loses to
    the fault's optimum under the fault, and the other way round in calm water (the paper
    configuration, where docs/adaptation.md found those optima)."""
    calm_opt = ([56, 60, 60, 60], [60, 39, 60])
    fault_opt = ([56, 56, 60, 60], [60, 60, 12])
    calm = PikeNCPGEnv()
    fault = PikeNCPGEnv(scenario=parse_scenario({"name": "fault", "duration": 100.0, "configuration": "paper",
                                                 "disturbance": [
        {"type": "actuator_fault", "joint": 4, "efficiency": 0.4}]}))
    assert calm.evaluate(*calm_opt)[0] > calm.evaluate(*fault_opt)[0] + 10
    assert fault.evaluate(*fault_opt)[0] > fault.evaluate(*calm_opt)[0] + 10
    calm.close()
    fault.close()


def test_recovery_time_is_the_first_window_at_the_fraction():
    import numpy as np
    log = {"t": np.arange(1.0, 11.0), "reward": np.array([10, 10, 0, 0, 4, 9, 9, 9, 2, 9.0])}
    assert recovery_time(log, 2.0, 10.0, 10.0, 0.8, 2) == pytest.approx(5.0)  # periods ending 6 and 7 s
    assert recovery_time(log, 2.0, 10.0, 10.0, 0.95, 1) is None
    assert recovery_time(log, 2.0, 10.0, -1.0, 0.8, 1) is None


def test_online_agent_beats_the_frozen_agent_after_the_actuator_fault(tmp_path, capsys):
    """Regression guard (seed 0 of docs/adaptation.md): same scenario, seed, agent, start and
    reset-to-best for both; only the learning differs."""
    assert cli(["compare", str(SCENARIO_DIR / "adapt_actuator_fault.toml"), "--agent", str(AGENT),
                "--seed", "0", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "| online-agent |" in printed and (tmp_path / "comparison.png").stat().st_size > 1000
    result = json.loads((tmp_path / "comparison.json").read_text())
    before, fault, final = result["phases"]
    assert set(final["rows"]) == set(CONTROLLER_NAMES)
    assert fault["label"].startswith("joint 4 at 40 %") and fault["start"] == 30.0
    rows = final["rows"]
    # before the fault the frozen and online agents swim alike, at the optimised parameters
    assert before["rows"]["online-agent"]["mean_reward"] == pytest.approx(
        before["rows"]["frozen-agent"]["mean_reward"], abs=1.0)
    assert before["rows"]["fixed-optimised"]["mean_reward"] > before["rows"]["fixed-initial"]["mean_reward"] + 20
    # after it the online agent ends clearly better than the frozen one and the fixed parameters
    assert rows["online-agent"]["mean_reward"] > rows["frozen-agent"]["mean_reward"] + 4.0
    assert rows["online-agent"]["mean_reward"] > rows["fixed-optimised"]["mean_reward"] + 4.0
    assert fault["rows"]["online-agent"]["mean_reward"] > fault["rows"]["frozen-agent"]["mean_reward"]
