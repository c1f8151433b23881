"""`robofish run SCENARIO`: co-simulate a scenario, write trace.mcap, summary.json, plots.

The run goes one swimming period at a time (so a controller acts once per period, as in
the paper): disturbances and scheduled CPG changes are master hooks between steps, the
recorded rows of each period go to the trace and to the summary.

The output folder belongs to one run at a time (`outputs.OutputFolder`: locked, and
what a previous run left there is moved into `previous/` first).  summary.json is
written at the start with `status` "running" (so a run that is killed leaves
"running", never an earlier run's "complete") and again at the end, last of all, after
the plots: its `status` (complete | stopped | interrupted | failed) and `files` say what
is on disk, and the trace's end record (`run_end`) carries the same status.  "stopped":
an FMU ended the run before its duration with fmi2Discard from doStep (as fmpy's
simulate_fmu stops); `end` in summary.json says which FMU, at which time, and what it
said (fmi2Terminated, fmi2LastSuccessfulTime); everything up to that time is kept.  Every file is
written under a temporary name and renamed when finished (the trace streams into
trace.mcap.part).  If the run raises or is interrupted, the trace is closed properly
with everything computed so far; if writing an output fails, the status says so.

Ctrl-C is taken at the end of the swimming period in progress; a second one stops the
stepping or the controller at once (`interrupts.SigintGuard`).  While the outputs are
being written Ctrl-C waits for them, except that one pressed during the plots skips the
rest of the plots.  `warnings` in summary.json: see `run_warnings`; its other keys: `run_summary`.

A run is four steps, each a method of `_Run`: open the trace, install the schedule
(scheduled CPG changes, disturbances, the controller's start), swim (period by period,
the controller acting after each whole one), finish (plots, the caller's outputs,
summary.json, the trace's end record).
"""
from __future__ import annotations

import json
import math
import os
import platform
import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from ... import __version__
from ...cosim.fish import PikeSystem, Swim
from ...errors import InputError
from ...cosim.body import BodyGeometry
from ...io.disturbance_trace import DisturbanceTrace
from ...io.metric_channels import MetricChannels
from ...io.scene import SceneSpec
from ...io.live import PACE_SECONDS, LiveView
from ...io.trace import TraceWriter
from ...outputs import OutputFolder, StagedFile, write_json
from ...scenario import MAX_DURATION, Scenario, load_scenario
from ...scenario.checks import duration_steps_problem
from ...scenario.schema import run_budget_problem
from .controllers import make_controller
from ..execution.interrupts import SigintGuard
from .run_summary import summary_of, summary_bytes
from .reuse import reuse_system
from .run_warnings import FMUWarnings, scenario_warnings
from .trace_fields import fmpy_version, recorded_fields, typed_fields

RUN_OUTPUTS = ("summary.json", "trace.mcap", "trace.mcap.part", "trajectory.png", "signals.png")


@dataclass
class RunResult:
    out_dir: Path
    status: str
    summary: dict
    files: list[Path] = field(default_factory=list)
    controller: object = None


def check_duration(duration, comm_step: float, flag: str = "--duration") -> float:
    """`duration` as a float, or InputError: it must be finite, > 0, at most MAX_DURATION (as
    in a scenario file) and at least one communication step (a shorter run has no step)."""
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not math.isfinite(duration) \
            or not 0 < duration <= MAX_DURATION:
        raise InputError(f"{flag} {duration!r}: expected a finite number of seconds in (0, {MAX_DURATION:g}]")
    if duration < comm_step * (1 - 1e-9):
        raise InputError(f"{flag} {duration!r}: expected at least one communication step ({comm_step:g} s)")
    if run_budget_problem(duration, comm_step):
        raise InputError(f"{flag} {duration!r}: expected {run_budget_problem(duration, comm_step)}")
    if duration_steps_problem(duration, comm_step):
        raise InputError(f"{flag} {duration!r}: expected {duration_steps_problem(duration, comm_step)}")
    return float(duration)


def run_scenario(scenario: Scenario | str | Path, out_dir: str | Path, duration: float | None = None,
                 trace: bool = True, plots: bool = True, controller=None, metadata: dict | None = None,
                 finish: Callable[[Path], list[Path]] | None = None, outputs: Iterable[str] = (),
                 on_period: Callable[[float], None] | None = None, system: PikeSystem | None = None,
                 live: LiveView | None = None, summary_file: bool = True) -> RunResult:
    """Run `scenario` (or a scenario file) into `out_dir`; see the module docstring.
    `controller`: use this controller object instead of the one the scenario names;
    `metadata`: more trace metadata records (name -> dict); `finish(out_dir)`: after a
    complete run, writes more outputs (returns their paths) before summary.json is
    written; `outputs`: their names (moved away from the folder first, like the run's own);
    `on_period(t)`: called after each swimming period with the simulated time (a progress bar);
    `system`: a PikeSystem built with this scenario's `system_arguments()` to reuse (a worker
    running many points, experiments/execution/executor.py): reset to the scenario's parameters and
    start command, its hooks and FMU messages cleared, not closed; `live`: serve the trace's
    channels there (also with trace=False) and pace the swim to its `realtime` (io/live.py);
    `summary_file=False`: no summary.json (neither the "running" one nor the last), the summary
    only returned (a sweep point whose run folder is not kept: its record holds the summary).
    Bad input (duration, scenario, controller, output folder) raises before anything is written."""
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if duration is not None:
        sc.duration = check_duration(duration, sc.comm_step)
    else:
        check_duration(sc.duration, sc.comm_step, f"{sc.source}: duration =")
    if controller is None:
        controller = make_controller(sc.controller)  # an unavailable controller fails before anything is written
    out = Path(out_dir)
    with SigintGuard() as sigint:
        wall0 = _time.perf_counter()
        own = system is None
        if own:
            system = PikeSystem(**sc.system_arguments())  # a bad FMU file fails before the output folder is touched
        else:
            reuse_system(system, sc)
        try:
            too_much = run_budget_problem(sc.duration, sc.comm_step, len(system.master.signals))
            if too_much:
                where = "--duration" if duration is not None else f"{sc.source}: duration ="
                raise InputError(f"{where} {sc.duration:g}: expected {too_much}")
            if sigint.count:
                raise KeyboardInterrupt
            with OutputFolder(out, RUN_OUTPUTS + tuple(outputs)):
                return _Run(sc, out, system, controller, sigint, wall0, live, summary_file).execute(
                    trace, plots, metadata, finish, on_period)
        finally:
            if own:
                system.close()
            else:
                system.master.clear_hooks()


@dataclass
class _Outcome:
    """The run's status and error, and the exception to raise when the outputs are written."""

    status: str = "complete"
    error: str | None = None
    pending: BaseException | None = None

    def failed(self, what: str, e: BaseException) -> None:
        """Something went wrong after the stepping: a complete run becomes interrupted or failed."""
        if self.status in ("complete", "stopped"):
            if isinstance(e, KeyboardInterrupt):
                self.status, self.error = "interrupted", f"KeyboardInterrupt ({what})"
            else:
                self.status, self.error = "failed", f"{what}: {type(e).__name__}: {e}"
        if self.pending is None:
            self.pending = e


class _Run:
    """One run in its output folder: the system, the controller, the trace, the rows
    computed so far, and the outcome."""

    def __init__(self, sc: Scenario, out: Path, system: PikeSystem, controller, sigint: SigintGuard, wall0: float,
                 live: LiveView | None = None, summary_file: bool = True):
        self.sc, self.out, self.system, self.controller, self.sigint, self.wall0, self.live = \
            sc, out, system, controller, sigint, wall0, live
        self.started = _time.strftime("%Y-%m-%dT%H:%M:%S%z")
        self.summary_file = StagedFile(out / "summary.json") if summary_file else None
        if self.summary_file is not None:
            self._write_running()
        self.warnings = scenario_warnings(sc)
        m = system.master
        self.fmu_warnings = FMUWarnings(m.names, m.fmus)
        self.decisions = getattr(controller, "decision_channel", None)
        self.writer: TraceWriter | None = None
        self.disturbance_trace: DisturbanceTrace | None = None
        self.metric_channels: MetricChannels | None = None
        self.chunks_t: list[np.ndarray] = [np.array([0.0])]
        self.chunks_rows: list[np.ndarray] = [m.signals[None, :].copy()]
        self.outcome = _Outcome()

    def _write_running(self) -> None:
        write_json(self.summary_file.path, {
            "status": "running", "error": None, "pid": os.getpid(), "started": self.started, "scenario": self.sc.name,
            "settings": self.sc.settings(), "files": [], "version": __version__,
            "note": "written when the run started; the run rewrites this file when it ends.  'running' is true "
                    "only while a process holds the lock on .robofish.lock in this folder (robofish_cosim.outputs."
                    "holder); without one, the run was killed"})

    def execute(self, trace: bool, plots: bool, metadata, finish, on_period) -> RunResult:
        try:
            self.fmu_warnings.collect(0.0)
            if trace or self.live is not None:
                self.open_trace(metadata, trace)
            self.install_schedule()
            self.swim(on_period)
        except KeyboardInterrupt as e:
            self.outcome = _Outcome("interrupted", "KeyboardInterrupt", e)
        except BaseException as e:
            self.outcome = _Outcome("failed", f"{type(e).__name__}: {e}", e)
        try:
            summary = self.finish(plots, finish)
        finally:
            if self.writer is not None and not self.writer.closed:  # only if finishing failed before it
                self.writer.close(self.outcome.status, self.outcome.error)
        pending = self.outcome.pending
        if pending is not None:
            if isinstance(pending, KeyboardInterrupt) and self.writer is not None and self.writer.path is not None:
                kept = ([f"{self.out / 'summary.json'} ({self.outcome.status})"] if self.summary_file is not None
                        else []) + [str(self.writer.current_path)]
                pending.add_note(f"{' and '.join(kept)} hold{'s' if len(kept) == 1 else ''} what was computed")
            raise pending
        paths = ([self.out / "summary.json"] if self.summary_file is not None else []) + \
            [self.out / f for f in summary["files"]]
        return RunResult(self.out, self.outcome.status, summary, paths, self.controller)

    def log(self, t: float, source: str, action: str, command=None) -> None:
        if self.writer is not None:
            self.writer.write_event(t, source, action, command)

    # ------------------------------------------------------------------ the four steps

    def open_trace(self, metadata, file: bool = True) -> None:
        sc, m = self.sc, self.system.master
        fmus = {n: {"guid": f.guid, "path": str(f.path), "model": f.model_name} for n, f in zip(m.names, m.fmus)}
        body = BodyGeometry.of_system(self.system)
        scene = SceneSpec.at_rates(body, self.system.comm_step)
        self.writer = TraceWriter(self.out / "trace.mcap" if file else None, m.signal_index,
                                  decimation=sc.decimation, scene=scene, live=self.live,
                                  values=typed_fields(m), strings=m.strings.texts,
                                  recorded=recorded_fields(m, sc.system.record), metadata={
            "scenario": {"name": sc.name, "source": sc.source, "settings": sc.settings(), "toml": sc.text},
            "fmus": {n: json.dumps(v) for n, v in fmus.items()},
            "package": {"name": "robofish-cosim", "version": __version__, "python": platform.python_version(),
                        "fmpy": fmpy_version()},
            "run": {"comm_step": repr(self.system.comm_step), "scheme": sc.scheme,
                    "input_derivatives": str(sc.input_derivatives), "decimation": str(sc.decimation),
                    "duration": repr(sc.duration)}, "body": body.to_metadata(), **(metadata or {})})
        if self.decisions is not None:
            self.writer.add_event_channel(self.decisions)
        self.disturbance_trace = DisturbanceTrace.for_scenario(self.writer, sc, m.step_size, m.start_time)
        self.metric_channels = MetricChannels(self.writer, m.signal_index, body, self.system.fish_mass(),
                                              sc.imu_distance, point_every=scene.every)
        self._trace(np.array([0]), self.chunks_t[0], self.chunks_rows[0])

    def _trace(self, steps: np.ndarray, t: np.ndarray, rows: np.ndarray) -> None:
        """Rows of the steps `steps` into the trace: the signals, the scene, the disturbances."""
        if self.disturbance_trace is not None:
            self.disturbance_trace.feed(steps, t)
        self.writer.write_rows(steps, t, rows)  # (the metric channels take them from the writer)

    def install_schedule(self) -> None:
        """Scheduled CPG changes as one-shot hooks, the disturbances, the controller's start."""
        sc, system = self.sc, self.system
        for ch in sc.schedule:
            k = int(round(ch.time / system.comm_step))

            def apply(_sys=None, ch=ch):
                system.set_cpg(**ch.changes)
                self.log(system.time, "schedule", ", ".join(f"{k} = {v}" for k, v in ch.changes.items()),
                         system.command.as_dict())
            if k == 0:
                apply()
            else:
                system.add_hook(apply, every=0, first=k)
        sc.disturbances.attach(system)
        with self.sigint.interruptible(2):
            self.controller.start(system)
        self.log(0.0, sc.controller.type, "start", system.command.as_dict())

    def swim(self, on_period) -> None:
        """Period by period up to the duration; the controller acts after each whole period."""
        sc, system, m = self.sc, self.system, self.system.master
        h = system.comm_step
        n_total = system.steps_for(sc.duration)
        pacer = None if self.live is None else self.live.pacer()
        if pacer is not None:  # stepped in pieces, each one's rows to the live view before the wait
            pacer.start(system.time)
        while m.step_index < n_total:
            if self.sigint.count:  # Ctrl-C: stop at the end of the period
                raise KeyboardInterrupt
            period_steps = max(1, int(round(1.0 / system.command.frequency / h)))
            n = min(period_steps, n_total - m.step_index)
            k0 = m.step_index
            rows = np.empty((n, len(m.signals)))
            piece = n if pacer is None else max(1, int(round(PACE_SECONDS / h)))
            kept = done = 0  # rows of the period given to _keep, and stepped
            try:
                with self.sigint.interruptible(2):
                    while True:  # once, unless paced
                        done += m.step(min(piece, n - done), record=rows[done:done + piece])
                        if done == n or m.end is not None or pacer is None:
                            break
                        self._keep(k0 + kept, rows[kept:done])
                        kept = done
                        pacer.wait(system.time, stop=lambda: self.sigint.count > 0)
            except BaseException:
                self._keep(k0 + kept, rows[kept:m.step_index - k0])
                raise
            self._keep(k0 + kept, rows[kept:done])
            if m.end is not None:  # an FMU ended the run (fmi2Discard)
                self.fmu_warnings.collect(system.time)
                self.outcome = _Outcome("stopped", m.end.message)
                self.log(system.time, m.end.fmu, f"ended the run: {m.end.message}")
                return
            self.fmu_warnings.collect(system.time)
            if on_period is not None:
                on_period(system.time)
            if n == period_steps and self.metric_channels is not None:
                self.metric_channels.end_period(m.step_index, n, system.command.frequency)
            if n == period_steps:  # a whole period: the controller acts
                with self.sigint.interruptible(2):
                    decision = self.controller.act(system, Swim(self.chunks_t[-1], rows, m.signal_index))
                if decision:
                    self.log(system.time, sc.controller.type, str(decision.get("action", decision)),
                             system.command.as_dict())
                    if self.writer is not None and self.decisions is not None:
                        self.writer.write_message(self.decisions.topic, system.time, decision)

    def finish(self, plots: bool, finish) -> dict:
        """Plots, the caller's outputs (`finish`), summary.json staged, the trace closed with
        the same status, summary.json renamed into place last.  Returns the summary."""
        sc, out, system, sigint, outcome, writer = self.sc, self.out, self.system, self.sigint, self.outcome, \
            self.writer
        files: list[Path] = []
        if writer is not None and not writer.closed:
            try:  # the rows not yet written (the writer's close would, but not say what failed)
                writer.flush()
            except BaseException as e:
                outcome.failed("writing the trace", e)
        t = np.concatenate(self.chunks_t)
        rows = np.concatenate(self.chunks_rows)
        if plots and len(t) > 2:
            try:
                with sigint.interruptible(sigint.count + 1):  # one more Ctrl-C skips the plots
                    from ...figures.phase_marks import phase_marks
                    from ...figures.run_plots import rows_signals, write_run_plots
                    sig, theta_label = rows_signals(rows, system.master.signal_index)
                    write_run_plots(out, t, sig, sc.name, sc.disturbances.phase_boundaries(sc.duration)
                                    + [c.time for c in sc.schedule if c.time > 0], theta_label=theta_label,
                                    marks=phase_marks(sc.settings()))
            except BaseException as e:  # recorded in the status and raised again at the end
                outcome.failed("writing the plots", e)
            files += [p for p in (out / "trajectory.png", out / "signals.png") if p.exists()]
        if finish is not None and outcome.status == "complete":
            try:
                with sigint.interruptible(sigint.count + 1):
                    files += [Path(p) for p in finish(out)]
            except BaseException as e:
                outcome.failed("writing the outputs", e)
        self.fmu_warnings.collect(system.time)
        summary = summary_of(sc, system, t, rows, outcome.status, outcome.error, _time.perf_counter() - self.wall0,
                           self.started, ([writer.path.name] if writer is not None and writer.path is not None else [])
                           + [p.name for p in files],
                           self.warnings + self.fmu_warnings.list())
        if system.master.end is not None:
            summary["end"] = system.master.end.as_dict()

        def stage() -> bool:
            summary.update(status=outcome.status, error=outcome.error)
            if self.summary_file is None:  # (returned only)
                return False
            try:
                self.summary_file.stage(summary_bytes(summary))
                return True
            except OSError as e:  # summary.json keeps what it had ("running")
                outcome.failed("writing summary.json", e)
                summary.update(status=outcome.status, error=outcome.error)
                return False
        staged = stage()
        if writer is not None:
            try:
                writer.close(outcome.status, outcome.error)
            except OSError as e:  # the trace stays as trace.mcap.part, without its end record
                outcome.failed("finishing the trace", e)
                summary["files"] = [writer.part_path.name] + summary["files"][1:]
                if staged:  # (its files, and its status if that changed)
                    staged = stage()
        if staged:
            try:
                self.summary_file.commit()
            except OSError as e:
                outcome.failed("writing summary.json", e)
        return summary

    def _keep(self, k0: int, rows: np.ndarray) -> None:
        """Rows of the steps after step k0: kept for the summary and written to the trace."""
        if len(rows) == 0:
            return
        m = self.system.master
        steps = k0 + 1 + np.arange(len(rows))
        t = m.start_time + steps * m.step_size
        self.chunks_t.append(t)
        self.chunks_rows.append(rows.copy())
        if self.writer is not None:
            self._trace(steps, t, rows)
