"""`robofish compare SCENARIO --agent AGENT`: four controllers on the same scenario and seed.

    fixed-initial    the scenario's [cpg] parameters (the paper's initial ones), never changed
    fixed-optimised  the agent's best_params.json (DQN-optimised), never changed
    frozen-agent     the agent acting greedily from its optimised parameters, not learning
    online-agent     the same agent, same start, same settings, learning online

Both agents use the same decision rhythm and the same reset-to-best (`agents.online`),
so the frozen/online difference is the learning alone.  Every controller's whole
swimming periods are scored as the env scores a period (eq. 14 reward with the
negative-speed penalty, mean forward speed u, range of the lateral velocity v).

Per phase (cut where a disturbance starts or ends, its ramp included; the first `settle_periods` periods of a
phase and the first START_PERIODS periods of the swim from rest are skipped): mean reward,
mean u, mean range of v, mean mechanical power of the joints (from the pike's work
integrals over each period), with servos (a scenario's `servo`) the servos' mean
electrical power and each joint's fraction of the time its servo spent at its torque limit
(both from the servos' running integrals over each period: a stall-torque fault or a stuck
joint shows there), and the recovery time: seconds from the disturbance's start
until the reward, averaged over a window of one decision (`every` periods), first
reaches `fraction` of the controller's own mean reward before the disturbance ("-": not
within the phase; undefined when that reward is not positive).  A last row `final`
scores the last `final_periods` periods of the swim (fewer when the swim has fewer scored
periods: the label says how many).  A row with nothing to score, or a recovery time that
is undefined, says why in `note`.  comparison.csv holds the same rows, one per phase and
controller.
"""
from __future__ import annotations

import copy
import csv
import math
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...errors import InputError
from ...outputs import OutputFolder, atomic_path, write_json
from ...scenario import Scenario, load_scenario, parse_controller
from ...task.command import CPGCommand
from ...task.paper import JOINTS

CONTROLLER_NAMES = ("fixed-initial", "fixed-optimised", "frozen-agent", "online-agent")
START_PERIODS = 10
DEFAULT_FRACTION = 0.8
DEFAULT_FINAL_PERIODS = 90
COMPARE_OUTPUTS = ("comparison.json", "comparison.csv", "comparison.png")
SATURATION_COLUMNS = tuple(f"saturation[{i}]" for i in range(1, JOINTS + 1))
CSV_COLUMNS = ("phase", "start", "end", "controller", "mean_reward", "mean_u", "v_range", "mean_power",
               "mean_electrical_power", *SATURATION_COLUMNS, "recovery_time", "periods", "note")
#: The servos' running integrals a period's servo figures are differences of.
_SERVO_INTEGRALS = ("servo.total_electrical_energy",) + tuple(f"servo.saturated_time[{i}]" for i in range(1, JOINTS + 1))


class PeriodLog:
    """Wraps a controller and scores every whole period it sees (t at its end, u, v range, reward)."""

    def __init__(self, inner):
        self.inner = inner
        self.decision_channel = getattr(inner, "decision_channel", None)
        self.t: list[float] = []
        self.mean_u: list[float] = []
        self.v_range: list[float] = []
        self.reward: list[float] = []
        self.power: list[float] = []
        self.electrical_power: list[float] = []   # with servos only
        self.saturation: list[list[float]] = []   # with servos only: per joint
        self._work_at: tuple[float, float] | None = None  # (t, the joints' total work) at the last period's end
        self._servo_at: tuple[float, np.ndarray] | None = None  # (t, servo integrals) at the last period's end

    def start(self, system) -> None:
        idx = system.master.signal_index
        self._work_at = (system.time, self._work(system.master.signals, idx))
        if all(ref in idx for ref in _SERVO_INTEGRALS):
            self._servo_at = (system.time, self._servo_integrals(system.master.signals, idx))
        self.inner.start(system)

    @staticmethod
    def _work(row, index) -> float:
        return float(sum(row[index[f"pike.work[{i}]"]] for i in range(1, JOINTS + 1)))

    @staticmethod
    def _servo_integrals(row, index) -> np.ndarray:
        return np.array([row[index[ref]] for ref in _SERVO_INTEGRALS], float)

    def act(self, system, period):
        from ...task.objective import step_reward
        u, vr = float(np.mean(period.u)), float(np.ptp(period.v))
        self.t.append(float(period.t[-1]))
        self.mean_u.append(u)
        self.v_range.append(vr)
        self.reward.append(step_reward(u, vr)[0])
        # mean mechanical power from the pike's work integrals (task.metrics), not the sampled power
        t0, w0 = self._work_at
        t1, w1 = float(period.t[-1]), self._work(period.rows[-1], system.master.signal_index)
        self.power.append((w1 - w0) / (t1 - t0))
        self._work_at = (t1, w1)
        if self._servo_at is not None:
            # the servos' electrical power and time at the torque limit over the period, from
            # their running integrals (exact at the FMU's internal step)
            t0, s0 = self._servo_at
            s1 = self._servo_integrals(period.rows[-1], system.master.signal_index)
            rate = (s1 - s0) / (t1 - t0)
            self.electrical_power.append(float(rate[0]))
            self.saturation.append([float(x) for x in rate[1:]])
            self._servo_at = (t1, s1)
        return self.inner.act(system, period)

    def arrays(self) -> dict[str, np.ndarray]:
        out = {k: np.array(getattr(self, k)) for k in ("t", "mean_u", "v_range", "reward", "power")}
        if self.electrical_power:
            out["electrical_power"] = np.array(self.electrical_power)
            out["saturation"] = np.array(self.saturation)
        return out


@dataclass
class Comparison:
    scenario: str
    seed: int
    fraction: float
    phases: list[dict]          # {"label", "start", "end", "rows": {controller: metrics}}
    logs: dict[str, dict[str, np.ndarray]]
    boundaries: list[float]
    optimised: dict

    def to_json(self) -> dict:
        return {"scenario": self.scenario, "seed": self.seed, "recovery_fraction": self.fraction,
                "optimised_params": self.optimised, "phases": self.phases}


def _controllers(sc: Scenario, agent: Path, seed: int):
    from ..single_run.controllers import AgentController, FixedController
    from .adapt import agent_controller_table
    frozen = parse_controller(agent_controller_table(agent, False, seed, scenario=sc), "--agent")
    online = parse_controller(agent_controller_table(agent, True, seed, scenario=sc), "--agent")
    optimised = frozen.options["start_params"] or _best_params_next_to(agent)
    fixed_opt = copy.deepcopy(sc)
    fixed_opt.cpg = CPGCommand(tuple(optimised["amplitudes_deg"]), tuple(optimised["phase_lags_deg"]),
                               sc.cpg.frequency, sc.cpg.offsets_deg)
    return {"fixed-initial": (sc, FixedController()), "fixed-optimised": (fixed_opt, FixedController()),
            "frozen-agent": (sc, AgentController(frozen)), "online-agent": (sc, AgentController(online))}, \
        optimised, frozen.options["every"]


def _best_params_next_to(agent: Path) -> dict:
    from ...scenario import ScenarioError, optimised_params

    def fail(expected):
        raise ScenarioError(f"--agent {agent}: expected {expected}")
    return optimised_params(agent, fail)


def phase_table(logs: dict[str, dict[str, np.ndarray]], sc: Scenario, every: int, fraction: float,
                final_periods: int, first_decision: dict[str, int] | None = None) -> list[dict]:
    """The per-phase metrics of the module docstring, for every controller
    (`first_decision`: the period of the first decision of the controllers that decide)."""
    first_decision = first_decision or {}
    bounds = disturbance_boundaries(sc)
    cuts = [0.0] + bounds + [sc.duration]
    onset = sc.disturbances.items[0].envelope.start if sc.disturbances.items else None
    phases = []
    pre_reward = {}
    for i, (a, b) in enumerate(zip(cuts[:-1], cuts[1:])):
        rows = {}
        for name, log in logs.items():
            t = log["t"]
            idx = np.where((t > a + 1e-9) & (t <= b + 1e-9))[0]
            idx = idx[int(sc.settle_periods):] if len(idx) > sc.settle_periods else idx
            if i == 0:
                idx = idx[idx >= START_PERIODS]
            m = _metrics(log, idx)
            if not m["periods"]:
                skipped = f"the first {START_PERIODS} periods from rest are not scored"
                m["note"] = ("no whole period in the phase" if i else
                             f"no decision yet (first at period {first_decision[name]}); {skipped}"
                             if name in first_decision else skipped)
            if onset is not None and b <= onset + 1e-9:
                pre_reward[name] = m["mean_reward"]
            if onset is not None and a >= onset - 1e-9:
                pre = pre_reward.get(name)
                m["recovery_time"] = recovery_time(log, onset, b, pre, fraction, every)
                if m["recovery_time"] is None and "note" not in m:
                    m["note"] = (f"not back to {fraction:.0%} of the reward before the disturbance within the phase"
                                 if pre is not None and pre > 0 else
                                 "recovery undefined: nothing scored before the disturbance" if pre is None else
                                 "recovery undefined: no positive reward before the disturbance")
            rows[name] = m
        phases.append({"label": _label(sc, 0.5 * (a + b)), "start": a, "end": b, "rows": rows})
    scored = {name: np.arange(START_PERIODS, len(log["t"])) for name, log in logs.items()}
    n = min([final_periods] + [len(i) for i in scored.values()])
    if n > 0:
        rows = {name: _metrics(log, scored[name][len(scored[name]) - n:]) for name, log in logs.items()}
        phases.append({"label": f"final {n} periods", "start": None, "end": sc.duration, "rows": rows})
    return phases


def disturbance_boundaries(sc: Scenario) -> list[float]:
    """Starts and ends of the disturbances inside the run (a ramp belongs to its phase)."""
    times = {d.envelope.start for d in sc.disturbances.items}
    times |= {d.envelope.end for d in sc.disturbances.items if d.envelope.end is not None}
    return sorted(t for t in times if 0.0 < t < sc.duration)


def _metrics(log, idx) -> dict:
    servo = "electrical_power" in log
    if len(idx) == 0:
        m = {"mean_reward": None, "mean_u": None, "v_range": None, "mean_power": None, "periods": 0}
        return dict(m, mean_electrical_power=None, saturation=None) if servo else m
    m = {"mean_reward": float(np.mean(log["reward"][idx])), "mean_u": float(np.mean(log["mean_u"][idx])),
         "v_range": float(np.mean(log["v_range"][idx])), "mean_power": float(np.mean(log["power"][idx])),
         "periods": int(len(idx))}
    if servo:
        m["mean_electrical_power"] = float(np.mean(log["electrical_power"][idx]))
        m["saturation"] = [float(x) for x in np.mean(log["saturation"][idx], axis=0)]
    return m


def recovery_time(log, onset: float, end: float, pre: float | None, fraction: float, window: int) -> float | None:
    """Seconds from `onset` until the reward averaged over `window` periods first reaches
    `fraction * pre` (None: never before `end`, or `pre` not positive)."""
    if pre is None or not pre > 0:
        return None
    t, r = log["t"], log["reward"]
    idx = np.where((t > onset + 1e-9) & (t <= end + 1e-9))[0]
    for k in range(window - 1, len(idx)):
        if np.mean(r[idx[k - window + 1:k + 1]]) >= fraction * pre:
            return float(t[idx[k]] - onset)
    return None


def check_recovery_settings(fraction, final_periods) -> None:
    """InputError unless `fraction` (of the reward before the disturbance) is in (0, 1] and
    `final_periods` a whole number >= 1: anything else scores nothing meaningful."""
    if isinstance(fraction, bool) or not isinstance(fraction, (int, float)) or not math.isfinite(fraction) \
            or not 0 < fraction <= 1:
        raise InputError(f"--fraction {fraction!r}: expected a fraction of the reward before the disturbance, "
                         "a number in (0, 1]")
    if isinstance(final_periods, bool) or not isinstance(final_periods, int) or final_periods < 1:
        raise InputError(f"--final-periods {final_periods!r}: expected a whole number of periods >= 1")


def _label(sc: Scenario, t: float) -> str:
    return sc.phase_label(t)


def compare(scenario: Scenario | str | Path, agent: str | Path, seed: int = 0, fraction: float = DEFAULT_FRACTION,
            final_periods: int = DEFAULT_FINAL_PERIODS, out_dir: str | Path | None = None,
            progress=None, live=None) -> Comparison:
    """Run the four controllers (module docstring); writes comparison.json / .csv / .png
    into `out_dir`.  `progress(line)`, if given, gets a line as each controller starts and
    finishes.  `live`: an io.live.LiveView that shows each of the four swims in turn (as
    `run_scenario`'s; no trace is written)."""
    check_recovery_settings(fraction, final_periods)
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    agent = Path(agent)
    runs, optimised, every = _controllers(sc, agent, seed)
    if out_dir is None:
        return _compare(sc, runs, optimised, every, seed, fraction, final_periods, progress, live)
    out = Path(out_dir)
    with OutputFolder(out, COMPARE_OUTPUTS):  # checked and locked before the four runs
        result = _compare(sc, runs, optimised, every, seed, fraction, final_periods, progress, live)
        write_json(out / "comparison.json", result.to_json())
        with atomic_path(out / "comparison.csv") as tmp:
            write_csv(result, tmp)
        plot_comparison(result, out / "comparison.png", every)
    return result


def _compare(sc, runs, optimised, every, seed, fraction, final_periods, progress=None, live=None) -> Comparison:
    from ..single_run.run import run_scenario
    logs = {}
    first = {name: c.first_decision for name, (_, c) in runs.items() if hasattr(c, "first_decision")}
    for k, (name, (scn, controller)) in enumerate(runs.items(), 1):
        if progress is not None:
            progress(f"[{k}/{len(runs)}] {name}: swimming {sc.duration:g} s ...")
        t0 = time.perf_counter()
        log = PeriodLog(controller)
        with tempfile.TemporaryDirectory() as tmp:
            run_scenario(scn, tmp, trace=False, plots=False, controller=log, live=live)
        logs[name] = log.arrays()
        if progress is not None:
            progress(f"[{k}/{len(runs)}] {name}: done, {len(log.t)} periods in {time.perf_counter() - t0:.1f} s")
    return Comparison(sc.name, seed, fraction, phase_table(logs, sc, every, fraction, final_periods, first), logs,
                      disturbance_boundaries(sc), optimised)


def csv_rows(result: Comparison) -> list[dict]:
    """One row per phase and controller (`CSV_COLUMNS`; empty where there is no value)."""
    rows = []
    for ph in result.phases:
        for name, m in ph["rows"].items():
            sat = m.get("saturation") or [None] * JOINTS
            rows.append({"phase": ph["label"], "start": ph["start"], "end": ph["end"], "controller": name,
                         **{k: m.get(k) for k in CSV_COLUMNS[4:] if k not in SATURATION_COLUMNS},
                         **dict(zip(SATURATION_COLUMNS, sat))})
    return rows


def write_csv(result: Comparison, path: str | Path) -> Path:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, CSV_COLUMNS)
        w.writeheader()
        for row in csv_rows(result):
            w.writerow({k: "" if v is None else v for k, v in row.items()})
    return Path(path)


def format_table(result: Comparison) -> str:
    """The comparison as a Markdown table (one row per phase and controller)."""
    servo = any("mean_electrical_power" in m for ph in result.phases for m in ph["rows"].values())
    servo_head = " servo P (W) | at torque limit, joints 1-4 (% of time) |" if servo else ""
    lines = [f"scenario {result.scenario}, seed {result.seed}; recovery: time to {result.fraction:.0%} of the "
             "controller's own pre-disturbance reward", "",
             f"| phase | controller | mean reward | mean u (m/s) | range v (m/s) | mean P (W) |{servo_head} recovery (s) | note |",
             "|---|---|---:|---:|---:|---:|" + ("---:|---:|" if servo else "") + "---:|---|"]

    def f(x, fmt):
        return "-" if x is None else format(x, fmt)
    for ph in result.phases:
        span = f"{ph['start']:g}-{ph['end']:g} s" if ph["start"] is not None else ""
        for name, m in ph["rows"].items():
            rec = f(m.get("recovery_time"), ".0f") if "recovery_time" in m else ""
            sat = m.get("saturation")
            servo_cells = (f" {f(m.get('mean_electrical_power'), '#.3g')} | "
                           f"{'-' if sat is None else ' / '.join(f'{100 * x:.0f}' for x in sat)} |") if servo else ""
            lines.append(f"| {ph['label']} {span} | {name} | {f(m['mean_reward'], '.2f')} | {f(m['mean_u'], '#.3g')} | "
                         f"{f(m['v_range'], '#.3g')} | {f(m.get('mean_power'), '#.3g')} |{servo_cells} {rec} | "
                         f"{m.get('note', '')} |")
    return "\n".join(lines)


def plot_comparison(result: Comparison, png: Path, every: int) -> Path:
    """Reward per period (averaged over one decision) and mean u of the four controllers."""
    from ...figures import pyplot, write_figure
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    k = np.ones(every) / every
    for name, log in result.logs.items():
        if len(log["t"]) >= every:
            a1.plot(log["t"][every - 1:], np.convolve(log["reward"], k, mode="valid"), lw=1, label=name)
            a2.plot(log["t"][every - 1:], np.convolve(log["mean_u"], k, mode="valid"), lw=1, label=name)
    for ax in (a1, a2):
        for b in result.boundaries:
            ax.axvline(b, color="gray", ls="--", lw=0.8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=4)
    a1.set_ylabel(f"reward (mean of {every} periods)")
    a2.set_ylabel("mean u (m/s)")
    a2.set_xlabel("t (s)")
    a1.set_title(f"{result.scenario}: four controllers, seed {result.seed}", fontsize=9)
    write_figure(fig, png, dpi=110)
    return png


def main(args, live=None) -> int:
    out = args.out or f"out/compare_{Path(args.scenario).stem}"
    result = compare(args.scenario, args.agent, args.seed, args.fraction, args.final_periods, out,
                     progress=lambda line: print(line, flush=True), live=live)
    print(format_table(result))
    for name in ("comparison.json", "comparison.csv", "comparison.png"):
        print(f"wrote {Path(out) / name}")
    return 0
