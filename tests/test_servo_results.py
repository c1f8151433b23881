"""Results with the servo in the loop (issue 11 point 6): the steady re-measurement of an
optimum per model configuration (robofish_cosim/experiments/optimisation/optima.py), studies/results.py
end to end at a tiny budget, and `robofish compare` on the servo-fault scenario."""
from __future__ import annotations

import csv
import importlib.util
import json
import math
from pathlib import Path

import gymnasium as gym
import pytest

from robofish_cosim.cli import main as cli
from robofish_cosim.cosim.configurations import BOUNDED_COEFFICIENTS, PAPER as PAPER_NAME, UNSTEADY_FIN
from robofish_cosim.cosim.configurations import configuration as model_configuration
from robofish_cosim.envs import ENV_ID_BOUNDED, ENV_ID_DEFAULT
from robofish_cosim.errors import InputError
from robofish_cosim.experiments.optimisation import constraints, optima, optima_report
from robofish_cosim.experiments.adaptation.compare import CONTROLLER_NAMES
from robofish_cosim.paths import SCENARIO_DIR
from robofish_cosim.scenario import ScenarioError

ROOT = Path(__file__).resolve().parent.parent
AGENT = ROOT / "agents" / "trained" / "seed0" / "agent.pt"
PAPER = ((10, 15, 20, 25), (30, 15, 15))
KINEMATIC_PSO_OPTIMUM = ((56.4, 60, 60, 60), (60, 39.2, 60))  # docs/results.md, paper, PSO seed 0


def docs_results():
    spec = importlib.util.spec_from_file_location("docs_results", ROOT / "studies" / "results.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# ---------------------------------------------------------------------- configurations

def test_configurations_by_name_and_by_scenario_file(tmp_path):
    assert optima.configuration("paper").env_kwargs() == {}
    assert optima.configuration("standard").env_kwargs() == {"servo": "standard"}
    p = tmp_path / "recalibrated.toml"
    p.write_text('name = "recalibrated"\nduration = 1.0\nservo = "high_torque"\n[parameters.pike]\nhead_mass = 1.2\n')
    c = optima.configuration(str(p))
    assert c.name == "recalibrated" and c.env_kwargs() == {"scenario": str(p)}
    sc = c.steady_scenario()
    assert "servo" in sc.system.names and sc.parameters["pike"]["head_mass"] == 1.2
    with pytest.raises(InputError, match=r"configuration 'fast'.*paper, ideal, standard, high_torque, bounded"):
        optima.configuration("fast")
    bad = tmp_path / "gusty.toml"
    bad.write_text('name = "gusty"\nduration = 5.0\n[[disturbance]]\ntype = "actuator_fault"\njoint = 4\n'
                   'efficiency = 0.5\nstart = 1.0\n')
    with pytest.raises(InputError, match=r"gusty\.toml: expected a scenario without disturbances"):
        optima.configuration(str(bad))
    typo = tmp_path / "typo.toml"
    typo.write_text('name = "typo"\nduration = 1.0\nservo = "strong"\n')
    with pytest.raises(ScenarioError, match="strong"):
        optima.configuration(str(typo))


def test_configurations_are_the_named_model_configurations():
    """paper is cosim/configurations' `paper` (kinematic joints); the servo presets put the
    paper's pike (its defaults, quasi-steady fin) behind the servos, not the bounded pike
    that a scenario without a configuration key gets; bounded is cosim's `bounded`."""
    assert optima.configuration("paper").steady_scenario() is None
    assert not optima.configuration("paper").has_servo
    for preset in ("ideal", "standard", "high_torque"):
        sc = optima.configuration(preset).steady_scenario()
        assert sc.configuration == PAPER_NAME and sc.servo == preset and "servo" in sc.system.names
        for name in BOUNDED_COEFFICIENTS:
            assert name not in sc.parameters["pike"], (preset, name)
        assert not sc.parameters["pike"].get("fin_unsteady", False)
    b = optima.configuration("bounded")
    assert b.env_id == ENV_ID_DEFAULT and b.env_kwargs() == {"configuration": "bounded"}
    assert gym.spec(ENV_ID_DEFAULT).kwargs == gym.spec(ENV_ID_BOUNDED).kwargs  # v1 stays its alias
    sc = b.steady_scenario()
    assert sc.configuration == "bounded" and sc.servo == model_configuration("bounded").servo == "standard"
    for name, value in {**BOUNDED_COEFFICIENTS, **UNSTEADY_FIN}.items():
        assert sc.parameters["pike"][name] == value, name


# ---------------------------------------------------------------------- steady figures

def test_ideal_servos_reproduce_the_kinematic_figures():
    kin = optima.steady_figures(optima.configuration("paper"), *PAPER)
    ideal = optima.steady_figures(optima.configuration("ideal"), *PAPER)
    assert kin["mean_u"] == pytest.approx(0.300, abs=0.005)          # the paper's initial speed
    for key in ("mean_u", "net_speed", "v_range", "head_yaw_amplitude_deg", "strouhal_number"):
        assert ideal[key] == pytest.approx(kin[key], rel=0.01), key
    assert ideal["mean_positive_power"] == pytest.approx(kin["mean_positive_power"], rel=0.02)
    assert ideal["saturation_fraction"] == [0.0] * 4
    assert kin["saturation_fraction"] is None and kin["mean_electrical_power"] is None
    assert ideal["joint_amplitude_deg"] == pytest.approx(kin["joint_amplitude_deg"], abs=0.1)


def test_standard_servos_cannot_swim_the_kinematic_optimum():
    """At the kinematic PSO optimum (every joint near 60 deg) the standard servo (the MX-64)
    spends much of the period at its torque limit and swims slower; its electrical power
    covers the mechanical power plus the motor's losses, and the gait asks more heat of the
    middle joints' windings than they can shed."""
    kin = optima.steady_figures(optima.configuration("paper"), *KINEMATIC_PSO_OPTIMUM)
    std = optima.steady_figures(optima.configuration("standard"), *KINEMATIC_PSO_OPTIMUM)
    assert all(s > 0.2 for s in std["saturation_fraction"]) and max(std["saturation_fraction"]) > 0.5
    assert std["mean_u"] < 0.85 * kin["mean_u"] and std["net_speed"] < 0.85 * kin["net_speed"]
    assert std["mean_electrical_power"] > std["mean_positive_power"] > std["mean_dissipated_power"] > 0
    assert std["cost_of_transport_electrical"] > std["cost_of_transport_mechanical"] > 0
    assert max(std["thermal_equilibrium"]) > 1.0      # more heat than the winding can shed


def test_the_long_swim_of_the_paper_gait_stays_below_the_standard_servos_thermal_limit():
    """Over 20 minutes (three thermal time constants) the windings of the standard servo
    (the MX-64, 1.2 N m continuous) settle below the load where the protection derates
    (0.9), as the steady swim's equilibrium estimate says, and the fish keeps its speed."""
    c = optima.configuration("standard")
    short = optima.steady_figures(c, *PAPER)
    long = optima.long_swim(c, *PAPER)
    assert max(long["thermal_load"]) < 0.9 and max(short["thermal_equilibrium"]) < 0.9
    assert long["thermal_load"] == pytest.approx(short["thermal_equilibrium"], abs=0.05)
    assert long["net_speed"] >= 0.9 * short["net_speed"]
    assert optima.long_swim(optima.configuration("paper"), *PAPER) is None


def test_steady_figures_are_the_summaries_metrics():
    """One definition each: the figures of a row are the env's steady-swim metrics
    (optimisation.steady_swim, PikeSystem.window_metrics) of the same window, and the
    cost of transport is task/metrics' E / (m g d)."""
    from robofish_cosim.experiments.optimisation.steady import steady_swim
    from robofish_cosim.task.metrics import cost_of_transport
    from robofish_cosim.task.paper import G
    for name in ("paper", "standard"):
        c = optima.configuration(name)
        row = optima.steady_figures(c, *KINEMATIC_PSO_OPTIMUM)
        ref, _ = steady_swim(*KINEMATIC_PSO_OPTIMUM, c.env_kwargs())
        for key in ("reward", "mean_u", "v_range", "net_speed", "head_yaw_amplitude_deg", "strouhal_number",
                    "tail_excursion_body_lengths", "mean_positive_power", "mean_electrical_power"):
            assert row[key] == ref.get(key), (name, key)
    # with servos (the last row), both costs of transport divide by the same m g d
    mg = row["mean_positive_power"] / (row["cost_of_transport_mechanical"] * row["net_speed"])
    assert row["cost_of_transport_electrical"] == pytest.approx(
        cost_of_transport(row["mean_electrical_power"], mg / G, row["net_speed"]), rel=1e-9)
    # the heading swings and the head's sway make net speed smaller than the mean surge
    assert 0 < row["net_speed"] < row["mean_u"] and row["head_yaw_amplitude_deg"] > 1.0


def test_active_constraints_name_every_bound_and_the_amplitude_order():
    assert constraints.active_constraints([20, 30, 40, 50], [10, 20, 30]) == []
    assert constraints.active_constraints([31.4, 40.2, 40.2, 60], [2.09, 25, 60]) == ["A4 = 60", "lag 3 = 60", "A2 = A3"]
    assert constraints.active_constraints([0, 0.3, 59.8, 60], [0.2, 30, 59.6]) == [
        "A1 = 0", "A2 = 0", "A3 = 60", "A4 = 60", "lag 1 = 0", "lag 3 = 60"]  # equal on a bound: named once


def test_bound_count_and_last_third_gain():
    assert constraints.on_bound([35, 45, 59.6, 60]) == 2 and constraints.on_bound([10, 20, 30, 59.4]) == 0
    assert optima.last_third_gain([1, 2, 3, 3, 3, 3]) == 0.0
    assert optima.last_third_gain([1, 1, 1, 1, 2, 5]) == 4.0
    assert math.isnan(optima.last_third_gain([1.0]))


# ---------------------------------------------------------------------- studies/results.py

def _table_blocks(text: str) -> list[list[str]]:
    blocks, cur = [], []
    for line in text.splitlines():
        if line.startswith("|"):
            cur.append(line)
        elif cur:
            blocks.append(cur)
            cur = []
    return blocks + ([cur] if cur else [])


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def test_results_script_runs_end_to_end_for_one_servo_preset(tmp_path):
    md, csv_path, png = tmp_path / "results.md", tmp_path / "data" / "seeds.csv", tmp_path / "conv.png"
    md.write_text("old tables\n" + docs_results().NOTES_MARKER + "\nhand-written reading, kept\n")
    assert docs_results().main(["--config", "standard", "--seeds", "1", "--episodes", "2", "--episode-steps", "3",
                                "--method", "dqn", "--method", "pso",
                                "--out", str(md), "--csv", str(csv_path), "--figure", str(png)]) == 0
    text = md.read_text()
    assert "--method dqn --method pso" in text and "methods dqn, pso;" in text
    assert "old tables" not in text and text.rstrip().endswith("hand-written reading, kept")
    assert "## Configuration `standard`" in text and "four 'standard' servos" in text
    assert "--config standard --seeds 1 --episodes 2 --episode-steps 3" in text
    assert "DQN 2 episodes x 3 actions (6 env steps" in text
    blocks = _table_blocks(text)
    assert len(blocks) == 4  # mean ± sd, per seed; the same for the long swim
    for block in blocks:
        n = len(_cells(block[0]))
        assert all(len(_cells(row)) == n for row in block), block
        assert set(_cells(block[1])) == {"---"}
    summary, seeds = blocks[0], blocks[1]
    assert [_cells(r)[0] for r in summary[2:]] == ["DQN", "PSO"]
    assert [_cells(r)[:2] for r in seeds[2:]] == [["initial", "-"], ["DQN", "0"], ["PSO", "0"]]
    with open(csv_path, newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(r["configuration"], r["method"]) for r in rows] == [("standard", "initial"), ("standard", "dqn"),
                                                                 ("standard", "pso")]
    for r in rows:
        assert float(r["mean_u"]) > 0.05 and float(r["net_speed"]) > 0.05
        assert float(r["mean_electrical_power"]) > float(r["mean_positive_power"]) > 0
        assert all(0.0 <= float(r[f"saturation_fraction[{i}]"]) <= 1.0 for i in range(1, 5))
        # derating only lowers the torque limit: a gait that holds keeps its speed, one that
        # overdrives its servos loses it (or, rarely, gains a little as an overshoot is clipped)
        assert 0.0 < float(r["long_net_speed"]) < 1.2 * float(r["net_speed"])
        assert float(r["head_yaw_amplitude_deg"]) > 0 and float(r["strouhal_number"]) > 0
    assert [r["evaluations"] for r in rows] == ["0", "6", "6"]
    assert [len(r["curve"].split()) for r in rows] == [0, 2, 2]
    # the per-seed table shows the CSV's figures
    head = _cells(seeds[0])
    pso = dict(zip(head, _cells(seeds[4])))
    assert pso["mean u (m/s)"] == f"{float(rows[2]['mean_u']):.3f}"
    assert pso["electrical P (W)"] == f"{float(rows[2]['mean_electrical_power']):.2f}"
    assert pso["head yaw (deg)"] == f"{float(rows[2]['head_yaw_amplitude_deg']):.1f}"
    assert pso["Strouhal number"] == f"{float(rows[2]['strouhal_number']):.2f}"
    assert png.stat().st_size > 1000
    assert "Run: `nice -n 10 .venv/bin/python -m studies.results --config standard --seeds 1" in text

    # a second run of another configuration keeps the standard rows and section as they were
    before = {tuple(r.values()) for r in rows}
    # (all four methods by default)
    assert docs_results().main(["--config", "paper", "--seeds", "1", "--episodes", "1", "--episode-steps", "3",
                                "--out", str(md), "--csv", str(csv_path), "--figure", str(png)]) == 0
    with open(csv_path, newline="") as f:
        rows2 = list(csv.DictReader(f))
    assert [(r["configuration"], r["method"]) for r in rows2] == [
        ("paper", "initial"), ("paper", "dqn"), ("paper", "pso"), ("paper", "cmaes"), ("paper", "tpe"),
        ("standard", "initial"), ("standard", "dqn"), ("standard", "pso")]
    assert [r["evaluations"] for r in rows2[1:5]] == ["3"] * 4
    assert {tuple(r.values()) for r in rows2 if r["configuration"] == "standard"} == before
    text2 = md.read_text()
    standard_section = text2.split("## Configuration `standard`", 1)[1]
    assert "--config standard --seeds 1 --episodes 2 --episode-steps 3" in standard_section
    assert "--config paper" not in standard_section
    assert "--config paper --seeds 1 --episodes 1" in text2.split("## Configuration `standard`", 1)[0]
    assert text2.rstrip().endswith("hand-written reading, kept")
    assert len(_table_blocks(text2)) == 2 + 4  # paper: no long swim

    # --render runs nothing and writes the same page from the CSV
    assert docs_results().main(["--render", "--out", str(md), "--csv", str(csv_path), "--figure", str(png)]) == 0
    assert md.read_text() == text2
    with open(csv_path, newline="") as f:
        assert list(csv.DictReader(f)) == rows2

    # --fresh keeps nothing
    assert docs_results().main(["--config", "paper", "--seeds", "1", "--episodes", "1", "--episode-steps", "3",
                                "--fresh", "--out", str(md), "--csv", str(csv_path), "--figure", str(png)]) == 0
    with open(csv_path, newline="") as f:
        assert {r["configuration"] for r in csv.DictReader(f)} == {"paper"}
    assert "## Configuration `standard`" not in md.read_text()


def test_results_script_keeps_the_notes_of_a_page_written_before_the_studies_moved(tmp_path):
    """A results.md whose marker still names docs/results.py keeps its hand-written notes,
    under today's marker."""
    old_marker = docs_results().OLD_NOTES_MARKERS[0]
    md = tmp_path / "results.md"
    md.write_text("old tables\n" + old_marker + "\n## Reading (by hand)\n\nkept\n")
    assert docs_results().kept_notes(md) == "\n## Reading (by hand)\n\nkept\n"
    head, notes = docs_results().split_notes("tables\n" + docs_results().NOTES_MARKER + "\nmine\n")
    assert head == "tables\n" and notes == "\nmine\n"
    assert docs_results().split_notes("no marker\n") == ("no marker\n", "")


def test_results_script_reads_the_run_lines_of_an_older_page():
    """A page written before sections had run lines: every section gets the page's command
    and machine; the first runs' `kinematic` is the `paper` configuration."""
    old = ("# Optimised gaits\n\nGenerated by `docs/results.py`; command:\n\n    python docs/results.py --config kinematic "
           "--config standard\n\nMachine: x86_64, 2 CPUs\n\n## Configuration `kinematic`\n\ntable\n\n"
           "## Configuration `standard`\n\ntable\n" + docs_results().NOTES_MARKER + "\n## Configuration `x`\n")
    lines = docs_results().kept_run_lines(old)
    assert set(lines) == {"paper", "standard"}
    assert lines["standard"] == "`python docs/results.py --config kinematic --config standard`; x86_64, 2 CPUs"
    assert lines["paper"].startswith(lines["standard"]) and "called `kinematic`" in lines["paper"]


def test_results_script_refuses_a_csv_it_did_not_write(tmp_path, capsys):
    bad = tmp_path / "seeds.csv"
    bad.write_text("configuration,method,seed,speed\npaper,pso,0,1.0\n")
    assert docs_results().main(["--config", "paper", "--csv", str(bad), "--out", str(tmp_path / "r.md")]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "speed" in err and not (tmp_path / "r.md").exists()


def test_a_bounded_row_at_a_tiny_budget():
    """The bounded configuration's row: PSO in RoboFish/PikeNCPG-v1 (the bounded pike behind
    the standard servo), re-measured in the same system; its figures are those of that
    system, not of the paper's pike behind the same servo."""
    r = optima.optimum_of("bounded", "pso", seed=0, budget=optima.Budget(1, 4))
    assert r["configuration"] == "bounded" and r["evaluations"] == 4 and len(r["curve"]) == 1
    same = optima.steady_figures(optima.configuration("bounded"), r["amplitudes_deg"], r["phase_lags_deg"])
    paper_pike = optima.steady_figures(optima.configuration("standard"), r["amplitudes_deg"], r["phase_lags_deg"])
    assert r["net_speed"] == same["net_speed"] and r["strouhal_number"] == same["strouhal_number"]
    assert abs(r["net_speed"] - paper_pike["net_speed"]) > 0.005
    assert r["mean_electrical_power"] > r["mean_positive_power"] > 0
    assert all(0.0 <= s <= 1.0 for s in r["saturation_fraction"]) and max(r["thermal_equilibrium"]) > 0
    assert r["head_yaw_amplitude_deg"] > 0 and r["strouhal_number"] > 0
    assert r["long"]["net_speed"] > 0 and max(r["long"]["thermal_load"]) > max(r["thermal_load"])
    line = optima_report.findings(optima.configuration("bounded"), [r])[0]
    assert f"net speed {r['net_speed']:.3f} m/s" in line and f"+-{r['head_yaw_amplitude_deg']:.1f} deg" in line
    active = constraints.active_constraints(r["amplitudes_deg"], r["phase_lags_deg"])
    assert ("interior (no parameter within" in line) == (not active)
    assert all(c in line for c in active)


def test_results_script_refuses_an_unknown_configuration(tmp_path, capsys):
    assert docs_results().main(["--config", "turbo", "--out", str(tmp_path / "r.md")]) == 2
    assert "configuration 'turbo'" in capsys.readouterr().err and not (tmp_path / "r.md").exists()


# ---------------------------------------------------------------------- robofish compare

def test_compare_on_the_servo_fault_shows_the_weak_tail_servo(tmp_path, capsys):
    """The shipped servo-fault scenario: the tail servo loses 90 % of its torque at 40 s.
    Under the same fixed parameters joint 4 goes from never to mostly at its torque limit,
    and the fish slows."""
    out = tmp_path / "cmp"
    assert cli(["compare", str(SCENARIO_DIR / "compare_servo_fault.toml"), "--agent", str(AGENT),
                "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| servo P (W) | at torque limit, joints 1-4 (% of time) |" in printed
    result = json.loads((out / "comparison.json").read_text())
    before, fault, final = result["phases"]
    assert fault["label"].startswith("tail servo at 10 % torque") and fault["start"] == 40.0
    assert set(fault["rows"]) == set(CONTROLLER_NAMES)
    b, f = before["rows"]["fixed-initial"], fault["rows"]["fixed-initial"]
    assert b["saturation"][3] < 0.05 and f["saturation"][3] > 0.5
    assert f["mean_u"] < 0.9 * b["mean_u"]
    for ph in (before, fault, final):
        for m in ph["rows"].values():
            assert m["mean_electrical_power"] > m["mean_power"] > 0
            assert all(0.0 <= s <= 1.0 for s in m["saturation"])
    for name in CONTROLLER_NAMES:  # every controller's tail servo saturates more under the fault
        assert fault["rows"][name]["saturation"][3] > before["rows"][name]["saturation"][3] + 0.2
    line = next(ln for ln in printed.splitlines() if ln.startswith("| tail servo at 10 % torque") and "fixed-initial" in ln)
    assert f"| {100 * f['saturation'][3]:.0f} |" in line.replace(" / ", " | ")
    with open(out / "comparison.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["start"] == "40.0"]
    assert {r["controller"] for r in rows} == set(CONTROLLER_NAMES)
    for r in rows:
        m = fault["rows"][r["controller"]]
        assert float(r["saturation[4]"]) == pytest.approx(m["saturation"][3])
        assert float(r["mean_electrical_power"]) == pytest.approx(m["mean_electrical_power"])


def test_results_jobs_on_two_workers_equal_the_serial_run():
    """studies/results.py's optimisations on the execution layer (issue 15): two local worker
    processes give the rows of the serial run, in the same order (seeded; wall time aside)."""
    from robofish_cosim.experiments.execution.executor import Executor
    run = docs_results().run
    args = ([optima.configuration("paper")], 1, optima.Budget(2, 3))
    quiet = lambda line: None  # noqa: E731
    serial = run(*args, progress=quiet)
    local = run(*args, progress=quiet, executor=Executor.local(2))
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_time"} for r in rows]  # noqa: E731
    assert [(r["method"], r.get("seed")) for r in local] == [(r["method"], r.get("seed")) for r in serial]
    assert strip(local) == strip(serial)
