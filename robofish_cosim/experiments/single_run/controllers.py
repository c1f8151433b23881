"""Controllers: what acts on the CPG command once per swimming period during a run.

A controller has `start(system)` (called once before the first step) and
`act(system, period) -> dict | None`, called after each swimming period with that
period's recorded `Swim`; it may call `system.set_cpg(...)` and returns a description
of its decision for the trace's /controller channel (None: nothing to report).  A
controller with a `decision_channel` (an `io.channels.EventChannel`) also gets every decision
written there in full.

Types are looked up in `CONTROLLERS` by the scenario's `controller.type`:

- "fixed": keeps the scenario's CPG command (start values and schedule).
- "agent": a trained DQN agent (`agents/dqn.py`) acting greedily (exploration off)
  every `every` periods, with or without online learning (`agents/online.py`).
"""
from __future__ import annotations

from typing import Callable

import numpy as np
from ...scenario.schema import DEFAULT_EVERY, DEFAULT_FIRST_DECISION


class ControllerUnavailable(RuntimeError):
    """The scenario names a controller type that is not implemented (yet)."""


class FixedController:
    """Keeps the CPG command as the scenario sets it (start values and schedule)."""

    type = "fixed"

    def __init__(self, spec=None):
        self.spec = spec

    def start(self, system) -> None:
        pass

    def act(self, system, period) -> dict | None:
        return None


class AgentController:
    """A trained DQN agent on the CPG, once every `every` swimming periods, exploration off.

    Each decision: the observation the env builds (commanded amplitudes, lags, mean
    forward speed u over the period just swum), the reward of that period (eq. 14, the
    env's negative-speed penalty), then the agent's greedy action, applied with the env's
    action semantics and prior-knowledge constraints (`robofish_cosim.envs.apply_action`).
    With `every` = 3 (the default) a decision sees what an env step sees: the parameters
    set three periods ago, settled for two periods, measured over the third.

    With online learning the transition (previous observation, action, this reward, this
    observation) goes to `DQNAgent.observe` (settings: `agents.dqn.OnlineConfig`).  With
    or without it, the reset-to-best of `agents.online` may send the CPG back to the best
    parameters on record instead of applying the action (`revert.enabled = false` turns it
    off).  Options (a scenario's [controller] table, validated by `robofish_cosim.scenario`):

        agent            path of agent.pt (required)
        online_learning  learn while swimming (default false: a frozen agent)
        every            periods per decision (default 3)
        first_decision   periods swum before the first decision (default 10: from rest
                         the speed needs several periods to settle)
        start_params     {"amplitudes_deg", "phase_lags_deg"} set at the start (the
                         scenario loader fills it from best_params.json with start =
                         "optimised"), or None to keep the scenario's [cpg]
        online           OnlineConfig fields, revert: RevertSettings fields

    Torch runs on one thread (`torch.set_num_threads(1)`): for this small network that is
    fastest; more threads made an online run ten times slower on two cores.
    """

    type = "agent"

    def __init__(self, spec=None):
        import torch
        from agents.online import OnlineConfig, load_agent
        from agents.online import BestRecord, RevertSettings
        opts = dict(spec.options if spec is not None else {})
        torch.set_num_threads(1)
        self.agent_path = opts["agent"]
        self.agent = load_agent(self.agent_path)
        self.online_learning = bool(opts.get("online_learning", False))
        if self.online_learning:
            self.agent.enable_online(OnlineConfig(**opts.get("online", {})))
        self.every = int(opts.get("every", DEFAULT_EVERY))
        self.first_decision = int(opts.get("first_decision", DEFAULT_FIRST_DECISION))
        self.start_params = opts.get("start_params")
        self.record = BestRecord(RevertSettings(**opts.get("revert", {})))
        self.decision_channel = decision_channel()
        self.periods = 0
        self.decisions: list[dict] = []
        self._last: tuple[np.ndarray, int | None] | None = None

    def start(self, system) -> None:
        if self.start_params is not None:
            system.set_cpg(amplitudes_deg=self.start_params["amplitudes_deg"],
                           phase_lags_deg=self.start_params["phase_lags_deg"])
        self.periods = 0
        self._last = None

    def act(self, system, period) -> dict | None:
        from ...task.objective import action_meaning, apply_action, observation_of, step_reward
        self.periods += 1
        if self.periods < self.first_decision or (self.periods - self.first_decision) % self.every:
            return None
        cmd = system.command
        mean_u, v_range = float(np.mean(period.u)), float(np.ptp(period.v))
        reward, terminated = step_reward(mean_u, v_range)
        obs = observation_of(cmd.amplitudes_deg, cmd.phase_lags_deg, mean_u)
        loss = None
        if self.online_learning and self._last is not None and self._last[1] is not None:
            loss = self.agent.observe(self._last[0], self._last[1], reward, obs, terminated)
        self.record.add(cmd.amplitudes_deg, cmd.phase_lags_deg, reward)
        q = self.agent.q_values(obs)
        action = self.agent.act(obs)  # greedy: epsilon = 0
        target = self.record.revert_target(cmd.amplitudes_deg, cmd.phase_lags_deg, reward)
        if target is not None:  # reset-to-best: the decision is the revert, not one of the 15 actions
            amps, lags, violated = np.array(target[0]), np.array(target[1]), False
            action_name = "revert to best"
        else:
            amps, lags, violated = apply_action(cmd.amplitudes_deg, cmd.phase_lags_deg, action)
            action_name = action_meaning(action)
        if not (np.array_equal(amps, cmd.amplitudes_deg) and np.array_equal(lags, cmd.phase_lags_deg)):
            system.set_cpg(amplitudes_deg=amps, phase_lags_deg=lags)
        self._last = (obs, action if target is None else None)
        best = self.record.best()
        decision = {"t": float(system.time), "period": self.periods, "observation": obs.tolist(),
                    "reward": reward, "mean_u": mean_u, "v_range": v_range,
                    "q_values": q.tolist(), "greedy_action": int(np.argmax(q)), "action_index": action,
                    "action": action_name, "reverted": target is not None, "constraint_violated": bool(violated),
                    "amplitudes_deg": [float(a) for a in amps], "phase_lags_deg": [float(p) for p in lags],
                    "online_learning": self.online_learning, "loss": loss,
                    "online_updates": self.agent.online_updates,
                    "best_reward": best[1] if best else None}
        self.decisions.append(decision)
        return decision


def decision_channel():
    """The trace channel of an agent's decisions (declared JSON Schema)."""
    from ...io.channels import EventChannel
    num, arr = {"type": ["number", "null"]}, {"type": "array", "items": {"type": "number"}}
    return EventChannel("/agent/decision", "robofish.AgentDecision",
                        "DQN agent decisions: observation, reward of the period, Q values, action, learning", {
                            "t": {**num, "description": "simulation time of the decision (s)"},
                            "period": {"type": "integer", "description": "swimming periods since the start"},
                            "observation": {**arr, "description": "amplitudes (deg), lags (deg), mean u (m/s)"},
                            "reward": {**num, "description": "reward of the period just swum (eq. 14)"},
                            "mean_u": {**num, "description": "mean forward speed of the period (m/s)"},
                            "v_range": {**num, "description": "range of the lateral velocity (m/s)"},
                            "q_values": {**arr, "description": "Q(observation, .) before acting"},
                            "greedy_action": {"type": "integer", "description": "argmax of q_values"},
                            "action_index": {"type": "integer", "description": "the agent's (greedy) action (0..14)"},
                            "action": {"type": "string", "description": "its meaning, or 'revert to best'"},
                            "reverted": {"type": "boolean", "description": "reset-to-best instead of the action"},
                            "constraint_violated": {"type": "boolean",
                                                    "description": "the action broke the prior knowledge"},
                            "amplitudes_deg": {**arr, "description": "commanded amplitudes after the decision"},
                            "phase_lags_deg": {**arr, "description": "phase lags after the decision"},
                            "online_learning": {"type": "boolean", "description": "the agent learns online"},
                            "loss": {**num, "description": "mean TD loss of this decision's updates"},
                            "online_updates": {"type": "integer", "description": "gradient steps so far"},
                            "best_reward": {**num, "description": "reward of the best parameters on record"},
                        })


CONTROLLERS: dict[str, Callable] = {"fixed": FixedController, "agent": AgentController}


def make_controller(spec):
    """The controller a scenario's [controller] table asks for."""
    try:
        factory = CONTROLLERS[spec.type]
    except KeyError:
        raise ControllerUnavailable(f"controller type '{spec.type}' is unknown (known: {', '.join(CONTROLLERS)})") from None
    return factory(spec)
