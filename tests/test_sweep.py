"""`robofish sweep`: sweep files, their points, the table, resuming, failing points, Ctrl-C,
and the local workers giving the serial run's table."""
from __future__ import annotations

import csv
import json
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cli_process import alive, children, interrupt_when_recorded, reaches_eof, start_verb, wait_recorded
from robofish_cosim.cli import main as cli
from robofish_cosim.cosim.fish import PikeSystem
from robofish_cosim.experiments.execution.executor import Executor
from robofish_cosim.experiments.single_run.run import run_scenario
from robofish_cosim.experiments.batch.sweep import metric_unit, metric_values, run_sweep
from robofish_cosim.experiments.batch.sweep_file import load_sweep
from robofish_cosim.paths import SCENARIO_DIR
from robofish_cosim.scenario import parse_scenario

CALM = (SCENARIO_DIR / "calm.toml").as_posix()


def write_sweep(tmp_path, body: str, name: str = "s.toml"):
    p = tmp_path / name
    p.write_text(f'scenario = "{CALM}"\n' + body)
    return p


def table(out) -> tuple[list[str], list[dict]]:
    with open(out / "table.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    with open(out / "table.csv", newline="") as f:
        cols = next(csv.reader(f))
    return cols, rows


def without_wall_time(rows):
    return [{k: v for k, v in r.items() if not k.startswith("wall_time")} for r in rows]


def seeded_sweep(tmp_path):
    """Six Latin-hypercube points over frequency and a turbulence seed (a seeded stochastic current)."""
    base = tmp_path / "turb.toml"
    base.write_text('name = "turb"\nduration = 2.0\n[[disturbance]]\ntype = "turbulence"\nsigma = 0.05\n'
                    'correlation_time = 0.5\nseed = 1\n')
    p = tmp_path / "seeded.toml"
    p.write_text('scenario = "turb.toml"\nmethod = "lhs"\nsamples = 6\nseed = 7\n'
                 '[[axis]]\nkey = "cpg.frequency"\nrange = [0.8, 1.6]\n'
                 '[[axis]]\nkey = "disturbance[0].seed"\nrange = [0, 1000]\ninteger = true\nname = "seed"\n')
    return p


# ---------------------------------------------------------------------- points

def test_grid_is_every_combination_with_units(tmp_path):
    p = write_sweep(tmp_path, '[[axis]]\nkey = "cpg.frequency"\nvalues = [0.8, 1.2]\n'
                              '[[axis]]\nkey = "parameters.pike.rho"\nrange = [990.0, 1030.0]\nsteps = 3\n')
    sw = load_sweep(p)
    assert [tuple(pt.values.values()) for pt in sw.points] == \
        [(f, r) for f in (0.8, 1.2) for r in (990.0, 1010.0, 1030.0)]
    assert [(a.name, a.unit) for a in sw.axes] == [("cpg.frequency", "Hz"), ("parameters.pike.rho", "kg/m3")]
    assert sw.points[4].doc["parameters"]["pike"]["rho"] == 1010.0 and sw.points[4].doc["cpg"]["frequency"] == 1.2
    assert len({pt.id for pt in sw.points}) == 6


def test_indexed_keys_reach_list_elements_and_fmu_parameter_names(tmp_path):
    p = write_sweep(tmp_path, '[[axis]]\nkey = "cpg.amplitudes_deg[3]"\nvalues = [30.0]\n'
                              '[[axis]]\nkey = "parameters.pike.link_mass[1]"\nvalues = [0.5]\n')
    doc = load_sweep(p).points[0].doc
    assert doc["cpg"]["amplitudes_deg"] == [10.0, 15.0, 20.0, 30.0]
    assert doc["parameters"]["pike"] == {"link_mass[1]": 0.5}


def test_list_zips_the_axes(tmp_path):
    p = write_sweep(tmp_path, 'method = "list"\n[[axis]]\nkey = "cpg.frequency"\nvalues = [0.8, 1.0, 1.2]\n'
                              '[[axis]]\nkey = "duration"\nvalues = [1.0, 2.0, 3.0]\n')
    assert [tuple(pt.values.values()) for pt in load_sweep(p).points] == [(0.8, 1.0), (1.0, 2.0), (1.2, 3.0)]


@pytest.mark.parametrize("method", ["random", "lhs"])
def test_drawn_points_stay_in_bounds_and_follow_their_seed(tmp_path, method):
    body = (f'method = "{method}"\nsamples = 10\nseed = {{seed}}\n[[axis]]\nkey = "cpg.frequency"\nrange = [0.5, 1.5]\n'
            '[[axis]]\nkey = "servo"\nvalues = ["ideal", "standard", "high_torque"]\n')
    a = load_sweep(write_sweep(tmp_path, body.format(seed=3), "a.toml"))
    b = load_sweep(write_sweep(tmp_path, body.format(seed=3), "b.toml"))
    c = load_sweep(write_sweep(tmp_path, body.format(seed=4), "c.toml"))
    f = np.array([pt.values["cpg.frequency"] for pt in a.points])
    assert np.all((f >= 0.5) & (f <= 1.5))
    assert {pt.values["servo"] for pt in a.points} <= {"ideal", "standard", "high_torque"}
    assert [pt.values for pt in a.points] == [pt.values for pt in b.points]
    assert [pt.values for pt in a.points] != [pt.values for pt in c.points]
    if method == "lhs":  # a Latin hypercube: one sample in each of the 10 strata of each axis
        assert sorted(np.floor((f - 0.5) / 0.1).astype(int).clip(0, 9)) == list(range(10))


# ---------------------------------------------------------------------- bad sweep files

BAD = [
    ('[[axis]]\nkey = "cpg.frequency"\nvalues = []\n', "axis[0].values = []", "a non-empty list"),
    ('[[axis]]\nkey = "cpg.frequency"\nvalues = [1.0]\nstep = 3\n', "axis[0].step = 3", "unknown key 'step'"),
    ('colour = "red"\n[[axis]]\nkey = "cpg.frequency"\nvalues = [1.0]\n', "colour = 'red'", "unknown key 'colour'"),
    ('[[axis]]\nkey = "cpg.frequency"\nvalues = [1.0, "fast"]\n', "cpg.frequency = 'fast'", "a finite number"),
    ('[[axis]]\nkey = "cpg.frequencyy"\nvalues = [1.0]\n', "cpg.frequencyy = 1.0", "unknown key 'frequencyy'"),
    ('[[axis]]\nkey = "disturbance[0].speed"\nvalues = [0.1]\n', "axis[0].key = 'disturbance[0].speed'",
     "does not exist in the base scenario"),
    ('method = "lhs"\n[[axis]]\nkey = "cpg.frequency"\nrange = [0.5, 1.5]\n', "samples = '(missing)'",
     "the number of points"),
    ('[[axis]]\nkey = "cpg.frequency"\nrange = [1.5, 0.5]\nsteps = 3\n', "axis[0].range = [1.5, 0.5]", "lo < hi"),
    ('samples = "ten"\nmethod = "random"\n[[axis]]\nkey = "cpg.frequency"\nrange = [0.5, 1.5]\n',
     "samples = 'ten'", "a whole number"),
    ('[[axis]]\nkey = "cpg.frequency"\nvalues = [1.0, 50.0]\n', "point 1", "Hz"),
    ('axis = []\n', "axis = []", "at least one [[axis]]"),
    ('[[axis]]\nkey = "cpg.frequency"\nvalues = [1.0, 1.0]\n', "axis = 'cpg.frequency = 1.0'", "every point once"),
]


@pytest.mark.parametrize("body, where, expected", BAD, ids=[b[1] for b in BAD])
def test_a_bad_sweep_file_is_one_line_before_any_point_runs(tmp_path, capsys, body, where, expected):
    p = write_sweep(tmp_path, body)
    out = tmp_path / "out"
    assert cli(["sweep", str(p), "--out", str(out), "--workers", "1", "--quiet"]) == 2
    text, err = capsys.readouterr()
    assert "Traceback" not in text + err
    line = err.strip().splitlines()[-1]
    assert line.startswith(f"robofish sweep: {p}") and where in line and expected in line, line
    assert not out.exists()


def test_ray_at_an_address_where_nothing_listens_is_one_line(tmp_path, capsys):
    pytest.importorskip("ray")
    p = write_sweep(tmp_path, '[[axis]]\nkey = "cpg.frequency"\nvalues = [1.0]\n')
    assert cli(["sweep", str(p), "--out", str(tmp_path / "out"), "--quiet", "--ray", "127.0.0.1:1"]) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert "--ray 127.0.0.1:1: no Ray cluster answers there" in line, line
    assert not (tmp_path / "out").exists()


def test_workers_must_be_a_positive_number(capsys):
    with pytest.raises(SystemExit):
        cli(["sweep", "x.toml", "--workers", "0"])
    assert "--workers: '0': expected a whole number >= 1" in capsys.readouterr().err


def test_ray_asked_for_but_not_installed_is_one_line(tmp_path, capsys, monkeypatch):
    p = write_sweep(tmp_path, '[[axis]]\nkey = "cpg.frequency"\nvalues = [1.0]\n')
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` fails as if it were not installed
    assert cli(["sweep", str(p), "--out", str(tmp_path / "out"), "--ray"]) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line.startswith("robofish sweep: --ray: Ray is not installed") and "robofish-cosim[ray]" in line
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------------- running

def test_local_workers_give_the_serial_table(tmp_path):
    p = seeded_sweep(tmp_path)
    serial = run_sweep(p, tmp_path / "serial", Executor.serial(), plots=False)
    local = run_sweep(p, tmp_path / "local", Executor.local(2), plots=False)
    assert serial["status"] == local["status"] == "complete" and serial["complete"] == 6
    cols_s, rows_s = table(tmp_path / "serial")
    cols_l, rows_l = table(tmp_path / "local")
    assert cols_s == cols_l
    assert without_wall_time(rows_s) == without_wall_time(rows_l)
    # the seed axis matters: the points differ in their speed
    assert len({r["mean_forward_speed [m/s]"] for r in rows_s}) == 6


def test_points_bundled_into_jobs_give_the_serial_table(tmp_path):
    p = seeded_sweep(tmp_path)
    run_sweep(p, tmp_path / "serial", Executor.serial(), plots=False)
    state = run_sweep(p, tmp_path / "bundled", Executor.local(2), plots=False, points_per_job=4)
    assert state["complete"] == 6 and state["points_per_job"] == 4
    assert without_wall_time(table(tmp_path / "serial")[1]) == without_wall_time(table(tmp_path / "bundled")[1])


def test_a_failing_point_in_a_bundle_fails_alone(tmp_path):
    out = tmp_path / "out"
    run_sweep(write_sweep(tmp_path, FAILING), out, Executor.serial(), plots=False, points_per_job=3)
    assert [r["status"] for r in table(out)[1]] == ["complete", "failed", "complete"]


def test_the_table_holds_every_axis_and_metric_with_its_unit(tmp_path):
    p = write_sweep(tmp_path, '[set]\nduration = 3.0\n[[axis]]\nkey = "cpg.frequency"\nvalues = [0.8, 1.6]\nname = "f"\n')
    state = run_sweep(p, tmp_path / "out", Executor.serial())
    cols, rows = table(tmp_path / "out")
    for c in ("f [Hz]", "mean_forward_speed [m/s]", "cost_of_transport [1]", "mean_power [W]", "distance [m]",
              "status", "error"):
        assert c in cols
    assert [r["f [Hz]"] for r in rows] == ["0.8", "1.6"]
    # each row is the point's run: the same numbers as running its scenario alone
    alone = run_scenario(parse_scenario({"name": "calm", "duration": 3.0, "cpg": {"frequency": 1.6}}),
                         tmp_path / "alone", trace=False, plots=False)
    assert float(rows[1]["mean_forward_speed [m/s]"]) == alone.summary["phases"][0]["mean_forward_speed"]
    assert float(rows[1]["mean_forward_speed [m/s]"]) > float(rows[0]["mean_forward_speed [m/s]"])  # faster beat
    assert (tmp_path / "out" / "mean_forward_speed_vs_f.png").stat().st_size > 1000
    assert json.loads((tmp_path / "out" / "sweep.json").read_text())["status"] == state["status"] == "complete"


def test_trace_true_keeps_each_points_run_folder(tmp_path):
    p = write_sweep(tmp_path, 'trace = true\n[set]\nduration = 1.0\n[[axis]]\nkey = "cpg.frequency"\nvalues = [0.8, 1.2]\n')
    out = tmp_path / "out"
    run_sweep(p, out, Executor.local(2), plots=False)
    for rec in records(out):
        run = out / "points" / rec["id"]
        assert json.loads((run / "summary.json").read_text())["phases"] == rec["summary"]["phases"]
        assert (run / "trace.mcap").stat().st_size > 0


def test_metric_columns_come_from_the_summary_whatever_its_keys():
    summary = {"simulated_time": 3.0, "phases": [{"mean_forward_speed": 0.3, "net_speed": 0.25, "label": "calm",
                                                  "energy_cost_of_transport": 2.0, "mean_ground_velocity": [0.3, 0.0],
                                                  "cost_of_transport_basis": "electrical"}]}
    m = metric_values(summary, prefixed=False)
    assert m == {"simulated_time": 3.0, "mean_forward_speed": 0.3, "net_speed": 0.25,
                 "energy_cost_of_transport": 2.0, "mean_ground_velocity[0]": 0.3, "mean_ground_velocity[1]": 0.0,
                 "cost_of_transport_basis": "electrical"}   # the label is kept: what the CoT column means
    assert metric_unit("net_speed") == "m/s" and metric_unit("p1.mean_power") == "W"
    assert metric_unit("energy_cost_of_transport") == "1" and metric_unit("mean_ground_velocity[1]") == "m/s"
    assert set(metric_values({"phases": [{"u": 1.0}, {"u": 2.0}]}, prefixed=True)) == {"p0.u", "p1.u"}
    # every metric key of a real summary (docs/scenarios.md's table) has a unit
    for key in ("lateral_velocity_range_imu", "head_yaw_amplitude_deg", "tail_excursion", "tail_excursion_body_lengths",
                "strouhal_number", "cost_of_transport_mechanical", "cost_of_transport_electrical",
                "max_thermal_load[2]", "mean_dissipated_power", "mean_joint_electrical_power[1]"):
        assert metric_unit(key), key


def records(out) -> list[dict]:
    return [json.loads(line) for line in (out / "points.jsonl").read_text().splitlines()]


def test_a_rerun_skips_the_points_done_and_runs_the_rest(tmp_path):
    p = write_sweep(tmp_path, '[set]\nduration = 1.0\n[[axis]]\nkey = "cpg.frequency"\nvalues = [0.8, 1.0, 1.2]\n')
    out = tmp_path / "out"
    run_sweep(p, out, Executor.serial(), plots=False)
    lines = (out / "points.jsonl").read_text().splitlines()
    assert len(lines) == 3
    # the record of the second point lost, the third one's torn (the process killed mid-write)
    (out / "points.jsonl").write_text(lines[0] + "\n" + lines[2][:40])
    again = run_sweep(p, out, Executor.serial(), plots=False)
    assert again["skipped"] == 1 and again["complete"] == 3
    assert (out / "points.jsonl").read_text().splitlines()[0] == lines[0]  # the first point not run again
    assert sorted(r["index"] for r in records(out)) == [0, 1, 2]  # the torn line is cut off
    _, rows = table(out)
    assert [r["point"] for r in rows] == ["0", "1", "2"]
    assert float(rows[1]["mean_forward_speed [m/s]"]) == json.loads(lines[1])["summary"]["phases"][0]["mean_forward_speed"]
    # a point added to the axis: only it runs
    p.write_text(p.read_text().replace("[0.8, 1.0, 1.2]", "[0.8, 1.0, 1.2, 1.4]"))
    more = run_sweep(p, out, Executor.serial(), plots=False)
    assert more["skipped"] == 3 and more["complete"] == 4
    assert len(records(out)) == 4 and len(table(out)[1]) == 4


FAILING = """
[set]
duration = 1.0
[set.servo]
preset = "standard"
continuous_torque = 1.0
[[axis]]
key = "servo.stall_torque"
values = [1.5, 10000.0, 4.0]
"""


def test_a_failing_point_is_recorded_and_the_sweep_goes_on(tmp_path, capsys):
    """A servo of 10 kN m stall torque (the FMU's declared maximum) is a position loop far too
    stiff for the pike's 1 ms RK4 steps: the pike refuses the step as diverged; 1.5 and 4 N m
    swim, and differently (each point has its own copy of the [set.servo] table)."""
    p = write_sweep(tmp_path, FAILING)
    out = tmp_path / "out"
    assert cli(["sweep", str(p), "--out", str(out), "--workers", "1", "--quiet"]) == 1
    assert "point 1 failed" in capsys.readouterr().out
    _, rows = table(out)
    assert [r["status"] for r in rows] == ["complete", "failed", "complete"]
    assert "diverged" in rows[1]["error"] and rows[1]["mean_forward_speed [m/s]"] == ""
    assert float(rows[2]["mean_forward_speed [m/s]"]) > float(rows[0]["mean_forward_speed [m/s]"]) > 0
    state = json.loads((out / "sweep.json").read_text())
    assert state["failed"] == 1 and state["failures"][0]["point"] == 1 and "diverged" in state["failures"][0]["error"]
    rec = next(r for r in records(out) if r["id"] == state["failures"][0]["id"])
    assert rec["status"] == "failed" and "diverged" in rec["error"] and "Traceback" in rec["traceback"]


def test_a_reused_system_runs_each_point_as_a_fresh_one(tmp_path):
    """A worker keeps one PikeSystem per configuration: after a point with another density,
    frequency, current or schedule, the next point swims exactly as in a system of its own."""
    docs = [{"name": "a", "duration": 2.0, "parameters": {"pike": {"rho": 1200.0, "head_mass": 2.0}},
             "cpg": {"frequency": 1.5}},
            {"name": "b", "duration": 2.0, "disturbance": [{"type": "current", "velocity": [-0.1, 0.0], "start": 1.0}]},
            {"name": "c", "duration": 2.0, "cpg": {"schedule": [{"time": 1.0, "frequency": 0.8}]}},
            {"name": "d", "duration": 2.0}]
    scs = [parse_scenario(d) for d in docs]
    fresh = [run_scenario(sc, tmp_path / f"f{i}", trace=False, plots=False).summary for i, sc in enumerate(scs)]
    with PikeSystem(**scs[0].system_arguments()) as system:
        reused = [run_scenario(sc, tmp_path / f"r{i}", trace=False, plots=False, system=system).summary
                  for i, sc in enumerate(scs)]
    for f, r in zip(fresh, reused):
        assert f["phases"] == r["phases"] and f["fish_mass"] == r["fish_mass"] and f["warnings"] == r["warnings"]
    assert fresh[0]["fish_mass"] != fresh[3]["fish_mass"]


def test_ctrl_c_keeps_the_finished_points_and_a_rerun_resumes(tmp_path):
    p = write_sweep(tmp_path, '[set]\nduration = 10.0\n[[axis]]\nkey = "cpg.frequency"\nrange = [0.8, 1.2]\nsteps = 200\n')
    out = tmp_path / "out"
    returncode, stdout = interrupt_when_recorded(["sweep", str(p), "--out", str(out), "--workers", "2", "--quiet",
                                                  "--no-plots"], out / "points.jsonl", 2, 120)
    assert returncode == 130, stdout
    assert "interrupted" in stdout
    state = json.loads((out / "sweep.json").read_text())
    assert state["status"] == "interrupted" and state["failed"] == 0 and 0 < state["complete"] < 200
    _, rows = table(out)
    assert len(rows) == state["complete"] and all(r["status"] == "complete" for r in rows)
    assert [r["status"] for r in records(out)] == ["complete"] * state["complete"]  # whole records only
    assert not list(out.glob(".*.tmp"))
    again = run_sweep(p, out, Executor.local(2), plots=False)
    assert again["status"] == "complete" and again["skipped"] == state["complete"] and again["complete"] == 200


def test_cost_of_transport_of_two_bases_is_not_one_curve(tmp_path):
    """An axis over the configuration mixes the kinematic paper pike (CoT from positive
    mechanical work) with the servo-driven bounded one (electrical): the table says which
    each point's CoT is, and the CoT is not drawn against the other axes as one quantity
    (the speed is)."""
    p = write_sweep(tmp_path, '[set]\nduration = 2.0\n[[axis]]\nkey = "configuration"\nvalues = ["paper", "bounded"]\n'
                              '[[axis]]\nkey = "cpg.frequency"\nvalues = [1.0, 1.2]\n'
                              '[[axis]]\nkey = "parameters.pike.rho"\nvalues = [1000.0]\n')
    out = tmp_path / "out"
    run_sweep(p, out, Executor.serial())
    cols, rows = table(out)
    assert [r["cost_of_transport_basis"] for r in rows] == ["positive_mechanical"] * 2 + ["electrical"] * 2
    assert (out / "mean_forward_speed_vs_cpg_frequency.png").exists()
    assert not list(out.glob("cost_of_transport*.png"))


def test_the_workers_die_with_a_killed_sweep(tmp_path):
    """SIGKILL of the main process (no chance to end its workers): the workers end within a
    few seconds, so that a caller reading the sweep's output meets its end."""
    p = write_sweep(tmp_path, '[set]\nduration = 10.0\n[[axis]]\nkey = "cpg.frequency"\nrange = [0.8, 1.2]\nsteps = 200\n')
    out = tmp_path / "out"
    proc = start_verb(["sweep", str(p), "--out", str(out), "--workers", "2", "--quiet", "--no-plots"])
    workers: list[int] = []
    try:
        wait_recorded(proc, out / "points.jsonl", 1, 120)
        workers = [w for w in children(proc.pid) if b"spawn_main" in Path(f"/proc/{w}/cmdline").read_bytes()]
        assert len(workers) == 2, workers
        proc.kill()
        proc.wait(10)
        deadline = time.monotonic() + 5
        while any(alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not [w for w in workers if alive(w)], "workers outlived their killed parent"
        assert reaches_eof(proc.stdout, 5) and reaches_eof(proc.stderr, 5)  # no writer of the pipes is left
    finally:
        for w in workers:
            if alive(w):
                os.kill(w, signal.SIGKILL)
        if proc.poll() is None:
            proc.kill()


def test_a_point_beyond_the_memory_budget_is_refused_before_any_point_runs(tmp_path, capsys):
    p = write_sweep(tmp_path, '[[axis]]\nkey = "duration"\nvalues = [1.0, 40000.0]\n')
    out = tmp_path / "out"
    assert cli(["sweep", str(p), "--out", str(out), "--workers", "1", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err == (f"robofish sweep: {p}: point 1 (duration = 40000.0): duration = 40000: expected at most 4 GiB of "
                   "recorded signals a run (docs/scenarios.md): 4,000,000 steps of 158 signals are 4.7 GiB; at most "
                   "33979.2 s at comm_step = 0.01 s\n")
    assert not out.exists()
