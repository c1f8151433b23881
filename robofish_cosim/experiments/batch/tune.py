"""`robofish tune TUNE.toml`: a hyperparameter search for DQN (experiments/batch/tune_file.py) with
Optuna's samplers, its trials run on the execution layer (experiments/execution/executor.py: this
process, local worker processes or Ray).

A trial trains DQN once per seed of the file with the trial's DQNConfig (in the file's scenario,
else the bounded configuration, as `robofish train`) and re-measures each training's best
parameters in a steady swim (optimisation/steady.py, steady_record); its objective is the mean over the seeds
of the steady reward (or net speed, or mean forward speed).

The search runs in batches of `batch` trials: Optuna proposes them (`study.ask`), the execution
layer runs them side by side, and Optuna is told their results in trial order before the next batch
is proposed. So the trials, their order and the seeded sampler's draws depend on the file alone,
not on the executor or the number of workers: a serial, a local and a Ray search of the same file
give the same table.

The output folder (locked, outputs.OutputFolder):

    tune.json           settings, executor, status (running | complete | interrupted), counts, the best trial
    study.db            the Optuna study (SQLite, named as the tune file): every trial, its state, params,
                        objective, user attributes "trial" (the search's number), "seeds", "error"; what a
                        rerun resumes from and `optuna-dashboard sqlite:///OUT/study.db` shows
    trials.jsonl        a log of the finished trials (sweep.RecordLog): params, status, error, figures
    trials.csv          a row per finished trial: status, error, parameters, objective, the seeds' mean figures
    best_config.json    the best complete trial: its whole DQNConfig, objective, each seed's figures
    trials/<n>/seed<S>/ each training's agent.pt, training.csv, best_params.json (steady figures)

Resuming (docs/sweeps.md): rerun into the same folder; it continues the study in study.db. The
search is replayed with the same seeded sampler (its draws are not in the storage); a proposed
trial the study holds complete with the same parameters is told its stored result instead of
running (a training is deterministic under its seed); the others run. So a resumed search ends as
the uninterrupted one would, and more `trials` extend a finished one. Trials left RUNNING by a
killed run (the lock says nothing runs them) or unfinished at Ctrl-C are re-queued (WAITING), not
failed: the replay proposes them again, and they run under their own number. A study.db of another
search (other settings, space or name) is refused. A failed trial (its training or swim raised, a
non-finite objective) is recorded with its error, told to Optuna as failed, and the search goes on.
Ctrl-C: the trials running finish and are recorded, the table is written, status interrupted; a
second Ctrl-C stops at once.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents.tpe import require_optuna
from ...errors import InputError
from ...outputs import OutputFolder, write_csv, write_json
from ..execution.executor import Executor, Workers
from ..execution.interrupts import SigintGuard
from .sweep import RecordLog
from .tune_file import TuneSpec, load_tune
from .tune_study import StudyStore, decoded, trial_record

TUNE_OUTPUTS = ("tune.json", "trials.csv", "best_config.json")
#: the steady figures kept of each training (optimisation/steady.py, STEADY_KEYS) and their units
FIGURES = {"reward": "1", "mean_u": "m/s", "net_speed": "m/s", "mean_power": "W", "cost_of_transport": "1"}


def tune_env_kwargs(spec: TuneSpec) -> dict[str, Any]:
    """The env of a tune file's trainings: its scenario, else the bounded configuration
    (the default of `robofish run`, `train` and `optimize`)."""
    from ...cosim.configurations import BOUNDED
    return spec.env_kwargs() or {"configuration": BOUNDED}


@dataclass(frozen=True)
class TrialJob:
    """What a worker needs to run one trial: data only."""

    number: int
    config: dict          # DQNConfig fields (fixed and searched), without seed
    seeds: tuple[int, ...]
    env_kwargs: dict
    out: str              # trials/<n>/
    objective: str


def run_trial(job: TrialJob) -> dict:
    """Train once per seed and re-measure each optimum in a steady swim (in a worker):
    {"seeds": [{seed, figures, total_steps, wall_time}], "objective": mean}.  Raises if a
    training fails or the objective is not a finite number."""
    import torch
    from agents.dqn import DQNConfig, make_env_fn, train
    from ..optimisation.env_options import env_id_of, env_settings
    from ..optimisation.steady import steady_record
    torch.set_num_threads(1)  # the workers share the CPUs
    per_seed = []
    for s in job.seeds:
        out = Path(job.out) / f"seed{s}"
        cfg = DQNConfig.from_dict({**job.config, "seed": s, "progress": False})
        result = train(make_env_fn(env_id_of(job.env_kwargs), **job.env_kwargs), cfg, out)
        best = steady_record(json.loads(result.files["best_params"].read_text()), job.env_kwargs)
        best.update(env_settings(job.env_kwargs))
        write_json(out / "best_params.json", best)
        per_seed.append({"seed": s, **{k: best.get(k) for k in FIGURES}, "total_steps": result.total_steps,
                         "wall_time": result.wall_time})
    values = [r[job.objective] for r in per_seed]
    if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
        raise ValueError(f"objective {job.objective} not a finite number: {values}")
    return {"seeds": per_seed, "objective": float(sum(values) / len(values))}


def distributions(spec: TuneSpec) -> dict[str, Any]:
    """Optuna's distribution of every searched field (lists among the choices as JSON text:
    Optuna's choices are plain values)."""
    import optuna.distributions as d
    out: dict[str, Any] = {}
    for p in spec.params:
        if p.values is not None:
            out[p.name] = d.CategoricalDistribution([json.dumps(v) if isinstance(v, list) else v for v in p.values])
        elif p.step is not None:
            out[p.name] = d.IntDistribution(int(p.bounds[0]), int(p.bounds[1]), log=p.log, step=p.step)
        else:
            out[p.name] = d.FloatDistribution(p.bounds[0], p.bounds[1], log=p.log)
    return out


def sampler(spec: TuneSpec):
    import optuna
    if spec.sampler == "random":
        return optuna.samplers.RandomSampler(seed=spec.seed)
    return optuna.samplers.TPESampler(seed=spec.seed, n_startup_trials=spec.startup_trials)


class TuneRun:
    """One search into its output folder."""

    def __init__(self, spec: TuneSpec, out: Path, executor: Executor | Workers):
        self.spec, self.out, self.executor = spec, out, executor
        self.key = spec.search_key()
        self.log = RecordLog(out / "trials.jsonl")
        self.previous: dict[int, dict] = {}   # records a previous run left (the last of each trial)
        self.records: dict[int, dict] = {}    # this run's view: every trial told so far

    def load_records(self) -> None:  # the study (refused if of another search) and what it holds
        if any(rec.get("key") != self.key for rec in self.log.read()):  # (also a folder from before study.db)
            raise InputError(f"--out {self.out}: {self.log.path} holds trials of another search (other settings than "
                             f"{self.spec.source}); use another output folder, or remove it to start again")
        self.store = StudyStore(self.spec, self.out, self.key)
        self.previous = self.store.load()

    def job(self, number: int, params: dict) -> TrialJob:
        return TrialJob(number, {**self.spec.fixed, **params}, tuple(self.spec.seeds), tune_env_kwargs(self.spec),
                        str((self.out / "trials" / str(number)).resolve()), self.spec.objective)

    def record(self, number: int, params: dict, done, trial_id: int) -> dict:
        """A finished trial into the study, then into the log (the study is what a rerun reads)."""
        result = done.result or {}
        rec = trial_record(self.key, number, params, bool(done.result), done.error, done.traceback,
                           result.get("objective"), result.get("seeds"))
        self.store.finish(trial_id, rec)
        self.log.append(rec)
        return rec

    def run(self, on_trial=None, sigint: SigintGuard | None = None) -> str:
        optuna = require_optuna()
        from optuna.trial import TrialState
        study = optuna.create_study(direction="maximize", sampler=sampler(self.spec))
        dists = distributions(self.spec)
        own = not isinstance(self.executor, Workers)
        workers = Workers(self.executor).__enter__() if own else self.executor
        self.log.open()
        status = "complete"
        try:
            while len(self.records) < self.spec.trials:
                if sigint is not None and sigint.count:
                    raise KeyboardInterrupt
                k = min(self.spec.batch, self.spec.trials - len(self.records))
                asked = [study.ask(dists) for _ in range(k)]
                told: dict[int, dict] = {}
                todo = []
                for t in asked:
                    params = decoded(self.spec, t.params)
                    prev = self.previous.get(t.number)
                    if prev is not None and prev["status"] == "complete" and prev["params"] == params:
                        told[t.number] = prev
                        if on_trial is not None:
                            on_trial(prev)
                    else:
                        todo.append((t, params))
                started = {t.number: self.store.start(t.number, t) for t, _ in todo}
                try:
                    for done in workers.run(run_trial, [self.job(t.number, p) for t, p in todo], sigint):
                        t, params = todo[done.index]
                        told[t.number] = rec = self.record(t.number, params, done, started.pop(t.number))
                        if on_trial is not None:
                            on_trial(rec)
                finally:  # what finished is told (in trial order), also when interrupted
                    for t, params in todo:
                        if t.number in started:  # not finished: queued for the rerun
                            self.store.requeue(t.number, started.pop(t.number), params)
                    for t in asked:
                        rec = told.get(t.number)
                        if rec is None:
                            continue
                        if rec["status"] == "complete":
                            study.tell(t, rec["objective"])
                        else:
                            study.tell(t, state=TrialState.FAIL)
                        self.records[t.number] = rec
            self.store.drop_superseded()
        except KeyboardInterrupt:
            status = "interrupted"
        finally:
            self.log.close()
            if own:
                workers.close(wait=status == "complete")
        return status

    def best(self) -> dict | None:
        ok = [r for r in self.records.values() if r["status"] == "complete"]
        return max(ok, key=lambda r: (r["objective"], -r["trial"])) if ok else None

    def table(self) -> tuple[list[str], list[list[Any]]]:
        spec = self.spec
        cols = (["trial", "status", "error"] + [f"{p.name} [{p.unit}]" for p in spec.params]
                + [f"objective: {spec.objective}, mean over {len(spec.seeds)} seed(s) [{spec.objective_unit}]"]
                + [f"{k} [{u}]" for k, u in FIGURES.items()]
                + ["total_steps [steps]", "wall_time [s]", f"{spec.objective} per seed [{spec.objective_unit}]"])
        rows = []
        for n in sorted(self.records):
            r = self.records[n]
            seeds = r.get("seeds") or []

            def mean(k):
                xs = [s[k] for s in seeds if isinstance(s.get(k), (int, float))]
                return sum(xs) / len(xs) if xs else ""
            rows.append([n, r["status"], (r.get("error") or "").replace("\n", " ")]
                        + [json.dumps(r["params"][p.name]) if isinstance(r["params"][p.name], list) or
                           r["params"][p.name] is None else r["params"][p.name] for p in spec.params]
                        + [r["objective"] if r["objective"] is not None else ""]
                        + [mean(k) for k in FIGURES] + [mean("total_steps"), mean("wall_time")]
                        + [json.dumps([s[spec.objective] for s in seeds]) if seeds else ""])
        return cols, rows

    def write_table(self) -> Path:
        cols, rows = self.table()
        return write_csv(self.out / "trials.csv", cols, rows)

    def write_best(self) -> Path | None:
        best = self.best()
        if best is None:
            return None
        from agents.dqn import DQNConfig
        config = DQNConfig.from_dict({**self.spec.fixed, **best["params"]}).to_dict()
        for k in ("seed", "progress", "tensorboard"):
            config.pop(k, None)
        return write_json(self.out / "best_config.json", {
            "trial": best["trial"], "objective": self.spec.objective, "objective_unit": self.spec.objective_unit,
            "value": best["objective"], "params": best["params"], "config": config, "seeds": best["seeds"],
            "trained": [str(Path("trials") / str(best["trial"]) / f"seed{s}") for s in self.spec.seeds],
            "measured": "each seed's best parameters re-measured in a steady swim (optimisation/steady.py, steady_record); "
                        "value: their mean"})


def run_tune(spec: TuneSpec | str | Path, out_dir: str | Path, executor: Executor | Workers = Executor(),
             progress: bool = False) -> dict:
    """Run (or resume) the search into `out_dir`; returns tune.json's content.  Bad input
    (the file, the folder, another search's records in it) raises before any trial runs;
    Ctrl-C returns with status "interrupted" after writing what is finished."""
    spec = spec if isinstance(spec, TuneSpec) else load_tune(spec)
    require_optuna()
    out = Path(out_dir)
    with SigintGuard() as sigint, OutputFolder(out, TUNE_OUTPUTS):
        runner = TuneRun(spec, out, executor)
        runner.load_records()
        wall0 = time.perf_counter()
        state: dict[str, Any] = {
            "status": "running", "backend": executor.describe(), "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "settings": spec.settings(), "key": runner.key, "source": spec.source,
            "note": "'running' after the search's process is gone means it was killed; study.db holds what finished"}
        write_json(out / "tune.json", state)
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=spec.trials, unit="trial", desc=spec.name)

        def on_trial(rec):
            if bar is not None:
                bar.update(1)
                best = runner.best()
                if best is not None:
                    bar.set_postfix(best=f"{best['objective']:.3g}", refresh=False)
        try:
            status = runner.run(on_trial, sigint)
        finally:
            runner.store.close()
            if bar is not None:
                bar.close()
        with sigint.interruptible(10 ** 9):  # the outputs are written whatever comes
            files = [runner.write_table()]
            best_file = runner.write_best()
            if best_file is not None:
                files.append(best_file)
            recs = runner.records.values()
            best = runner.best()
            state.update(status=status, wall_time=time.perf_counter() - wall0,
                         complete=sum(r["status"] == "complete" for r in recs),
                         failed=sum(r["status"] != "complete" for r in recs),
                         pending=spec.trials - len(runner.records),
                         reused=sum(1 for n, r in runner.records.items() if runner.previous.get(n) is r),
                         best=None if best is None else {"trial": best["trial"], "value": best["objective"],
                                                         "params": best["params"]},
                         files=[f.name for f in files],
                         failures=[{"trial": r["trial"], "error": r["error"]} for r in recs
                                   if r["status"] != "complete"][:20])
            write_json(out / "tune.json", state)
        return state
