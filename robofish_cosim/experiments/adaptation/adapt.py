"""`robofish adapt SCENARIO --agent AGENT`: one continuous swim with online learning.

The scenario's disturbances, FMUs and parameters; its controller replaced by the trained
agent with online learning on (exploration off: every action is the greedy one; settings
`agents.online.OnlineConfig` and `agents.online.RevertSettings`, documented there and
measured in docs/adaptation.md).  Writes into the output folder:

    trace.mcap          the signals, the /controller events and /agent/decision (observation,
                        reward, Q values, action, loss, parameters, best reward of each decision)
    summary.json        as `robofish run` (per disturbance phase)
    agent_adapted.pt    the agent after the swim (load_agent reads it; it keeps the online settings)
    best_params.json    the best parameters on record at the end (measured under the last condition)
    adaptation.png      reward and CPG parameters per decision
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from ...outputs import write_json
from ...scenario import Scenario, load_scenario, parse_controller

ADAPT_OUTPUTS = ("agent_adapted.pt", "best_params.json", "adaptation.png")


def agent_controller_table(agent: str | Path, online_learning: bool, seed: int = 0, every: int | None = None,
                           start: str | None = None, scenario: Scenario | None = None) -> dict[str, Any]:
    """A [controller] table for `agent`: the scenario's own agent options (if it names an
    agent) with the agent, online learning, seed and optional every/start replaced."""
    base = dict(scenario.controller.options) if scenario is not None and scenario.controller.type == "agent" else {}
    table: dict[str, Any] = {"type": "agent", "agent": str(agent), "online_learning": online_learning,
                             "online": dict(base.get("online", {}), seed=seed), "revert": base.get("revert", {})}
    for key in ("every", "first_decision", "start"):
        if key in base:
            table[key] = base[key]
    if every is not None:
        table["every"] = every
    if start is not None:
        table["start"] = start
    return table


def adapt(scenario: Scenario | str | Path, agent: str | Path, out_dir: str | Path, seed: int = 0,
          every: int | None = None, start: str | None = None, on_period=None, live=None):
    """Swim `scenario` with `agent` learning online; returns the run's `RunResult` (`live`:
    an io.live.LiveView, as `run_scenario`'s)."""
    from ..single_run.controllers import AgentController
    from ..single_run.run import run_scenario
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    spec = parse_controller(agent_controller_table(agent, True, seed, every, start, sc), "--agent")
    controller = AgentController(spec)
    out = Path(out_dir)
    settings = {"agent": str(agent), "seed": seed, "every": controller.every,
                "first_decision": controller.first_decision, "start_params": controller.start_params,
                "online": vars(controller.agent.online), "revert": vars(controller.record.settings)}

    def finish(out: Path) -> list[Path]:  # written before summary.json, which lists them
        files = [controller.agent.save(out / "agent_adapted.pt")]
        best = controller.record.best_params()
        files.append(write_json(out / "best_params.json", dict(best or {}, source="robofish adapt", **settings)))
        if controller.decisions:
            files.append(plot_decisions(controller.decisions, out / "adaptation.png", sc))
        return files
    return run_scenario(sc, out, on_period=on_period, controller=controller, metadata={"adaptation": settings},
                        finish=finish, outputs=ADAPT_OUTPUTS, live=live)


def plot_decisions(decisions: list[dict], png: Path, sc: Scenario) -> Path:
    """Reward and CPG parameters per decision, disturbance boundaries marked."""
    from ...figures import pyplot, write_figure
    plt = pyplot()
    import numpy as np
    t = np.array([d["t"] for d in decisions])
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    a1.plot(t, [d["reward"] for d in decisions], ".-", lw=0.7, ms=3, label="reward of the period")
    a1.plot(t, [d["best_reward"] for d in decisions], lw=1, label="best on record")
    rev = [d["t"] for d in decisions if d["reverted"]]
    a1.plot(rev, [d["reward"] for d in decisions if d["reverted"]], "x", color="tab:red", label="revert to best")
    amps, lags = np.array([d["amplitudes_deg"] for d in decisions]), np.array([d["phase_lags_deg"] for d in decisions])
    for i in range(4):
        a2.step(t, amps[:, i], where="post", label=f"A{i + 1}")
    for i in range(3):
        a3.step(t, lags[:, i], where="post", label=f"lag {i + 1}")
    for ax in (a1, a2, a3):
        for b in sc.disturbances.phase_boundaries(sc.duration):
            ax.axvline(b, color="gray", ls="--", lw=0.8)
        ax.legend(fontsize=7, ncol=4)
        ax.grid(alpha=0.3)
    a1.set_ylabel("reward")
    a2.set_ylabel("amplitude (deg)")
    a3.set_ylabel("phase lag (deg)")
    a3.set_xlabel("t (s)")
    a1.set_title(f"{sc.name}: online adaptation, one decision every {decisions[1]['period'] - decisions[0]['period'] if len(decisions) > 1 else 1} periods",
                 fontsize=9)
    write_figure(fig, png, dpi=110)
    return png
