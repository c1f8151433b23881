"""`robofish tune`: the DQN hyperparameter search (experiments/batch/tune.py, tune_file.py) with tiny
budgets (2 episodes of 4 steps per training): bad tune files are one line before any trial
runs, a seeded search is reproducible and the same on local workers (and Ray) as serially,
a rerun resumes (extending a finished search, continuing an interrupted one as if it had not
stopped), a failing trial is recorded and the search goes on."""
from __future__ import annotations

import csv
import json
import shutil
import sys
from pathlib import Path

import pytest

from cli_process import interrupt_when_recorded, start_verb, wait_recorded
from robofish_cosim.cli import main as cli
from robofish_cosim.experiments.execution.executor import Executor
from robofish_cosim.paths import ROOT
from robofish_cosim.scenario import ScenarioError

optuna = pytest.importorskip("optuna", reason="Optuna is not installed (pip install 'robofish-cosim[tune]')")

from robofish_cosim.experiments.batch.tune import run_tune  # noqa: E402
from robofish_cosim.experiments.batch.tune_file import load_tune, parse_tune  # noqa: E402

TINY = """name = "tiny"
trials = {trials}
batch = 2
seed = 3
startup_trials = 2
seeds = [0]
[fixed]
episodes = 2
max_episode_steps = 4
learning_starts = 2
batch_size = 4
[[param]]
name = "learning_rate"
range = [1e-4, 1e-1]
log = true
[[param]]
name = "gamma"
range = [0.5, 0.99]
[[param]]
name = "hidden_sizes"
values = [[16, 16], [32]]
"""


def tiny(tmp_path: Path, trials: int = 4, name: str = "tiny.toml") -> Path:
    p = tmp_path / name
    p.write_text(TINY.format(trials=trials))
    return p


def table(out: Path) -> tuple[list[str], list[dict]]:
    with open(out / "trials.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return (list(rows[0]) if rows else []), rows


def without_wall_time(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if not k.startswith("wall_time")} for r in rows]


# ---------------------------------------------------------------------- bad tune files

BAD = [
    ('colour = "red"\n', "colour = 'red'", "unknown key 'colour'"),
    ('[[param]]\nname = "learning_rat"\nrange = [1e-4, 1e-2]\n', "param[0].name = 'learning_rat'",
     "a DQNConfig field open to tuning"),
    ('[[param]]\nname = "seed"\nvalues = [0, 1]\n', "param[0].name = 'seed'", "a DQNConfig field open to tuning"),
    ('[[param]]\nname = "gamma"\nvalues = []\n', "param[0].values = []", "a non-empty list"),
    ('[[param]]\nname = "gamma"\nrange = [0.5, 1.5]\n', "param[0].range[1] = 1.5", "in [0, 1]"),
    ('[[param]]\nname = "gamma"\nrange = [0.9, 0.5]\n', "param[0].range = [0.9, 0.5]", "lo < hi"),
    ('[[param]]\nname = "learning_rate"\nrange = [0.0, 1e-2]\nlog = true\n', "param[0].range[0] = 0.0", "in (0, 1]"),
    ('[[param]]\nname = "gamma"\nrange = [0.0, 0.9]\nlog = true\n', "param[0].range = [0.0, 0.9]", "lo > 0 with log"),
    ('[[param]]\nname = "batch_size"\nrange = [16.5, 64]\n', "param[0].range[0] = 16.5", "a whole number"),
    ('[[param]]\nname = "double_dqn"\nrange = [0, 1]\n', "param[0].range = [0, 1]", "values = [...]"),
    ('[[param]]\nname = "gamma"\nrange = [0.5, 0.9]\nvalues = [0.7]\n', "param[0] = ", "either range"),
    ('[[param]]\nname = "hidden_sizes"\nvalues = [[64, 0]]\n', "param[0].values[0][1] = 0", "a whole number"),
    ('trials = 0\n[[param]]\nname = "gamma"\nrange = [0.5, 0.9]\n', "trials = 0", "a whole number"),
    ('seeds = []\n[[param]]\nname = "gamma"\nrange = [0.5, 0.9]\n', "seeds = []", "a non-empty list"),
    ('objective = "speed"\n[[param]]\nname = "gamma"\nrange = [0.5, 0.9]\n', "objective = 'speed'", "'reward'"),
    ('[fixed]\nepisodes = "many"\n[[param]]\nname = "gamma"\nrange = [0.5, 0.9]\n', "fixed.episodes = 'many'",
     "a whole number"),
    ('[fixed]\ngamma = 0.9\n[[param]]\nname = "gamma"\nrange = [0.5, 0.9]\n', "param[0].name = 'gamma'",
     "not also in [fixed]"),
    ('scenario = "nowhere.toml"\n[[param]]\nname = "gamma"\nrange = [0.5, 0.9]\n', "scenario = 'nowhere.toml'",
     "does not exist"),
    ('name = "x"\n', "param = '(missing)'", "one or more [[param]]"),
]


@pytest.mark.parametrize("body, where, expected", BAD, ids=[b[1] for b in BAD])
def test_a_bad_tune_file_is_one_line_before_any_trial_runs(tmp_path, capsys, body, where, expected):
    p = tmp_path / "bad.toml"
    p.write_text(body)
    out = tmp_path / "out"
    assert cli(["tune", str(p), "--out", str(out), "--workers", "1", "--quiet"]) == 2
    text, err = capsys.readouterr()
    assert "Traceback" not in text + err
    line = err.strip().splitlines()[-1]
    assert line.startswith(f"robofish tune: {p}") and where in line and expected in line, line
    assert not out.exists()


def test_the_shipped_tune_file_loads():
    spec = load_tune(ROOT / "scenarios" / "tune" / "dqn_lr_gamma.toml")
    assert [p.name for p in spec.params] == ["learning_rate", "gamma", "epsilon_start", "batch_size"]
    assert spec.params[0].log and spec.params[2].values == [None, 0.5, 1.0]


def test_another_search_in_the_folder_is_refused(tmp_path):
    out = tmp_path / "out"
    run_tune(tiny(tmp_path, trials=1), out, Executor.serial())
    other = tmp_path / "other.toml"
    other.write_text(TINY.format(trials=1).replace("seed = 3", "seed = 4"))
    with pytest.raises(Exception, match="holds trials of another search"):
        run_tune(other, out, Executor.serial())


# ---------------------------------------------------------------------- the search

def test_a_seeded_search_is_reproducible_and_the_same_on_local_workers(tmp_path):
    p = tiny(tmp_path)
    a = run_tune(p, tmp_path / "a", Executor.serial())
    b = run_tune(p, tmp_path / "b", Executor.serial())
    c = run_tune(p, tmp_path / "c", Executor.local(2))
    assert a["status"] == b["status"] == c["status"] == "complete" and a["complete"] == 4
    cols, rows_a = table(tmp_path / "a")
    assert cols == table(tmp_path / "c")[0]
    assert without_wall_time(rows_a) == without_wall_time(table(tmp_path / "b")[1]) \
        == without_wall_time(table(tmp_path / "c")[1])
    # the parameters are drawn (not one point), within their ranges, each trial its own
    lrs = [float(r["learning_rate [1]"]) for r in rows_a]
    assert len(set(lrs)) == 4 and all(1e-4 <= x <= 1e-1 for x in lrs)
    assert all(0.5 <= float(r["gamma [1]"]) <= 0.99 for r in rows_a)
    # another sampler seed draws other trials
    other = tmp_path / "other.toml"
    other.write_text(TINY.format(trials=4).replace("seed = 3", "seed = 4"))
    run_tune(other, tmp_path / "d", Executor.serial())
    assert [r["learning_rate [1]"] for r in table(tmp_path / "d")[1]] != [r["learning_rate [1]"] for r in rows_a]


def test_the_table_and_best_config_are_true_to_the_trials(tmp_path):
    out = tmp_path / "out"
    state = run_tune(tiny(tmp_path), out, Executor.serial())
    cols, rows = table(out)
    assert cols[:6] == ["trial", "status", "error", "learning_rate [1]", "gamma [1]", "hidden_sizes [units]"]
    assert "mean_u [m/s]" in cols and "wall_time [s]" in cols
    objective = next(c for c in cols if c.startswith("objective: reward"))
    best = json.loads((out / "best_config.json").read_text())
    values = [float(r[objective]) for r in rows]
    assert best["value"] == max(values) == state["best"]["value"]
    row = rows[best["trial"]]
    assert float(row["learning_rate [1]"]) == best["config"]["learning_rate"] == best["params"]["learning_rate"]
    assert json.loads(row["hidden_sizes [units]"]) == best["config"]["hidden_sizes"]
    assert best["config"]["episodes"] == 2 and "seed" not in best["config"]
    # the objective is the steady re-measurement written next to the trained agent
    steady = json.loads((out / best["trained"][0] / "best_params.json").read_text())
    assert steady["reward"] == best["value"] and "search_reward" in steady
    assert (out / best["trained"][0] / "agent.pt").is_file()


def test_a_rerun_with_more_trials_reuses_the_done_ones_and_ends_as_one_search(tmp_path):
    out = tmp_path / "out"
    first = run_tune(tiny(tmp_path, trials=2), out, Executor.serial())
    assert first["complete"] == 2 and first["reused"] == 0
    again = run_tune(tiny(tmp_path, trials=4), out, Executor.serial())
    assert again["complete"] == 4 and again["reused"] == 2
    run_tune(tiny(tmp_path, trials=4, name="fresh.toml"), tmp_path / "fresh", Executor.serial())
    assert without_wall_time(table(out)[1]) == without_wall_time(table(tmp_path / "fresh")[1])


def test_a_failing_trial_is_recorded_and_the_search_goes_on(tmp_path, monkeypatch, capsys):
    import agents.dqn
    real = agents.dqn.train
    calls = []

    def train(env_fn, cfg, out):
        calls.append(cfg)
        if len(calls) == 2:
            raise RuntimeError("the co-simulation refused a step")
        return real(env_fn, cfg, out)
    monkeypatch.setattr(agents.dqn, "train", train)
    out = tmp_path / "out"
    assert cli(["tune", str(tiny(tmp_path)), "--out", str(out), "--workers", "1", "--quiet"]) == 1
    assert "trial 1 failed: RuntimeError: the co-simulation refused a step" in capsys.readouterr().out
    _, rows = table(out)
    assert [r["status"] for r in rows] == ["complete", "failed", "complete", "complete"]
    assert "refused a step" in rows[1]["error"] and rows[1][next(c for c in rows[1] if c.startswith("objective"))] == ""
    state = json.loads((out / "tune.json").read_text())
    assert state["failed"] == 1 and state["failures"][0]["trial"] == 1 and state["best"]["trial"] != 1
    # a rerun runs the failed trial again (now it passes), reuses the trial before it and runs the later
    # ones the sampler now proposes differently: it ends as a search without the failure
    monkeypatch.setattr(agents.dqn, "train", real)
    again = run_tune(tiny(tmp_path), out, Executor.serial())
    assert again["failed"] == 0 and again["reused"] >= 1
    run_tune(tiny(tmp_path, name="fresh.toml"), tmp_path / "fresh", Executor.serial())
    assert without_wall_time(table(out)[1]) == without_wall_time(table(tmp_path / "fresh")[1])


def test_ctrl_c_keeps_the_finished_trials_and_the_resumed_search_is_the_uninterrupted_one(tmp_path):
    p = tiny(tmp_path, trials=8)
    out = tmp_path / "out"
    returncode, stdout = interrupt_when_recorded(["tune", str(p), "--out", str(out), "--workers", "2", "--quiet"],
                                                  out / "trials.jsonl", 1, 180)
    assert returncode == 130, stdout
    state = json.loads((out / "tune.json").read_text())
    assert state["status"] == "interrupted" and state["failed"] == 0 and 0 < state["complete"] < 8
    assert len(table(out)[1]) == state["complete"]
    again = run_tune(p, out, Executor.serial())
    assert again["status"] == "complete" and again["complete"] == 8 and again["reused"] >= state["complete"]
    run_tune(tiny(tmp_path, trials=8, name="whole.toml"), tmp_path / "whole", Executor.serial())
    assert without_wall_time(table(out)[1]) == without_wall_time(table(tmp_path / "whole")[1])


def test_a_search_on_ray_gives_the_serial_table(tmp_path):
    pytest.importorskip("ray", reason="Ray is not installed (pip install 'robofish-cosim[ray]')")
    p = tiny(tmp_path)
    run_tune(p, tmp_path / "serial", Executor.serial())
    state = run_tune(p, tmp_path / "ray", Executor.ray(workers=2))
    assert state["complete"] == 4 and state["backend"].startswith("Ray")
    assert without_wall_time(table(tmp_path / "serial")[1]) == without_wall_time(table(tmp_path / "ray")[1])


def test_parse_tune_reads_log_int_and_categorical_params():
    spec = parse_tune({"trials": 3, "param": [{"name": "batch_size", "range": [16, 128], "step": 16},
                                               {"name": "target_network_frequency", "range": [10, 1000], "log": True},
                                               {"name": "double_dqn", "values": [True, False]}]}, "t.toml")
    bs, tnf, dd = spec.params
    assert bs.bounds == (16, 128) and bs.step == 16 and not bs.log
    assert tnf.log and tnf.step == 1 and dd.values == [True, False]
    with pytest.raises(ScenarioError, match=r"t.toml: param\[0\].step = 5: expected 1 with log"):
        parse_tune({"param": [{"name": "batch_size", "range": [16, 128], "step": 5, "log": True}]}, "t.toml")


def test_the_objective_is_the_mean_over_the_seeds(tmp_path):
    p = tmp_path / "two.toml"
    p.write_text(TINY.format(trials=1).replace("seeds = [0]", "seeds = [0, 5]"))
    out = tmp_path / "out"
    run_tune(p, out, Executor.serial())
    cols, (row,) = table(out)
    per_seed = json.loads(row["reward per seed [1]"])
    steady = [json.loads((out / "trials" / "0" / f"seed{s}" / "best_params.json").read_text())["reward"] for s in (0, 5)]
    assert per_seed == steady
    objective = next(c for c in cols if c.startswith("objective: reward, mean over 2 seed(s)"))
    assert float(row[objective]) == pytest.approx(sum(steady) / 2, rel=1e-12)


def test_a_tune_file_without_scenario_trains_in_the_bounded_configuration(tmp_path):
    out = tmp_path / "out"
    run_tune(tiny(tmp_path, trials=1), out, Executor.serial())
    best = json.loads((out / "trials" / "0" / "seed0" / "best_params.json").read_text())
    assert (best["configuration"], best["protocol"], best["reward_name"]) == ("bounded", "robot", "sustained")
    assert len(best["saturation_fraction"]) == 4  # the servos of the bounded configuration


def test_optuna_missing_is_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "optuna", None)  # import optuna raises ImportError
    out = tmp_path / "out"
    assert cli(["tune", str(tiny(tmp_path)), "--out", str(out), "--workers", "1", "--quiet"]) == 2
    text, err = capsys.readouterr()
    line = err.strip().splitlines()[-1]
    assert "Traceback" not in text + err and line.startswith("robofish tune: Optuna is not installed")
    assert "robofish-cosim[tune]" in line
    assert not out.exists()


def test_train_takes_the_best_config_and_reproduces_its_trial(tmp_path, capsys):
    """`robofish train --hyperparameters best_config.json` trains with the best trial's
    DQNConfig: with the trial's seed it is the trial's training again, to the last digit."""
    from agents.checkpoint import read_checkpoint
    out = tmp_path / "out"
    run_tune(tiny(tmp_path), out, Executor.serial())
    best = json.loads((out / "best_config.json").read_text())
    again = tmp_path / "again"
    assert cli(["train", "--hyperparameters", str(out / "best_config.json"), "--seed", "0", "--out", str(again),
                "--quiet"]) == 0
    assert f"hyperparameters from {out / 'best_config.json'}: episodes = 2" in capsys.readouterr().out
    config = read_checkpoint(again / "agent.pt")["config"]
    for name in ("learning_rate", "gamma", "hidden_sizes", "episodes", "max_episode_steps", "batch_size"):
        assert config[name] == best["config"][name], name
    trial = json.loads((out / best["trained"][0] / "best_params.json").read_text())
    mine = json.loads((again / "best_params.json").read_text())
    assert mine["amplitudes_deg"] == trial["amplitudes_deg"] and mine["reward"] == trial["reward"]


@pytest.mark.parametrize("content, expected", [
    ('{"config": {"learning_rate": -1}}', "config.learning_rate = -1: expected a number in (0, 1]"),
    ('{"learning_rate": 0.01, "momentum": 0.9}', "momentum = 0.9: expected a DQNConfig hyperparameter: one of "),
    ('{"hidden_sizes": [64, 0]}', "hidden_sizes[1] = 0: expected a whole number"),
    ("[1, 2]", "(the file) = [1, 2]: expected a JSON object of DQNConfig fields"),
    ("{learning_rate: 1}", "not a JSON file (Expecting property name"),
])
def test_a_bad_hyperparameter_file_is_one_line(tmp_path, capsys, content, expected):
    f = tmp_path / "h.json"
    f.write_text(content)
    assert cli(["train", "--hyperparameters", str(f), "--episodes", "1", "--out", str(tmp_path / "o"),
                "--quiet"]) == 2
    out, err = capsys.readouterr()
    (line,) = [ln for ln in err.splitlines() if ln.startswith("robofish train:")]
    assert "Traceback" not in out + err and line.startswith(f"robofish train: {f}: ") and expected in line, line
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("fixed, param, key", [
    ("episodes = 3\n", "", "fixed.episodes = 3"),
    ("episodes = 4\nmax_episode_steps = 4\nlearning_starts = 20\n", "", "fixed.episodes = 4"),
    ("learning_starts = 100\n", '[[param]]\nname = "episodes"\nrange = [2, 10]\n', "param[1] = 2"),
])
def test_a_search_with_trials_that_would_train_nothing_is_refused(tmp_path, capsys, fixed, param, key):
    """Fewer env steps than learning_starts (and the first train_frequency step after it):
    DQN never updates, every trial ties at its untrained reward.  Refused before any trial."""
    p = tmp_path / "few.toml"
    p.write_text(f'name = "few"\ntrials = 2\n[fixed]\n{fixed}[[param]]\nname = "learning_rate"\nrange = [1e-4, 1e-2]\n'
                 f'log = true\n{param}')
    out = tmp_path / "out"
    assert cli(["tune", str(p), "--out", str(out), "--workers", "1", "--quiet"]) == 2
    text, err = capsys.readouterr()
    (line,) = err.splitlines()
    assert line.startswith(f"robofish tune: {p}: {key}: expected every trial to train: ") and \
        "that come before DQN's first update (learning_starts = " in line and "nothing would be learnt" in line, line
    assert not out.exists()


def test_train_refuses_a_budget_that_trains_nothing(tmp_path, capsys):
    out = tmp_path / "o"
    assert cli(["train", "--episodes", "3", "--out", str(out), "--quiet"]) == 2
    assert capsys.readouterr().err.strip() == (
        "robofish train: --episodes 3: 3 episodes of at most 30 actions are 90 env steps, fewer than the 101 that "
        "come before DQN's first update (learning_starts = 100 steps of random actions, train_frequency = 1): nothing "
        "would be learnt; more episodes or a smaller learning_starts")
    assert not out.exists()
    f = tmp_path / "h.json"
    f.write_text('{"learning_starts": 200, "train_frequency": 4}')
    assert cli(["train", "--episodes", "6", "--hyperparameters", str(f), "--out", str(out), "--quiet"]) == 2
    assert f"--episodes 6 with the hyperparameters of {f}: 6 episodes of at most 30 actions are 180 env steps, fewer " \
           "than the 204 that come before" in capsys.readouterr().err


# ---------------------------------------------------------------------- the study in OUT/study.db

def stored_study(out: Path, name: str = "tiny"):
    return optuna.load_study(study_name=name, storage=f"sqlite:///{out / 'study.db'}")


def test_the_study_db_holds_the_trials_of_the_table(tmp_path):
    out = tmp_path / "out"
    run_tune(tiny(tmp_path, trials=2), out, Executor.serial())
    cols, rows = table(out)
    objective = next(c for c in cols if c.startswith("objective: reward"))
    trials = stored_study(out).trials
    assert [t.number for t in trials] == [t.user_attrs["trial"] for t in trials] == [int(r["trial"]) for r in rows]
    for t, r in zip(trials, rows):
        assert t.state == optuna.trial.TrialState.COMPLETE and t.value == float(r[objective])
        assert t.params["learning_rate"] == float(r["learning_rate [1]"]) and t.params["gamma"] == float(r["gamma [1]"])
        assert json.loads(t.params["hidden_sizes"]) == json.loads(r["hidden_sizes [units]"])
        assert [s["reward"] for s in t.user_attrs["seeds"]] == json.loads(r["reward per seed [1]"])
    # a rerun keeps it where it is (not moved to previous/ as the outputs are) and adds to it
    run_tune(tiny(tmp_path, trials=3), out, Executor.serial())
    assert len(stored_study(out).trials) == 3 and not (out / "previous" / "study.db").exists()


def test_a_killed_tune_resumes_from_the_study_db_without_running_the_complete_trials(tmp_path, monkeypatch):
    """SIGKILL while trial 1 runs: the study keeps trial 0 complete and trial 1 RUNNING.  The
    rerun (trials.jsonl removed: the study alone is what it resumes from) re-queues trial 1
    and runs it under its own number, does not train trial 0 again, and completes the search."""
    import agents.dqn
    p = tiny(tmp_path)
    out = tmp_path / "out"
    proc = start_verb(["tune", str(p), "--out", str(out), "--workers", "1", "--quiet"])
    try:
        wait_recorded(proc, out / "trials.jsonl", 1, 180)
        proc.kill()
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    killed = {t.number: t for t in stored_study(out).trials}
    assert killed[0].state == optuna.trial.TrialState.COMPLETE
    assert killed[1].state == optuna.trial.TrialState.RUNNING   # the batch's second trial was running
    (out / "trials.jsonl").unlink()
    real, trained = agents.dqn.train, []
    monkeypatch.setattr(agents.dqn, "train", lambda env_fn, cfg, o: trained.append(o) or real(env_fn, cfg, o))
    state = run_tune(p, out, Executor.serial())
    assert state["status"] == "complete" and state["complete"] == 4 and state["reused"] == 1
    assert sorted(Path(o).parent.name for o in trained) == ["1", "2", "3"]   # not trial 0
    trials = stored_study(out).trials
    assert [(t.number, t.user_attrs["trial"], t.state.name) for t in trials] == [(n, n, "COMPLETE") for n in range(4)]
    assert trials[0].value == killed[0].value and trials[1].params == killed[1].params
    assert [int(r["trial"]) for r in table(out)[1]] == [0, 1, 2, 3]


@pytest.mark.parametrize("change, what", [
    (("range = [0.5, 0.99]", "range = [0.6, 0.99]"), "(search space learning_rate in [0.0001, 0.1] (log); gamma in "
                                                     "[0.5, 0.99]; hidden_sizes in [[16, 16], [32]], not "
                                                     "learning_rate in [0.0001, 0.1] (log); gamma in [0.6, 0.99]"),
    (('name = "tiny"', 'name = "other"'), "(study 'tiny', not 'other'; of "),
    (("seed = 3", "seed = 4"), "(study 'tiny' with seed = 3, not 4; of "),
])
def test_a_study_db_of_another_tune_file_is_refused(tmp_path, capsys, change, what):
    run_tune(tiny(tmp_path, trials=1), tmp_path / "a", Executor.serial())
    out = tmp_path / "b"
    out.mkdir()
    shutil.copy(tmp_path / "a" / "study.db", out / "study.db")
    other = tmp_path / "other.toml"
    other.write_text(TINY.format(trials=1).replace(*change))
    assert cli(["tune", str(other), "--out", str(out), "--workers", "1", "--quiet"]) == 2
    text, err = capsys.readouterr()
    (line,) = err.strip().splitlines()
    assert "Traceback" not in text + err and line.startswith(
        f"robofish tune: --out {out}: {out / 'study.db'} holds trials of another search ") and what in line, line
    assert line.endswith(f"of {other}); use another output folder, or remove it to start again"), line
    assert not (out / "trials").exists() and len(stored_study(tmp_path / "a").trials) == 1


def test_a_study_db_of_another_program_is_refused_and_left_as_it_was(tmp_path, capsys):
    import sqlite3
    out = tmp_path / "out"
    out.mkdir()
    con = sqlite3.connect(out / "study.db")
    con.execute("CREATE TABLE invoices (id INTEGER, total REAL)")
    con.commit()
    con.close()
    before = (out / "study.db").read_bytes()
    assert cli(["tune", str(tiny(tmp_path, trials=1)), "--out", str(out), "--workers", "1", "--quiet"]) == 2
    text, err = capsys.readouterr()
    (line,) = err.strip().splitlines()
    assert "Traceback" not in text + err and line == (
        f"robofish tune: --out {out}: {out / 'study.db'}: an SQLite database of another program (tables "
        "invoices), not an Optuna study; remove it to start again"), line
    assert (out / "study.db").read_bytes() == before and not (out / "trials").exists()


def test_a_study_db_that_is_not_an_optuna_study_is_one_line(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "study.db").write_bytes(b"not a database, and hostile \x00\xff" * 64)
    assert cli(["tune", str(tiny(tmp_path, trials=1)), "--out", str(out), "--workers", "1", "--quiet"]) == 2
    text, err = capsys.readouterr()
    (line,) = err.strip().splitlines()
    assert "Traceback" not in text + err and line.startswith(
        f"robofish tune: --out {out}: {out / 'study.db'}: not an Optuna study that Optuna ") and \
        "file is not a database" in line and line.endswith("remove it to start again"), line
    assert not (out / "trials").exists()
