"""Rough edges a new user hit: steady re-measured optimum in every output of `optimize` and
`train`, progress and the files named on the console, the convergence plot; `compare`'s
CSV, power column, progress and honest rows; `run`'s drift on the console and robust power
axis; the env's rgb_array frames."""
from __future__ import annotations

import json
import re

import numpy as np
import pytest

from robofish_cosim.cli import main
from robofish_cosim.cosim.fish import PikeSystem
from robofish_cosim.task.command import CPGCommand

LONG_NUMBER = re.compile(r"\d\.\d{5,}")  # a full-precision float on the console


def steady(amps, lags):
    """The optimum's swim measured apart from the code under test: from rest, 20 periods
    settled, one measured (studies/results.py); powers from the pike's work integrals over
    the period, the cost of transport over the head's displacement in it (still water)."""
    with PikeSystem(cpg=CPGCommand(tuple(amps), tuple(lags), 1.0)) as fish:
        fish.run_periods(20, record=False)
        m = fish.master
        start = {k: m.value(f"pike.{k}") for k in ("x", "y", "hydro_work")}
        work0 = [m.value(f"pike.{w}[{i}]") for w in ("work", "positive_work") for i in range(1, 5)]
        swim = fish.run_periods(1)
        end = {k: m.value(f"pike.{k}") for k in ("x", "y", "hydro_work")}
        work1 = [m.value(f"pike.{w}[{i}]") for w in ("work", "positive_work") for i in range(1, 5)]
        mass = fish.fish_mass()
    u, vr = float(swim.u.mean()), float(np.ptp(swim.v))
    dw = np.subtract(work1, work0)  # over 1 s
    net = float(np.hypot(end["x"] - start["x"], end["y"] - start["y"]))
    return {"reward": 200 * u ** 2 - 100 * vr, "mean_u": u, "v_range": vr, "mean_power": float(dw[:4].sum()),
            "mean_positive_power": float(dw[4:].sum()), "mean_dissipated_power": end["hydro_work"] - start["hydro_work"],
            "net_speed": net, "cost_of_transport": float(dw[4:].sum()) / (mass * 9.81 * net)}


def assert_steady(best):
    ref = steady(best["amplitudes_deg"], best["phase_lags_deg"])
    for k, v in ref.items():
        assert best[k] == pytest.approx(v, rel=1e-6, abs=1e-9), k
    assert best["measured"]["settle_periods"] == 20 and best["measured"]["measure_periods"] == 1


def test_optimize_reports_the_steady_optimum_everywhere(tmp_path, capsys):
    out = tmp_path / "pso"
    # the paper reproduction, whose steady swim `steady` measures apart
    assert main(["optimize", "--configuration", "paper", "--budget", "12", "--seed", "1", "--out", str(out),
                 "--quiet"]) == 0
    printed = capsys.readouterr().out
    best = json.loads((out / "best_params.json").read_text())
    assert_steady(best)
    history = (out / "pso_history.csv").read_text().splitlines()
    assert max(float(r.split(",")[4]) for r in history[1:]) == pytest.approx(best["search_reward"])
    for name in ("best_params.json", "pso_history.csv", "pso_convergence.png", "speed_comparison.png"):
        assert f"wrote {out / name}" in printed, name
        assert (out / name).stat().st_size > 0
    assert (out / "pso_convergence.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"reward {best['reward']:.2f}" in printed and f"u = {best['mean_u']:#.3g} m/s" in printed
    assert not LONG_NUMBER.search(printed), printed


def test_optimize_shows_progress_unless_quiet(tmp_path, capsys):
    assert main(["optimize", "--budget", "3", "--out", str(tmp_path / "a")]) == 0
    assert "3/3" in capsys.readouterr().err


def test_env_renders_rgb_array_frames_of_the_moving_body():
    import warnings

    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    from robofish_cosim.envs import ENV_ID_PAPER, PikeNCPGEnv
    from robofish_cosim.envs.frame import RENDER_SIZE
    env = gym.make(ENV_ID_PAPER, settle_periods=0.5, warmup_periods=3.0, render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []
    assert "rgb_array" in env.metadata["render_modes"]
    env.reset(seed=0)
    first = env.render()
    assert first.shape == (*RENDER_SIZE, 3) and first.dtype == np.uint8
    env.step(6)
    second = env.render()
    assert second.shape == first.shape and np.mean(first != second) > 0.001  # the body moved
    env.close()
    with pytest.raises(ValueError, match="render_mode = 'human'"):
        PikeNCPGEnv(render_mode="human")


def test_compare_progress_csv_power_capped_final_row_and_reasons(tmp_path, capsys):
    import csv

    from robofish_cosim.experiments.adaptation.compare import CONTROLLER_NAMES
    from robofish_cosim.paths import SCENARIO_DIR
    agent = SCENARIO_DIR.parent / "agents" / "trained" / "seed0" / "agent.pt"
    sc = tmp_path / "short.toml"
    sc.write_text('name = "short"\nduration = 30.0\n'
                  '[[disturbance]]\ntype = "actuator_fault"\njoint = 4\nefficiency = 0.4\nstart = 8.0\n')
    out = tmp_path / "cmp"
    assert main(["compare", str(sc), "--agent", str(agent), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    for k, name in enumerate(CONTROLLER_NAMES, 1):
        assert f"[{k}/4] {name}: swimming 30 s" in printed and f"[{k}/4] {name}: done, 30 periods" in printed
    for f in ("comparison.json", "comparison.csv", "comparison.png"):
        assert f"wrote {out / f}" in printed
    result = json.loads((out / "comparison.json").read_text())
    labels = [ph["label"] for ph in result["phases"]]
    assert labels[-1] == "final 20 periods" and not any("90" in x for x in labels)  # 30 run, 10 not scored
    before = result["phases"][0]["rows"]
    assert before["online-agent"]["note"].startswith("no decision yet (first at period 10)")
    assert "no decision" not in before["fixed-initial"]["note"]
    fault = result["phases"][1]["rows"]
    assert all(m["mean_power"] > 0.5 for m in fault.values())
    assert "recovery undefined: nothing scored before the disturbance" in fault["online-agent"]["note"]
    with open(out / "comparison.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4 * len(labels)
    fault_csv = [r for r in rows if r["start"] == "8.0"]
    assert {r["controller"] for r in fault_csv} == set(CONTROLLER_NAMES)
    assert all(float(r["mean_power"]) == pytest.approx(fault[r["controller"]]["mean_power"]) for r in fault_csv)
    assert "| mean P (W) |" in printed and not LONG_NUMBER.search(printed.split("wrote")[0])


def test_run_prints_the_drift_of_a_cross_current(tmp_path, capsys):
    from robofish_cosim.paths import SCENARIO_DIR
    out = tmp_path / "cc"
    assert main(["run", str(SCENARIO_DIR / "cross_current.toml"), "--out", str(out), "--quiet", "--no-trace"]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if "drift = " in ln]
    phases = json.loads((out / "summary.json").read_text())["phases"]
    assert len(lines) == len(phases) == 3
    for ln, ph in zip(lines, phases):  # heading 0: across it is the world's y
        assert f"drift = {ph['mean_ground_velocity'][1]:+.3f} m/s" in ln
    assert float(lines[-1].split("drift = ")[1].split()[0]) > 0.03  # the current pushes the fish sideways


def test_power_axis_ignores_the_start_up_spike():
    from robofish_cosim.figures.run_plots import robust_limits
    t = np.linspace(0, 10, 1001)
    power = 2 + 3 * np.sin(2 * np.pi * t)
    power[5] = 80.0  # the start-up spike
    lo, hi = robust_limits(t, power)
    assert -1.7 < lo < -1.0 and 5.0 < hi < 5.7  # the swing of the power, not the spike
    assert robust_limits(t[t > 1], power[t > 1]) is None  # nothing to clip: matplotlib's own limits
