"""The table of docs/adaptation.md, "On estimated signals": frozen and online firmware deciding
on the true or the IMU-estimated signals (about 4 minutes on 2 cores).

    .venv/bin/python -m studies.imu_adaptation [AGENTS_DIR] [--seeds 0 1] [--scenarios adapt_actuator_fault ... calm]

AGENTS_DIR/seed<S>/agent.pt (default agents/trained, which ships seeds 0 and 1).  Each cell
is the mean true eq. 14 reward over the last 90 periods of the scenario, the firmware
(experiments/adaptation/imu_loop.py) compiled for the host, frozen or learning online, its
decisions on the pike's true mean u and v range or on the estimator's from Imu.fmu (noise
seed = the agent's seed).  Then the estimator's error per period against the true values
(mean and worst absolute error of the period's mean u and of its v range) over each run.
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from robofish_cosim.experiments.adaptation.imu_loop import run_loop
from robofish_cosim.experiments.export.host_library import build_library
from robofish_cosim.paths import SCENARIO_DIR

ROOT = Path(__file__).resolve().parent.parent
LAST = 90


def scenario_file(name: str, work: Path) -> Path:
    """scenarios/<name>.toml; "calm": adapt_actuator_fault's 330 s without its disturbance."""
    if name != "calm":
        return SCENARIO_DIR / f"{name}.toml"
    text = (SCENARIO_DIR / "adapt_actuator_fault.toml").read_text()
    p = work / "calm.toml"
    p.write_text(text[:text.index("[controller]")].replace('name = "adapt_actuator_fault"', 'name = "calm"'))
    return p


def runs(agents: Path, seeds, scenarios, work: Path, duration: float | None = None) -> dict:
    """(scenario, seed, online, signals) -> LoopResult."""
    out = {}
    for seed in seeds:
        agent = agents / f"seed{seed}" / "agent.pt"
        for online in (False, True):
            lib = build_library(agent, work / f"fw{seed}_{int(online)}", online, seed)
            for name in scenarios:
                for signals in ("true", "imu"):
                    out[name, seed, online, signals] = run_loop(scenario_file(name, work), lib, signals,
                                                                imu_seed=seed, duration=duration)
    return out


def print_tables(res: dict, seeds, scenarios) -> None:
    print("| scenario | seed | signals | frozen | online | online - frozen |")
    print("|---|---:|---|---:|---:|---:|")
    for name in scenarios:
        for signals in ("true", "imu"):
            for seed in seeds:
                f, o = (float(np.mean(res[name, seed, on, signals].reward[-LAST:])) for on in (False, True))
                print(f"| {name} | {seed} | {signals} | {f:.2f} | {o:.2f} | {o - f:+.2f} |")
            f, o = (np.mean([np.mean(res[name, s, on, signals].reward[-LAST:]) for s in seeds]) for on in (False, True))
            print(f"| {name} | mean | {signals} | {f:.2f} | {o:.2f} | {o - f:+.2f} |")
    print()
    print("| scenario | seed | run | periods | mean u: mean abs error | worst | v range: mean abs error | worst |")
    print("|---|---:|---|---:|---:|---:|---:|---:|")
    for (name, seed, online, signals), r in res.items():
        e = np.abs(r.estimated - r.true)
        run = f"{'online' if online else 'frozen'}, decides on {signals}"
        print(f"| {name} | {seed} | {run} | {len(e)} | {e[:, 0].mean():.4f} | {e[:, 0].max():.4f} | "
              f"{e[:, 1].mean():.4f} | {e[:, 1].max():.4f} |")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(prog="python -m studies.imu_adaptation", description=__doc__.split("\n\n")[0])
    ap.add_argument("agents", type=Path, nargs="?", default=ROOT / "agents" / "trained")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--scenarios", nargs="+", default=["adapt_actuator_fault", "adapt_head_on_current", "calm"],
                    help='scenarios/<name>.toml, or "calm": the fault scenario without its fault')
    ap.add_argument("--duration", type=float, default=None, help="shorter runs (s; default: the scenarios')")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="imu_adapt_") as tmp:
        results = runs(a.agents, a.seeds, a.scenarios, Path(tmp), a.duration)
    print_tables(results, a.seeds, a.scenarios)
