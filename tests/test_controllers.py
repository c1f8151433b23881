"""The "agent" controller slot: validation, greedy decisions with the env's action
semantics, the decision trace, frozen vs online weights."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from agents.dqn import load_agent
from agents.online import BestRecord, OnlineConfig, RevertSettings
from robofish_cosim.experiments.single_run.controllers import AgentController, make_controller
from robofish_cosim.envs import apply_action, feasible
from robofish_cosim.paths import SCENARIO_DIR
from robofish_cosim.experiments.single_run.run import run_scenario
from robofish_cosim.scenario import (ONLINE_KEYS, REVERT_KEYS, ScenarioError, load_scenario, parse_controller,
                                     parse_scenario)
from robofish_cosim.io.trace_reader import read_trace

AGENT = SCENARIO_DIR.parent / "agents" / "trained" / "seed0" / "agent.pt"


def agent_scenario(duration=40.0, **controller):
    return parse_scenario({"name": "agent_fault", "duration": duration,
                           "controller": {"type": "agent", "agent": str(AGENT), **controller},
                           "disturbance": [{"type": "actuator_fault", "joint": 4, "efficiency": 0.4, "start": 20.0}]})


class NoRandomness:
    """Stands in for the agent's RNG: any draw (an exploratory action) fails the test."""

    def __getattr__(self, name):
        raise AssertionError(f"the agent drew a random number ({name}): exploration is not off")


@pytest.mark.parametrize("online", [False, True])
def test_every_action_is_the_greedy_one_and_applied_as_the_env_applies_it(tmp_path, online):
    # 41 s: the last decision (period 40) is followed by a period swum, so /cpg/command,
    # sampled per step, holds what it set
    sc = agent_scenario(duration=41.0, online_learning=online)
    ctl = make_controller(sc.controller)
    ctl.agent.rng = NoRandomness()
    start = (list(ctl.start_params["amplitudes_deg"]), list(ctl.start_params["phase_lags_deg"]))
    run_scenario(sc, tmp_path, plots=False, controller=ctl)
    d = ctl.decisions
    assert [x["period"] for x in d] == list(range(10, 41, 3))  # first_decision 10, every 3
    params = start
    for x in d:
        assert x["action_index"] == int(np.argmax(x["q_values"]))
        assert x["observation"][:7] == pytest.approx(params[0] + params[1])
        if not x["reverted"]:
            a, p, violated = apply_action(params[0], params[1], x["action_index"])
            assert (x["amplitudes_deg"], x["phase_lags_deg"]) == (a.tolist(), p.tolist())
            assert x["constraint_violated"] == violated
        assert feasible(x["amplitudes_deg"], x["phase_lags_deg"])
        params = (x["amplitudes_deg"], x["phase_lags_deg"])
    # the decisions of a frozen agent are those of the saved network, recomputed independently
    if not online:
        saved = load_agent(AGENT)
        assert [saved.act(x["observation"]) for x in d] == [x["action_index"] for x in d]
    # the trace holds every decision with its reward, Q values and parameters
    tr = read_trace(tmp_path / "trace.mcap")
    tab = tr.table("/agent/decision")
    assert len(tab["t"]) == len(d) and tab["reward"] == pytest.approx([x["reward"] for x in d])
    assert tr.channels["/agent/decision"]["schema"]["properties"]["q_values"]["type"] == "array"
    cmd = tr.table("/cpg/command")
    last = d[-1]
    assert cmd["phase_lag_deg"][-1] == pytest.approx(last["phase_lags_deg"])
    assert tr.count("/controller") == len(d) + 1  # the start event + one per decision


def test_weights_change_with_online_learning_and_not_when_frozen(tmp_path):
    weights = {}
    for online in (False, True):
        ctl = make_controller(agent_scenario(duration=45.0, online_learning=online).controller)
        before = {k: v.clone() for k, v in ctl.agent.q.state_dict().items()}
        run_scenario(agent_scenario(duration=45.0), tmp_path, trace=False, plots=False,
                     controller=ctl)
        after = ctl.agent.q.state_dict()
        weights[online] = {k for k in before if not torch.equal(before[k], after[k])}
        if online:
            # one transition per decision that follows an action (not a revert); 4 gradient
            # steps each once the buffer holds learning_starts = 8
            observed = sum(not prev["reverted"] for prev in ctl.decisions[:-1])
            assert ctl.agent.online_updates == 4 * (observed - 8 + 1) > 0
            assert any(x["loss"] is not None for x in ctl.decisions)
    assert weights[False] == set()
    output_layer = set(list(load_agent(AGENT).q.state_dict())[-2:])  # the last nn.Linear's weight and bias
    assert weights[True] == output_layer  # trainable = "head": the output layer only


def test_reset_to_best_goes_back_after_a_worse_measurement_and_corrects_stale_records():
    rec = BestRecord(RevertSettings(margin=1.0, memory=3))
    good, other = ([10, 20, 30, 40], [10, 10, 10]), ([10, 20, 30, 45], [10, 10, 10])
    rec.add(*good, 5.0)
    assert rec.revert_target(*good, 5.0) is None  # at the best already
    rec.add(*other, 4.5)
    assert rec.revert_target(*other, 4.5) is None  # within the margin
    rec.add(*other, 3.0)
    assert rec.revert_target(*other, 3.0) == ([10, 20, 30, 40], [10, 10, 10])
    rec.add(*good, 1.0)  # measured again under a new condition: the old 5.0 is replaced
    assert rec.best() == (tuple(map(float, other[0] + other[1])), 3.0)
    for _ in range(3):
        rec.add(*good, 0.5)
    assert rec.best()[1] == 0.5  # older measurements are forgotten after `memory` decisions
    assert BestRecord(RevertSettings(enabled=False)).revert_target(*good, -99.0) is None


def test_scenario_validation_of_the_agent_controller(tmp_path):
    with pytest.raises(ScenarioError, match=r"x.toml: controller.agent = 'gone.pt': expected an agent file .*"
                                            + str(tmp_path / "gone.pt")):
        parse_controller({"type": "agent", "agent": "gone.pt"}, "x.toml", tmp_path)
    with pytest.raises(ScenarioError, match=r"controller.agent = '\(missing\)'"):
        parse_controller({"type": "agent"}, "x.toml")
    lone = tmp_path / "agent.pt"
    lone.write_bytes(AGENT.read_bytes())
    with pytest.raises(ScenarioError, match=r"controller.start = 'optimised': expected a best_params.json"):
        parse_controller({"type": "agent", "agent": str(lone)}, "x.toml")
    assert parse_controller({"type": "agent", "agent": str(lone), "start": "scenario"}).options["start_params"] is None
    for table, key, expected in [({"every": 0}, "controller.every = 0", "a whole number in [1, 1000]"),
                                 ({"online": {"gamma": 2}}, "controller.online.gamma = 2", "a number in [0, 1]"),
                                 ({"online": {"trainable": "body"}}, "controller.online.trainable", "'all', 'head'"),
                                 ({"revert": {"margin": -1}}, "controller.revert.margin = -1", "a number in [0, 1e+06]"),
                                 ({"start": "best"}, "controller.start = 'best'", "'optimised', 'scenario'")]:
        with pytest.raises(ScenarioError) as e:
            parse_controller({"type": "agent", "agent": str(AGENT), **table}, "x.toml")
        assert key in str(e.value) and expected in str(e.value)
    with pytest.raises(ScenarioError, match="controller.every = 3: expected nothing"):
        parse_controller({"type": "fixed", "every": 3}, "x.toml")
    # the validated keys are exactly the settings' fields
    assert set(ONLINE_KEYS) == {f.name for f in dataclasses.fields(OnlineConfig)}
    assert set(REVERT_KEYS) == {f.name for f in dataclasses.fields(RevertSettings)}


def test_the_shipped_agent_scenario_swims_with_the_agent(tmp_path):
    sc = load_scenario(SCENARIO_DIR / "agent_online.toml")
    assert sc.controller.options["online_learning"] is True
    res = run_scenario(sc, tmp_path, duration=16.0, trace=False, plots=False)
    assert isinstance(res.controller, AgentController) and len(res.controller.decisions) == 3
    assert res.status == "complete"
