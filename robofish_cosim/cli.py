"""The `robofish` command: one verb per job."""
from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from .errors import report_error


def _lazy(module: str, function: str):
    """A verb implemented by `robofish_cosim.<module>.<function>(args)`, imported when used
    (torch and matplotlib stay out of `robofish build`)."""
    def verb(args) -> int:
        import importlib
        return getattr(importlib.import_module(f".{module}", __package__), function)(args)
    return verb


def _build(args) -> int:
    import fmu_build
    argv = list(args.models) + (["--sanitize"] if args.sanitize else []) + ["--out", str(args.out)]
    return fmu_build.main(argv)


def _plot(args) -> int:
    if args.what == "cpg":
        from .experiments.cpg_tools.paper_figures import write_cpg_figures
        for p in write_cpg_figures(Path(args.out)):
            print(f"wrote {p}")
        return 0
    if args.what == "swim":
        from .figures.swim import write_swim_figures
        for p in write_swim_figures(Path(args.out)):
            print(f"wrote {p}")
        return 0
    return 2


def _cpg(args) -> int:
    if args.action == "fit-cf":
        from .experiments.cpg_tools.cf_fit import main as fit_main
        return fit_main(args)
    return 2


def _trace(args) -> int:
    from .io import trace
    if args.action == "info":
        print(trace.info(args.file))
        return 0
    if args.action == "csv":
        if not args.topic:
            from .errors import InputError
            raise InputError(f"--topic is required (one of {', '.join(trace.signal_topics())})")
        if args.out:
            from .outputs import atomic_path
            with atomic_path(args.out) as tmp, open(tmp, "w", newline="") as f:
                n = trace.to_csv(args.file, args.topic, f)
            print(f"wrote {n} rows to {args.out}")
        else:
            trace.to_csv(args.file, args.topic)
        return 0
    from .figures.run_plots import plot_trace
    for p in plot_trace(args.file, args.out or Path(args.file).parent, note=print):
        print(f"wrote {p}")
    return 0


def _animate(args) -> int:
    from .figures.animate import animate_trace, ffmpeg_available
    out = Path(args.out) if args.out else Path(args.file).parent / ("animation.mp4" if ffmpeg_available()
                                                                     else "animation.gif")
    written = animate_trace(args.file, out, fps=args.fps, speed=args.speed, start=args.start, end=args.end,
                            view=args.view, note=print)
    if written != out:
        print(f"ffmpeg is not installed: a GIF instead of {out.name}")
    print(f"wrote {written}")
    return 0


def _export_ssp(args) -> int:
    from .cosim.fish import DEFAULT_COMM_STEP
    from .errors import InputError
    from .io.ssp import export_ssp
    if Path(args.out).is_dir():
        raise InputError(f"{args.out}: expected the name of the .ssp file to write, but it is a folder")
    kw = {}
    if args.scenario:
        from .scenario import load_scenario
        sc = load_scenario(args.scenario)
        from .cosim.system import PIKE_NCPG
        if sc.system.names != PIKE_NCPG.names or set(sc.system.connections) != set(PIKE_NCPG.connections):
            raise InputError(f"{args.scenario}: [system] couples {', '.join(sc.system.names)}: expected the pike "
                             "and N-CPG system alone (the SSP export writes that system only)")
        kw = dict(pike_fmu=sc.fmus["pike"], ncpg_fmu=sc.fmus["ncpg"], pike_parameters=sc.parameters["pike"],
                  ncpg_parameters=sc.parameters["ncpg"], cpg=sc.cpg, duration=sc.duration)
    print(f"wrote {export_ssp(args.out, **kw)} (default communication step {DEFAULT_COMM_STEP} s)")
    return 0


def _progress_bar(name: str, duration: float, quiet: bool):
    """A tqdm bar over simulated seconds for `run_scenario(on_period=...)`; None when quiet."""
    if quiet:
        return None
    from tqdm import tqdm
    return tqdm(total=round(duration, 6), unit="s", desc=name,
                bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s sim [{elapsed}<{remaining}]")


def _swim_verb(args, start):
    """`run` and `adapt`: a scenario swum with a progress bar; `start(on_period)` runs it."""
    from .experiments.single_run.run import check_duration
    from .scenario import load_scenario
    sc = load_scenario(args.scenario)
    duration = getattr(args, "duration", None)
    if duration is not None:  # refused before a progress bar is drawn
        check_duration(duration, sc.comm_step)
    bar = _progress_bar(sc.name, duration if duration is not None else sc.duration, args.quiet)
    try:
        res = start(sc, None if bar is None else lambda t: bar.update(round(t, 6) - bar.n))
    except BaseException:
        if bar is not None:  # erased, so that the error line stands alone
            bar.leave = False
        raise
    finally:
        if bar is not None:
            bar.close()
    for p in res.files:
        print(f"wrote {p}")
    if "end" in res.summary:  # an FMU ended the run early (fmi2Discard)
        print(f"stopped at t = {res.summary['end']['time']:g} s: {res.summary['end']['message']}")
    heading = float(sc.parameters.get("pike", {}).get("psi0", 0.0))
    phases = res.summary["phases"]
    if phases:
        print("  (drift: mean ground velocity across the initial heading, + to its left)")
    for ph in phases:
        vx, vy = ph.get("mean_ground_velocity", (float("nan"), float("nan")))
        drift = -vx * math.sin(heading) + vy * math.cos(heading)
        print(f"  {ph['start']:6.1f}-{ph['end']:6.1f} s  {ph['label']:<28} u = {ph.get('mean_forward_speed', float('nan')):.3f} m/s"
              f"  v range = {ph.get('lateral_velocity_range', float('nan')):.3f} m/s  drift = {drift:+.3f} m/s"
              f"  net speed = {ph.get('net_speed', float('nan')):.3f} m/s  P = {ph.get('mean_power', float('nan')):.3f} W"
              + (f"  P_el = {ph['mean_electrical_power']:.3f} W" if "mean_electrical_power" in ph else ""))
    for w in res.summary.get("warnings", []):
        count = w.get("count", 1)
        print(f"warning: {w['source']}: {w['message']}" + (f" [{w['category']}]" if w.get("category") else "")
              + (f" ({count} times)" if count > 1 else ""))
    return res


def _run(args) -> int:
    from .experiments.single_run.run import run_scenario
    _swim_verb(args, lambda sc, on_period: run_scenario(
        sc, args.out or f"out/{Path(args.scenario).stem}", args.duration, trace=not args.no_trace,
        on_period=on_period))
    return 0


def _adapt(args) -> int:
    from .experiments.adaptation.adapt import adapt
    res = _swim_verb(args, lambda sc, on_period: adapt(
        sc, args.agent, args.out or f"out/adapt_{Path(args.scenario).stem}", args.seed, args.every, args.start,
        on_period=on_period))
    ctl = res.controller
    best = ctl.record.best_params()
    print(f"{len(ctl.decisions)} decisions, {ctl.agent.online_updates} online updates, "
          f"{sum(d['reverted'] for d in ctl.decisions)} reverts to best")
    if best:
        from .experiments.optimisation.steady import format_deg as deg
        print(f"best at the end: A = {deg(best['amplitudes_deg'])} deg, lags = {deg(best['phase_lags_deg'])} deg, "
              f"reward {best['reward']:.2f}")
    return 0


def _export_firmware(args) -> int:
    from .experiments.export.firmware import export_firmware
    for p in export_firmware(args.agent, args.out, online_learning=not args.frozen, seed=args.seed,
                             start=args.start, joint_speed_limit=args.joint_speed_limit):
        print(f"wrote {p}")
    return 0


def executor_from(args):
    """--workers N / --ray [ADDRESS] as an execution.Executor (Ray checked to be installed)."""
    from .experiments.batch.execution import executor_for
    return executor_for(args.workers, args.ray)


def _workers(value: str) -> int:
    """--workers N, --points-per-job K: a whole number >= 1."""
    try:
        n = int(value)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"{value!r}: expected a whole number >= 1")
    return n


def _seed(value: str) -> int:
    """--seed S: a whole number in [0, 2**32 - 1] (numpy, torch and the firmware's sampler take it)."""
    try:
        n = int(value)
    except ValueError:
        n = -1
    if not 0 <= n <= 2 ** 32 - 1:
        raise argparse.ArgumentTypeError(f"{value!r}: expected a whole number in [0, {2 ** 32 - 1}]")
    return n


def _execution_arguments(p: argparse.ArgumentParser, default_workers: str = "the CPUs this process may use") -> None:
    p.add_argument("--workers", type=_workers, default=None,
                   help=f"worker processes (default: {default_workers}); with --ray: the CPUs of the local Ray")
    p.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="run on Ray: a local Ray started for the run, or a running cluster's address "
                        "('auto', 'host:6379'); needs the ray extra (docs/ray.md)")


def _sweep(args) -> int:
    from .experiments.batch.sweep import run_sweep
    from .experiments.batch.sweep_file import load_sweep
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
    from .experiments.batch.tune import run_tune
    from .experiments.batch.tune_file import load_tune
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


def _agent_arguments(p: argparse.ArgumentParser) -> None:
    """SCENARIO --agent AGENT [--seed S] of `adapt` and `compare`."""
    p.add_argument("scenario", help="scenario file (TOML), e.g. scenarios/adapt_actuator_fault.toml")
    p.add_argument("--agent", required=True, help="agent.pt of `robofish train` (with best_params.json next to it)")
    p.add_argument("--seed", type=_seed, default=0, help="seeds the online replay sampling")


class _Parser(argparse.ArgumentParser):
    """argparse's parser, whose refusal of a flag is one line on stderr (not the usage
    and then the error), status 2, as the error boundary's."""

    def error(self, message: str):
        report_error(f"{self.prog}: {message} (`{self.prog} --help` lists the arguments)")
        self.exit(2)


def _configuration_arguments(p: argparse.ArgumentParser) -> None:
    """--configuration, --protocol, --reward of `train` and `optimize`."""
    p.add_argument("--configuration", default=None, choices=["bounded", "paper"],
                   help="model configuration without --scenario (default: bounded, as `robofish run`: "
                        "literature-bounded pike, unsteady fin, standard servos, RoboFish/PikeNCPG-bounded-v0; "
                        "paper: the paper reproduction, kinematic joints, RoboFish/PikeNCPG-paper-v0)")
    p.add_argument("--protocol", default=None, choices=["robot", "paper"],
                   help="between episodes and evaluations: robot (the default but for configuration paper: "
                        "only the CPG parameters are reset, the body, water and windings swim on) or paper "
                        "(a snapshot of the whole co-simulation is restored, heat included)")
    p.add_argument("--reward", default=None, choices=["sustained", "paper", "net_speed", "net_speed_yaw",
                                                      "net_speed_power"],
                   help="the env's reward (task/objective.py REWARDS; default: sustained, eq. 14 on the net "
                        "speed minus the servos' thermal and saturation penalties; paper (eq. 14) for "
                        "configuration paper)")


def build_parser() -> argparse.ArgumentParser:
    from .experiments.adaptation.compare import DEFAULT_FINAL_PERIODS, DEFAULT_FRACTION
    from .cosim.servo_system import PRESET_NAMES
    from .paths import FMU_DIR
    ap = _Parser(prog="robofish", description=__doc__)
    sub = ap.add_subparsers(dest="verb", required=True)

    p = sub.add_parser("build", help="compile the FMUs into fmus/ (build_fmus.py)")
    p.add_argument("models", nargs="*", help="model names (default: all)")
    p.add_argument("--sanitize", action="store_true", help="ASan + UBSan build into fmus/sanitize/")
    p.add_argument("--out", type=Path, default=FMU_DIR)
    p.set_defaults(func=_build)

    p = sub.add_parser("plot", help="write figures: cpg (paper Fig. 3-5), swim (trajectory, speeds)")
    p.add_argument("what", choices=["cpg", "swim"])
    p.add_argument("--out", default="out/figures", help="output folder")
    p.set_defaults(func=_plot)

    p = sub.add_parser("cpg", help="N-CPG tools: fit-cf fits the constraint function CF(omega) of eq. 9")
    p.add_argument("action", choices=["fit-cf"])
    p.add_argument("--out", default=None, help="folder for the fit's figure")
    p.set_defaults(func=_cpg)

    p = sub.add_parser("calibrate", help="fit the pike's ct and fin_cd90 to the paper's 0.30 m/s and 0.24 m/s")
    p.add_argument("--write", action="store_true", help="make the fitted values the Pike FMU's defaults and rebuild it "
                   "(configuration paper only)")
    p.add_argument("--configuration", default="paper", choices=["paper", "bounded"],
                   help="paper: kinematic joints, wide bounds (default); bounded: standard servo, unsteady fin, "
                        "literature bounds (cosim/configurations.py)")
    p.set_defaults(func=_lazy("experiments.optimisation.calibration", "main"))

    p = sub.add_parser("train", help="optimise the N-CPG with DQN: agent.pt, best_params.json, training.csv, figures")
    p.add_argument("--episodes", type=int, default=None,
                   help="episodes of at most 30 actions (default: DQNConfig.episodes, the paper's)")
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--out", default="out/train", help="output folder")
    p.add_argument("--scenario", default=None, help="train in a scenario (disturbances, parameter overrides)")
    _configuration_arguments(p)
    p.add_argument("--rest", type=float, default=None, metavar="SECONDS",
                   help="protocol robot: seconds of rest before each episode after the first (the servos cool; "
                        "counted in the experiment's time)")
    p.add_argument("--seeds", default=None, metavar="SEEDS",
                   help="train once per seed (0-31, 0,3,7) into OUT/seed<S>/ on local workers or Ray; OUT/seeds.csv")
    p.add_argument("--hyperparameters", default=None, metavar="FILE",
                   help="DQNConfig fields from a JSON file: `robofish tune`'s best_config.json, or an object of "
                        "fields (--episodes and --seed win over the file's)")
    _execution_arguments(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_lazy("experiments.optimisation.train", "train_command"))

    p = sub.add_parser("optimize", help="optimise the N-CPG with PSO, CMA-ES or TPE on the env's objective")
    p.add_argument("--method", default="pso", choices=["pso", "cmaes", "tpe"],
                   help="pso (default; the paper's comparator), cmaes (CMA-ES, the cma package) or tpe (Bayesian "
                        "optimisation with Optuna's TPE, the tune extra)")
    p.add_argument("--budget", type=int, default=None,
                   help="objective evaluations, each as many periods as an env step (default: a DQN run's env steps)")
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--out", default=None, help="output folder (default: out/<method>)")
    p.add_argument("--scenario", default=None)
    _configuration_arguments(p)
    _execution_arguments(p, default_workers="1: evaluate the swarm in this process")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_lazy("experiments.optimisation.optimize", "optimize_command"))

    p = sub.add_parser("run", help="co-simulate a scenario file: trace.mcap, summary.json, plots")
    p.add_argument("scenario", help="scenario file (TOML), e.g. scenarios/calm.toml")
    p.add_argument("--out", default=None, help="output folder (default: out/<scenario>)")
    p.add_argument("--duration", type=float, default=None, help="simulated time (s), overrides the file")
    p.add_argument("--no-trace", action="store_true", help="do not write trace.mcap")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_run)

    p = sub.add_parser("adapt", help="one continuous swim of a scenario with a trained agent learning online "
                                     "(exploration off): trace, adapted agent, best parameters")
    _agent_arguments(p)
    p.add_argument("--out", default=None, help="output folder (default: out/adapt_<scenario>)")
    p.add_argument("--every", type=int, default=None, help="periods per decision (default: the scenario's, or 3)")
    p.add_argument("--start", choices=["optimised", "scenario"], default=None,
                   help="start from the agent's best_params.json (default) or the scenario's [cpg]")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_adapt)

    p = sub.add_parser("compare", help="fixed initial / fixed optimised / frozen agent / online agent on one "
                                       "scenario and seed: table per disturbance phase and a plot")
    _agent_arguments(p)
    p.add_argument("--fraction", type=float, default=DEFAULT_FRACTION,
                   help="recovery: fraction of the pre-disturbance reward to reach (default %(default)s)")
    p.add_argument("--final-periods", type=int, default=DEFAULT_FINAL_PERIODS,
                   help="periods of the final row (default %(default)s)")
    p.add_argument("--out", default=None, help="folder for comparison.json / .png (default: out/compare_<scenario>)")
    p.set_defaults(func=_lazy("experiments.adaptation.compare", "main"))

    p = sub.add_parser("sweep", help="run every point of a sweep file (axes over scenario keys) on local workers "
                                     "or Ray: table.csv, plots; a rerun resumes")
    p.add_argument("sweep", help="sweep file (TOML), e.g. scenarios/sweeps/frequency_amplitude.toml")
    p.add_argument("--out", default=None, help="output folder (default: out/sweep_<file>); rerun into it to resume")
    _execution_arguments(p)
    p.add_argument("--points-per-job", type=_workers, default=1, metavar="K",
                   help="run K points per job (many small points on a cluster; docs/ray.md)")
    p.add_argument("--no-plots", action="store_true", help="the table only")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_sweep)

    p = sub.add_parser("tune", help="hyperparameter search for DQN (Optuna) over a tune file's ranges, trials on "
                                    "local workers or Ray: trials.csv, best_config.json; a rerun resumes")
    p.add_argument("tune", help="tune file (TOML), e.g. scenarios/tune/dqn_lr_gamma.toml")
    p.add_argument("--out", default=None, help="output folder (default: out/tune_<file>); rerun into it to resume")
    _execution_arguments(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_tune)

    p = sub.add_parser("identify", help="identify a servo: fit Servo.fmu's parameters to a bench log of one servo "
                                        "(docs/servo_identification.md): servo_table.toml, identification.json")
    p.add_argument("action", choices=["servo"])
    p.add_argument("log", nargs="?", default=None, help="the bench log (CSV: time [s], command [rad], angle [rad], "
                                                        "current [A] or torque [N.m], optional temperature [degC])")
    p.add_argument("--bench", type=Path, default=None, help="the bench file (TOML): load inertia, spring, datasheet "
                                                            "figures, torque constant, thermal reference")
    p.add_argument("--out", default="out/identify_servo", help="output folder (default: %(default)s)")
    p.add_argument("--simulate", action="store_true", help="simulate the bench protocol with Servo.fmu first "
                                                           "(bench_log.csv, bench.toml) and fit that: plan a protocol")
    p.add_argument("--preset", default="standard", choices=list(PRESET_NAMES),
                   help="--simulate: the servo to simulate (default: %(default)s)")
    p.add_argument("--thermal-time-constant", type=float, default=None, metavar="S",
                   help="--simulate: the simulated servo's thermal time constant (s; default the preset's), short "
                        "to keep the hot phase short")
    p.add_argument("--seed", type=int, default=0, help="--simulate: seeds the sensor noise")
    p.set_defaults(func=_lazy("experiments.servo_identification.identify", "main"))

    p = sub.add_parser("trace", help="MCAP traces: info, csv (one topic), plot")
    p.add_argument("action", choices=["info", "csv", "plot"])
    p.add_argument("file", help="trace.mcap")
    p.add_argument("--topic", default=None, help="csv: the topic, e.g. /head/state")
    p.add_argument("--out", default=None, help="csv: output file (default stdout); plot: folder")
    p.set_defaults(func=_trace)

    p = sub.add_parser("animate", help="an MP4 (with ffmpeg) or GIF of a trace: the fish from above, its path, "
                                        "the current")
    p.add_argument("file", help="trace.mcap (or a killed run's trace.mcap.part)")
    p.add_argument("--out", default=None, help="the .mp4 or .gif to write (default: animation.mp4, or "
                                               "animation.gif without ffmpeg, beside the trace)")
    p.add_argument("--fps", type=float, default=20.0, help="frames per second of video (default %(default)s)")
    p.add_argument("--speed", type=float, default=1.0, help="simulated seconds per second of video (default %(default)s)")
    p.add_argument("--start", type=float, default=None, help="from this simulated time (s)")
    p.add_argument("--end", type=float, default=None, help="to this simulated time (s)")
    p.add_argument("--view", type=float, default=2.0, help="width of the view that follows the head (m)")
    p.set_defaults(func=_animate)

    p = sub.add_parser("export-firmware", help="the N-CPG and a trained agent as a C99 library for the robot's "
                                               "microcontroller (docs/firmware.md)")
    p.add_argument("--agent", required=True, help="agent.pt of `robofish train`")
    p.add_argument("--out", default="out/firmware", help="output folder (default: %(default)s)")
    p.add_argument("--seed", type=_seed, default=0, help="seeds the online replay sampling, as `robofish adapt --seed`")
    p.add_argument("--start", choices=["optimised", "initial"], default="optimised",
                   help="start from the agent's best_params.json (default) or the paper's initial parameters")
    p.add_argument("--frozen", action="store_true", help="no online learning on the robot")
    p.add_argument("--joint-speed-limit", type=float, default=None, metavar="RAD_S",
                   help="fastest the joint commands may move, rad/s (default: the standard servo preset's "
                        "no-load speed)")
    p.set_defaults(func=_export_firmware)

    p = sub.add_parser("export-ssp", help="write the NCPG + Pike system as an SSP file (fmpy.ssp.simulate_ssp runs it)")
    p.add_argument("out", help="the .ssp file to write")
    p.add_argument("--scenario", default=None, help="take FMUs, parameters and CPG start values from a scenario")
    p.set_defaults(func=_export_ssp)
    return ap


def _input_error(e: BaseException) -> str | None:
    """The one-line message for an exception that means bad input, a bad input file or an
    unusable output folder / disk; None for anything else (a bug: keep its traceback)."""
    import zipfile
    from .experiments.single_run.controllers import ControllerUnavailable
    from .errors import InputError
    from .cosim.fmu import FMUError
    from .scenario import ScenarioError
    if isinstance(e, (InputError, ScenarioError, ControllerUnavailable, FMUError, zipfile.BadZipFile)):
        msg = str(e)
    elif isinstance(e, OSError):
        msg = _os_error(e)
    elif isinstance(e.__cause__, OSError):  # raised `from` an OSError: the disk or a file is the trouble
        msg = f"{e}: {_os_error(e.__cause__)}"
    else:
        return None
    return " ".join(line.strip() for line in msg.splitlines() if line.strip()) or type(e).__name__


def _os_error(e: OSError) -> str:
    if e.filename is None:
        return str(e)
    where = str(e.filename) + (f" -> {e.filename2}" if e.filename2 is not None else "")
    return f"{where}: {e.strerror or e}"


def main(argv: list[str] | None = None) -> int:
    """Run one verb.  The one error boundary of the command: bad input, a bad input file,
    an unusable output folder or a full disk print one line `robofish VERB: what and
    where` and give status 2; Ctrl-C gives one line and 130; a closed stdout (`| head`)
    ends quietly (as Python's documentation advises for SIGPIPE); anything else is a bug
    and keeps its traceback."""
    args = build_parser().parse_args(argv)
    verb = f"robofish {args.verb}" + (f" {args.action}" if getattr(args, "action", None) else "")
    try:
        rc = args.func(args) or 0
        sys.stdout.flush()  # a closed pipe shows here, inside the boundary
        return rc
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # so that the flush at exit does not fail again
        return 1
    except KeyboardInterrupt as e:
        notes = "; ".join(getattr(e, "__notes__", []))
        report_error(f"{verb}: interrupted" + (f"; {notes}" if notes else ""))
        return 130
    except Exception as e:
        msg = _input_error(e)
        if msg is None:
            raise
        report_error(f"{verb}: {msg}")
        return 2


if __name__ == "__main__":
    sys.exit(main())
