"""`robofish sweep SWEEP.toml`: run every point of a sweep file (experiments/batch/sweep_file.py) on
the execution layer (experiments/execution/executor.py) and gather one table.

The output folder (locked for the sweep, outputs.OutputFolder):

    sweep.json          the sweep's settings, the columns with their units, the status and counts
    points.jsonl        one line per finished point, appended as it comes back (RecordLog): its
                        id, axis values, status (complete | failed), error, the run's summary
    points/<id>/        the point's run folder (summary.json, trace.mcap) with trace = true
    table.csv           one row per finished point, in the sweep's order: point, id, every axis,
                        status, error, every metric of the summary; headers "name [unit]"
    <metric>_vs_<axis>.png, <metric>_map.png   the plots (figures/sweep_plots.py)

A point's id is a hash of the base scenario's text, [set] and the point's values: a rerun
into the same folder skips the points whose record says complete and runs the others
(failed ones again), so an interrupted or extended sweep resumes.  A point that fails is
recorded with its error and the sweep goes on.  Ctrl-C: the points running finish and are
recorded, the table and plots are written for what is done, sweep.json says interrupted;
a second Ctrl-C stops at once (the running points are lost, the rest is kept).

Metric columns are taken from the summaries as they come: every number (or list of
numbers, one column per element) of every phase, so a metric added to the summary appears
without a change here; with more than one phase the columns are prefixed "p<i>.".
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from ...outputs import OutputFolder, write_csv, write_json
from ..execution.executor import Executor, Workers, run_jobs
from ..execution.interrupts import SigintGuard
from .sweep_file import Sweep, load_sweep

SWEEP_OUTPUTS = ("sweep.json", "table.csv")
#: units of the summary's phase metrics by name (task/metrics.py, experiments/single_run/run.py); a name not
#: here gets one by its ending (UNIT_ENDINGS) or none
METRIC_UNITS = {"mean_forward_speed": "m/s", "lateral_velocity_range": "m/s", "mean_ground_velocity": "m/s",
                "speed_through_water": "m/s", "mean_power": "W", "mean_positive_power": "W",
                "mean_electrical_power": "W", "cost_of_transport": "1", "periods_measured": "1", "start": "s",
                "end": "s", "measured_from": "s", "settled": "bool", "distance": "m", "displacement": "m",
                "saturation_fraction": "1", "fish_mass": "kg", "simulated_time": "s", "wall_time": "s",
                "lateral_velocity_range_imu": "m/s", "tail_excursion": "m", "strouhal_number": "1",
                "cost_of_transport_mechanical": "1", "cost_of_transport_electrical": "1", "max_thermal_load": "1"}
UNIT_ENDINGS = (("_speed", "m/s"), ("_velocity", "m/s"), ("_power", "W"), ("_energy", "J"), ("_work", "J"),
                ("_time", "s"), ("_fraction", "1"), ("_distance", "m"), ("cost_of_transport", "1"), ("_cot", "1"),
                ("_deg", "deg"), ("_body_lengths", "1"))


@dataclass(frozen=True)
class PointJob:
    """What a worker needs to run one point: data only (no FMU)."""

    id: str
    doc: dict
    source: str
    base_dir: str
    run_dir: str | None  # keep the run folder (with its trace) here; None: a temporary one


def run_point(job: PointJob) -> dict:
    """Run one point in a worker (reusing the worker's system for the same configuration);
    returns the run's status, error and summary.  Raises if the run could not start."""
    from ...scenario import parse_scenario
    from ..execution.worker_process import drop_worker_resource, worker_resource
    from ..single_run.reuse import system_key
    from ..single_run.run import run_scenario
    sc = parse_scenario(job.doc, job.source, Path(job.base_dir))
    key = ("PikeSystem",) + system_key(sc)

    def build():
        from ...cosim.fish import PikeSystem
        return PikeSystem(**sc.system_arguments())
    system = worker_resource(key, build)
    out = Path(job.run_dir) if job.run_dir else worker_resource("scratch", ScratchFolder).path
    try:
        res = run_scenario(sc, out, trace=job.run_dir is not None, plots=False, system=system,
                           summary_file=job.run_dir is not None)  # (a kept run folder has its summary.json)
    except BaseException:
        drop_worker_resource(key)  # an FMU that failed a step is not reused
        raise
    if res.status != "complete":
        drop_worker_resource(key)
    return {"status": res.status, "error": res.summary.get("error"), "summary": res.summary}


class ScratchFolder:
    """A worker's folder for the runs of points whose run folder is not kept (the record
    holds their summary): in memory (/dev/shm) where there is one, so that the run's
    atomic writes cost no disk syncs; held as the output folder of all of them (locked
    once: a run in a folder this process holds skips the lock, the space reserve and the
    move to previous/, which cost a 3 s point about a tenth of its time); removed by close()."""

    def __init__(self):
        from ..single_run.run import RUN_OUTPUTS
        shm = Path("/dev/shm")
        where = shm if shm.is_dir() and os.access(shm, os.W_OK) else None
        self.path = Path(tempfile.mkdtemp(prefix="robofish-points-", dir=where))
        self._held = OutputFolder(self.path, RUN_OUTPUTS)
        try:
            self._held.__enter__()
            self._held.release_reserve()  # (its runs write no file: no summary.json, no trace)
        except BaseException:
            shutil.rmtree(self.path, ignore_errors=True)
            raise

    def close(self) -> None:
        try:
            self._held.__exit__(None, None, None)
        finally:
            shutil.rmtree(self.path, ignore_errors=True)


def run_points(jobs: list[PointJob]) -> list[dict]:
    """Several points as one job (`points_per_job`): each point's result, or its error, in order."""
    import traceback
    out = []
    for job in jobs:
        try:
            out.append({"result": run_point(job)})
        except Exception as e:
            out.append({"error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()})
    return out


def metric_unit(name: str) -> str:
    base = name.split(".")[-1].split("[")[0]
    if base in METRIC_UNITS:
        return METRIC_UNITS[base]
    return next((u for end, u in UNIT_ENDINGS if base.endswith(end)), "")


def metric_values(summary: dict | None, prefixed: bool) -> dict[str, float | str]:
    """The summary's numbers as columns: every number or list of numbers of every phase
    (lists one column per element, name[i]), fish mass and simulated time; and the words
    that say what a number is (`*_basis`: cost_of_transport's electrical or mechanical)."""
    out: dict[str, float | str] = {}
    if not summary:
        return out
    for key in ("simulated_time", "fish_mass"):
        if isinstance(summary.get(key), (int, float)):
            out[key] = float(summary[key])
    for i, ph in enumerate(summary.get("phases", [])):
        pre = f"p{i}." if prefixed else ""
        for k, v in ph.items():
            if isinstance(v, bool):
                out[pre + k] = float(v)
            elif isinstance(v, (int, float)):
                out[pre + k] = float(v)
            elif isinstance(v, str) and k.endswith("_basis"):
                out[pre + k] = v
            elif isinstance(v, list) and v and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
                for j, x in enumerate(v):
                    out[f"{pre}{k}[{j}]"] = float(x)
    return out


def header(name: str, unit: str) -> str:
    return f"{name} [{unit}]" if unit else name


class RecordLog:
    """points.jsonl: one JSON line per finished point.  A line is whole or not there: each is
    written with one write() and flushed, a torn last line (the process killed mid-write) is
    cut off when the log is opened again, and a line that does not parse is ignored (its
    point runs again).  Synced to disk at most every `sync_every` seconds and on close, so
    a point costs the parent a write, not a disk sync (a synced file per point took about
    5 ms here, a quarter of a 3 s point; BENCHMARKS.md)."""

    def __init__(self, path: Path, sync_every: float = 1.0):
        self.path, self.sync_every = path, sync_every
        self._f = None
        self._synced = time.monotonic()

    def read(self) -> list[dict]:
        if not self.path.is_file():
            return []
        out = []
        for line in self.path.read_bytes().split(b"\n"):
            try:
                rec = json.loads(line)
            except ValueError:
                continue
            if isinstance(rec, dict) and "id" in rec:
                out.append(rec)
        return out

    def open(self) -> None:
        self._f = open(self.path, "ab+")
        self._f.seek(0, os.SEEK_END)
        size = self._f.tell()
        if size:
            self._f.seek(max(0, size - 1))
            if self._f.read(1) != b"\n":  # a torn last line: cut back to the last whole one
                self._f.seek(0)
                data = self._f.read()
                self._f.truncate(data.rfind(b"\n") + 1)
        self._f.seek(0, os.SEEK_END)

    def append(self, rec: dict) -> None:
        self._f.write((json.dumps(rec) + "\n").encode())
        self._f.flush()
        if time.monotonic() - self._synced >= self.sync_every:
            os.fsync(self._f.fileno())
            self._synced = time.monotonic()

    def close(self) -> None:
        if self._f is not None:
            self._f.flush()
            os.fsync(self._f.fileno())
            self._f.close()
            self._f = None


class SweepRun:
    """One sweep into its output folder."""

    def __init__(self, sweep: Sweep, out: Path, executor: Executor | Workers, points_per_job: int = 1):
        self.sweep, self.out, self.executor, self.points_per_job = sweep, out, executor, points_per_job
        self.points_dir = out / "points"
        self.log = RecordLog(out / "points.jsonl")
        self.records: dict[str, dict] = {}

    def load_records(self) -> None:
        """Records a previous run left (the last one of each point counts: complete ones are
        skipped, others run again)."""
        ids = {p.id for p in self.sweep.points}
        for rec in self.log.read():
            if rec["id"] in ids:
                self.records[rec["id"]] = rec

    def todo(self) -> list:
        return [p for p in self.sweep.points if self.records.get(p.id, {}).get("status") != "complete"]

    def job(self, p) -> PointJob:
        return PointJob(p.id, p.doc, f"{self.sweep.source}: point {p.index} of {self.sweep.base_path}",
                        str(self.sweep.base_path.parent),
                        str((self.points_dir / p.id).resolve()) if self.sweep.trace else None)

    def record(self, p, result: dict | None, error: str | None, tb: str | None) -> dict:
        summary = (result or {}).get("summary")
        rec = {"id": p.id, "index": p.index, "values": p.values,
               "status": result["status"] if result else "failed",
               "error": result.get("error") if result else error, "traceback": tb,
               "wall_time": (summary or {}).get("wall_time"), "summary": summary}
        self.log.append(rec)
        self.records[p.id] = rec
        return rec

    def run(self, on_done: Callable[[dict], None] | None = None, sigint: SigintGuard | None = None) -> str:
        todo = self.todo()
        if self.sweep.trace:
            self.points_dir.mkdir(parents=True, exist_ok=True)
        self.log.open()
        try:
            k = self.points_per_job
            groups = [todo[i:i + k] for i in range(0, len(todo), k)]
            fn, jobs = (run_point, [self.job(p) for p in todo]) if k == 1 else \
                (run_points, [[self.job(p) for p in g] for g in groups])
            running = self.executor.run(fn, jobs, sigint) if isinstance(self.executor, Workers) \
                else run_jobs(fn, jobs, self.executor, sigint)
            for done in running:
                if k == 1:
                    outcomes = [(todo[done.index], done.result, done.error, done.traceback)]
                elif done.ok:
                    outcomes = [(p, o.get("result"), o.get("error"), o.get("traceback"))
                                for p, o in zip(groups[done.index], done.result)]
                else:  # the whole job failed (its worker died): each of its points did
                    outcomes = [(p, None, done.error, done.traceback) for p in groups[done.index]]
                for p, result, error, tb in outcomes:
                    rec = self.record(p, result, error, tb)
                    if on_done is not None:
                        on_done(rec)
        except KeyboardInterrupt:
            return "interrupted"
        finally:
            self.log.close()
        return "complete"

    def table_rows(self) -> tuple[list[str], list[list[Any]]]:
        recs = [self.records[p.id] for p in self.sweep.points if p.id in self.records]
        prefixed = any(len((r.get("summary") or {}).get("phases", [])) > 1 for r in recs)
        metrics: dict[str, None] = {}
        values = []
        for r in recs:
            m = metric_values(r.get("summary"), prefixed)
            values.append(m)
            metrics.update(dict.fromkeys(m))
        axes = self.sweep.axes
        cols = (["point", "id"] + [header(a.name, a.unit) for a in axes] + ["status", "error"]
                + [header(k, metric_unit(k)) for k in metrics] + [header("wall_time", "s")])
        rows = []
        for r, m in zip(recs, values):
            rows.append([r["index"], r["id"]] + [_cell(r["values"].get(a.name)) for a in axes]
                        + [r["status"], (r.get("error") or "").replace("\n", " ")]
                        + [m.get(k, "") for k in metrics] + [r.get("wall_time") if r.get("wall_time") is not None else ""])
        return cols, rows

    def write_table(self, table: tuple[list[str], list[list[Any]]] | None = None) -> Path:
        return write_csv(self.out / "table.csv", *(table or self.table_rows()))


def _cell(v: Any) -> Any:
    return json.dumps(v) if isinstance(v, (list, dict)) else v


#: the keys of a scenario that change what its system records (its signals)
SYSTEM_KEYS = ("fmus", "system", "servo", "configuration")


def check_memory_budget(sw: Sweep, keep: bool = False) -> None:
    """InputError before any point runs if a point would record more than a run's budget of
    signals (scenario.schema.run_budget_problem; the steps were checked as the sweep file was
    loaded): counted for the points that swim the first point's system (built for it here),
    the others when they run.  `keep` (the points run in this process): that system is kept
    as this process's worker resource, which the first point reuses (`run_point`)."""
    from ...cosim.fish import DEFAULT_COMM_STEP, PikeSystem
    from ...errors import InputError
    from ...scenario.schema import run_budget_problem
    base_doc = sw.points[0].doc if sw.points else {}
    same = [p for p in sw.points if all(p.doc.get(k) == base_doc.get(k) for k in SYSTEM_KEYS)]
    longest = max(same, key=lambda p: p.doc["duration"] / p.doc.get("comm_step", DEFAULT_COMM_STEP), default=None)
    if longest is None:
        return
    duration, h = longest.doc["duration"], longest.doc.get("comm_step", DEFAULT_COMM_STEP)
    if run_budget_problem(duration, h) is not None:
        return  # (refused when the sweep file was loaded)
    from ...scenario import parse_scenario
    first = parse_scenario(sw.points[0].doc, sw.source, sw.base_path.parent)
    if keep:  # (the key run_point looks it up by)
        from ..execution.worker_process import worker_resource
        from ..single_run.reuse import system_key
        build = lambda: PikeSystem(**first.system_arguments())  # noqa: E731
        signals = len(worker_resource(("PikeSystem",) + system_key(first), build).master.signals)
    else:
        with PikeSystem(**first.system_arguments()) as system:
            signals = len(system.master.signals)
    problem = run_budget_problem(duration, h, signals)
    if problem:
        raise InputError(f"{sw.source}: point {longest.index} ({', '.join(f'{k} = {v!r}' for k, v in longest.values.items())}): "
                         f"duration = {duration:g}: expected {problem}")


def run_sweep(sweep: Sweep | str | Path, out_dir: str | Path, executor: Executor | Workers = Executor(),
              plots: bool = True, progress: bool = False, points_per_job: int = 1) -> dict:
    """Run (or resume) `sweep` into `out_dir` on `executor` (or on the open `Workers` of a
    caller running several sweeps); returns sweep.json's content.  Bad input (the
    sweep file, a point's scenario, the output folder) raises before any point runs;
    Ctrl-C returns with status "interrupted" after writing what is finished (the caller
    decides the exit status).  `points_per_job`: points run as one job (fewer, larger jobs
    for many small points on a cluster: the driver's cost per job is shared; docs/ray.md)."""
    sw = sweep if isinstance(sweep, Sweep) else load_sweep(sweep)
    check_memory_budget(sw, keep=isinstance(executor, Executor) and executor.kind == "serial")
    out = Path(out_dir)
    plot_names = ()
    if plots:
        from ...figures.sweep_plots import plot_names as names
        plot_names = names(sw)
    with SigintGuard() as sigint, OutputFolder(out, SWEEP_OUTPUTS + tuple(plot_names)):
        runner = SweepRun(sw, out, executor, points_per_job)
        runner.load_records()
        skipped = len(sw.points) - len(runner.todo())
        wall0 = time.perf_counter()
        state = {"status": "running", "error": None, "backend": executor.describe(), "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                 "settings": sw.settings(), "points": len(sw.points), "skipped": skipped, "points_per_job": points_per_job,
                 "note": "'running' after the sweep's process is gone means it was killed; points.jsonl holds what finished"}
        write_json(out / "sweep.json", state)
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=len(sw.points), initial=skipped, unit="point", desc=sw.name)
        try:
            status = runner.run(on_done=(lambda rec: bar.update(1)) if bar is not None else None, sigint=sigint)
        finally:
            if bar is not None:
                bar.close()
        with sigint.interruptible(10 ** 9):  # the outputs are written whatever comes
            cols, rows = runner.table_rows()  # (once: the table, the plots and sweep.json's columns)
            files = [runner.write_table((cols, rows))]
            if plots:
                from ...figures import plot_worker
                from ...figures.sweep_plots import write_sweep_plots
                files += plot_worker.draw_all([(write_sweep_plots, (sw, cols, rows, out))])[0]  # (the prestarted worker's)
            recs = [runner.records[p.id] for p in sw.points if p.id in runner.records]
            state.update(status=status, wall_time=time.perf_counter() - wall0,
                         complete=sum(r["status"] == "complete" for r in recs),
                         failed=sum(r["status"] != "complete" for r in recs),
                         pending=len(sw.points) - len(recs),
                         columns=[{"column": c} for c in cols], files=[f.name for f in files],
                         failures=[{"point": r["index"], "id": r["id"], "error": r["error"]} for r in recs
                                   if r["status"] != "complete"][:20])
            write_json(out / "sweep.json", state)
        return state
