"""The execution layer (experiments/execution/executor.py) and what runs on it besides sweeps: PSO's
swarm evaluated as batches, `robofish train --seeds`."""
from __future__ import annotations

import csv
import json
import os

import pytest

from agents.pso import optimize
from robofish_cosim.cli import main as cli
from robofish_cosim.experiments.execution.executor import Executor, Workers, map_jobs, run_jobs
from robofish_cosim.experiments.execution.worker_process import worker_identity
from robofish_cosim.experiments.optimisation.optimize import pso_evaluation
from robofish_cosim.experiments.optimisation.train import parse_seeds
from robofish_cosim.errors import InputError


def test_local_workers_keep_the_order_and_are_other_processes():
    where = map_jobs(worker_identity, [0.0] * 8, Executor.local(2))
    pids = {w["pid"] for w in where}
    assert os.getpid() not in pids and 1 <= len(pids) <= 2
    assert map_jobs(worker_identity, [0.0], Executor.serial())[0]["pid"] == os.getpid()


def test_a_failing_job_is_reported_and_the_others_finish():
    # int("x") raises ValueError in the worker; the other jobs come back
    done = sorted(run_jobs(int, ["1", "x", "3"], Executor.local(2)), key=lambda d: d.index)
    assert [d.result for d in done] == [1, None, 3]
    assert not done[1].ok and done[1].error.startswith("ValueError") and "invalid literal" in done[1].error
    assert "Traceback" in done[1].traceback
    with pytest.raises(RuntimeError, match="job 1 failed: ValueError"):
        map_jobs(int, ["1", "x"], Executor.serial())


def test_a_worker_keeps_its_env_across_batches():
    """One Workers session: the same worker processes answer every batch, each reusing the
    env it built (`worker_resource`), and the rewards equal the env's own in this process."""
    from robofish_cosim.envs import PikeNCPGEnv
    params = [[10, 15, 20, 25, 30, 15, 15], [15, 20, 25, 30, 30, 20, 10], [10, 20, 30, 40, 20, 20, 20]]
    env = PikeNCPGEnv()
    try:
        expected = [env.evaluate(p[:4], p[4:])[0] for p in params]
    finally:
        env.close()
    with Workers(Executor.local(2)) as w:
        first = w.map(pso_evaluation, [({}, p) for p in params])
        pids_a = {x["pid"] for x in w.map(worker_identity, [0.2] * 4)}
        second = w.map(pso_evaluation, [({}, p) for p in reversed(params)])
        pids_b = {x["pid"] for x in w.map(worker_identity, [0.2] * 4)}
    assert first == expected and second == expected[::-1]
    assert pids_a == pids_b


def test_pso_on_workers_gives_the_serial_history():
    from robofish_cosim.envs import PikeNCPGEnv
    from robofish_cosim.experiments.optimisation.optimize import pso_objective
    env = PikeNCPGEnv()
    try:
        serial = optimize(pso_objective(env), budget=13, seed=5, n_particles=4)
    finally:
        env.close()
    calls = []
    with Workers(Executor.local(2)) as w:
        def batch(xs):
            calls.append(len(xs))
            return w.map(pso_evaluation, [({}, x.tolist()) for x in xs])
        batched = optimize(lambda x: pytest.fail("the objective is not called with a batch"), budget=13, seed=5,
                           n_particles=4, evaluate_batch=batch)
    assert calls == [4, 4, 4, 1]  # one batch per iteration, the budget exact
    assert [r["value"] for r in batched.history] == [r["value"] for r in serial.history]
    assert batched.best_params.tolist() == serial.best_params.tolist()


@pytest.mark.parametrize("text, seeds", [("0-3", [0, 1, 2, 3]), ("5", [5]), ("0,3,7", [0, 3, 7]),
                                         ("0-1,8", [0, 1, 8])])
def test_seeds_are_read(text, seeds):
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize("text", ["", "a", "3-1", "-1", "0,0", "1-2-3"])
def test_bad_seeds_are_refused(text):
    with pytest.raises(InputError, match="--seeds"):
        parse_seeds(text)


def test_train_seeds_on_workers(tmp_path, capsys):
    """Two seeds of one short episode each on two workers: a folder per seed, seeds.csv with
    a row each, and seed 1's optimum the one a training of seed 1 alone finds."""
    out = tmp_path / "seeds"
    early = tmp_path / "early.json"  # updates from the 11th step: one short episode trains
    early.write_text('{"learning_starts": 10}')
    assert cli(["train", "--seeds", "0-1", "--episodes", "1", "--hyperparameters", str(early), "--workers", "2",
                "--out", str(out), "--quiet"]) == 0
    assert "2 of 2 seeds trained" in capsys.readouterr().out
    with open(out / "seeds.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["seed"] for r in rows] == ["0", "1"] and all(r["status"] == "complete" for r in rows)
    for s in (0, 1):
        assert (out / f"seed{s}" / "agent.pt").is_file()
    alone = tmp_path / "alone"
    assert cli(["train", "--seed", "1", "--episodes", "1", "--hyperparameters", str(early), "--out", str(alone),
                "--quiet"]) == 0
    best = json.loads((alone / "best_params.json").read_text())
    assert json.loads(rows[1]["amplitudes_deg"]) == best["amplitudes_deg"]
    assert json.loads(rows[1]["phase_lags_deg"]) == best["phase_lags_deg"]


def test_without_pdeathsig_a_worker_watches_its_parent(tmp_path):
    """The fallback where prctl is not available: a thread of the worker ends it once its
    parent's pid has changed (the parent ended)."""
    import subprocess
    import sys
    import time
    from cli_process import alive
    from robofish_cosim.paths import ROOT
    child = ("import os, threading, time; from robofish_cosim.experiments.execution import worker_process as e; "
             "e.PARENT_WATCH_SECONDS = 0.05; "
             "threading.Thread(target=e._watch_parent, args=(os.getppid(),), daemon=True).start(); "
             "print(os.getpid(), flush=True); time.sleep(60)")
    parent = ("import os, subprocess, sys; "
              f"c = subprocess.Popen([sys.executable, '-c', {child!r}], stdout=subprocess.PIPE); "
              "print(c.stdout.readline().decode().strip(), flush=True); os._exit(0)")
    r = subprocess.run([sys.executable, "-c", parent], capture_output=True, text=True, cwd=ROOT, timeout=60)
    pid = int(r.stdout.strip())
    deadline = time.monotonic() + 5
    while alive(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not alive(pid), "the worker outlived its parent"
