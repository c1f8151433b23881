"""The verbs that run many jobs on local workers or Ray and resume: sweep and tune."""
from __future__ import annotations

from pathlib import Path

from ..errors import report_error
from .arguments import add_execution_arguments, worker_count


def executor_from(args):
    """--workers N / --ray [ADDRESS] as an execution.Executor (Ray checked to be installed)."""
    from ..experiments.execution.executor import executor_for
    return executor_for(args.workers, args.ray)


def _sweep(args) -> int:
    from ..experiments.batch.sweep import run_sweep
    from ..experiments.batch.sweep_file import load_sweep
    sw = load_sweep(args.sweep)  # every point checked before anything runs
    executor = executor_from(args)
    out = args.out or f"out/sweep_{Path(args.sweep).stem}"
    if not args.quiet:
        print(f"{sw.name}: {len(sw.points)} points on {executor.describe()} into {out}")
    state = run_sweep(sw, out, executor, plots=not args.no_plots, progress=not args.quiet,
                      points_per_job=args.points_per_job)
    print(f"{state['complete']} complete, {state['failed']} failed, {state['pending']} not run"
          + (f" ({state['skipped']} done before)" if state["skipped"] else "") + f"; wrote {Path(out) / 'table.csv'}")
    return _batch_end("sweep", state, "point", Path(out) / "points.jsonl")


def _tune(args) -> int:
    import json
    from ..experiments.batch.tune import run_tune
    from ..experiments.batch.tune_file import load_tune
    spec = load_tune(args.tune)  # the whole file checked before any trial runs
    executor = executor_from(args)
    out = args.out or f"out/tune_{Path(args.tune).stem}"
    if not args.quiet:
        print(f"{spec.name}: {spec.trials} trials of DQN ({', '.join(p.describe() for p in spec.params)}), "
              f"{len(spec.seeds)} seed(s) each, on {executor.describe()} into {out}")
    state = run_tune(spec, out, executor, progress=not args.quiet)
    print(f"{state['complete']} complete, {state['failed']} failed, {state['pending']} not run"
          + (f" ({state['reused']} done before)" if state["reused"] else "") + f"; wrote {Path(out) / 'trials.csv'}")
    best = state["best"]
    if best is not None:
        unit = "" if spec.objective_unit == "1" else f" {spec.objective_unit}"
        print(f"best: trial {best['trial']}, {spec.objective} {best['value']:.4g}{unit} (steady, mean "
              f"over the seeds), {json.dumps(best['params'])}; wrote {Path(out) / 'best_config.json'}")
    return _batch_end("tune", state, "trial", Path(out) / "trials.jsonl")


def _batch_end(verb: str, state: dict, what: str, records: Path) -> int:
    """The end of a sweep or a tune (many jobs, some may fail): the first five failures, the
    resume hint after Ctrl-C, the exit status (130 interrupted, 1 with failures, else 0)."""
    for f in state["failures"][:5]:
        print(f"  {what} {f[what]} failed: {f['error']}")
    if state["status"] == "interrupted":
        report_error(f"robofish {verb}: interrupted; {records} keeps the finished {what}s, run the same command "
                     "again to resume")
        return 130
    return 1 if state["failed"] else 0


def add_parsers(sub) -> None:
    """sweep and tune, in `robofish --help`'s order."""
    p = sub.add_parser("sweep", help="run every point of a sweep file (axes over scenario keys) on local workers "
                                     "or Ray: table.csv, plots; a rerun resumes")
    p.add_argument("sweep", help="sweep file (TOML), e.g. scenarios/sweeps/frequency_amplitude.toml")
    p.add_argument("--out", default=None, help="output folder (default: out/sweep_<file>); rerun into it to resume")
    add_execution_arguments(p)
    p.add_argument("--points-per-job", type=worker_count, default=1, metavar="K",
                   help="run K points per job (many small points on a cluster; docs/ray.md)")
    p.add_argument("--no-plots", action="store_true", help="the table only")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_sweep)

    p = sub.add_parser("tune", help="hyperparameter search for DQN (Optuna) over a tune file's ranges, trials on "
                                    "local workers or Ray: trials.csv, best_config.json; a rerun resumes")
    p.add_argument("tune", help="tune file (TOML), e.g. scenarios/tune/dqn_lr_gamma.toml")
    p.add_argument("--out", default=None, help="output folder (default: out/tune_<file>); rerun into it to resume")
    add_execution_arguments(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_tune)
