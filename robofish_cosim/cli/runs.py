"""The verbs that swim one scenario: run, adapt (a trained agent learning online), compare."""
from __future__ import annotations

import argparse
import contextlib
import math
from pathlib import Path

from .arguments import seed_number


def _progress_bar(name: str, duration: float, quiet: bool):
    """A tqdm bar over simulated seconds for `run_scenario(on_period=...)`; None when quiet."""
    if quiet:
        return None
    from tqdm import tqdm
    return tqdm(total=round(duration, 6), unit="s", desc=name,
                bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s sim [{elapsed}<{remaining}]")


def _swim_verb(args, start):
    """`run` and `adapt`: a scenario swum with a progress bar; `start(on_period)` runs it."""
    from ..experiments.single_run.run import check_duration
    from ..scenario import load_scenario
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


def _live_view(args):
    """The verb's LiveView (io/live.py) with --live, else None; the live flags checked first."""
    from ..errors import InputError
    from ..io.live import DEFAULT_HOST, DEFAULT_PORT, LiveView, check_live_options
    check_live_options(args.realtime, args.live_hold, args.live_port, args.live_host)
    if not args.live:
        given = [f for f, v, default in (("--realtime", args.realtime, None), ("--live-hold", args.live_hold, 0.0),
                                         ("--live-port", args.live_port, DEFAULT_PORT),
                                         ("--live-host", args.live_host, DEFAULT_HOST)) if v != default]
        if given:
            raise InputError(f"{given[0]}: only with --live (the live view it sets)")
        return contextlib.nullcontext()
    return LiveView(args.live_host, args.live_port, args.realtime, args.live_hold)


def _live_arguments(p: argparse.ArgumentParser) -> None:
    """--live and its flags (run, adapt, compare)."""
    from ..io.live import DEFAULT_HOST, DEFAULT_PORT
    g = p.add_argument_group("live view", "the run's channels served to Foxglove / Lichtblick while it swims "
                                          "(docs/foxglove.md, 'Live view')")
    g.add_argument("--live", action="store_true", help="serve the trace's channels over the Foxglove WebSocket "
                                                      "protocol (foxglove-sdk), also with --no-trace")
    g.add_argument("--live-host", default=DEFAULT_HOST, metavar="HOST", help="address to listen on (default %(default)s: this "
                                                              "machine only)")
    g.add_argument("--live-port", type=int, default=DEFAULT_PORT, metavar="PORT",
                   help="TCP port (default %(default)s; 0: a free one, printed as 'live view: ws://HOST:PORT')")
    g.add_argument("--live-hold", type=float, default=0.0, metavar="SECONDS",
                   help="keep serving the last state this long after the end (default 0)")
    g.add_argument("--realtime", type=float, default=None, metavar="FACTOR",
                   help="pace the swim: simulated time runs FACTOR x wall-clock time (default: as fast as it "
                        "computes)")


def _run(args) -> int:
    from ..experiments.single_run.run import run_scenario
    with _live_view(args) as live:
        _swim_verb(args, lambda sc, on_period: run_scenario(
            sc, args.out or f"out/{Path(args.scenario).stem}", args.duration, trace=not args.no_trace,
            plots=not args.no_plots, on_period=on_period, live=live))
    return 0


def _adapt(args) -> int:
    from ..experiments.adaptation.adapt import adapt
    with _live_view(args) as live:
        res = _swim_verb(args, lambda sc, on_period: adapt(
            sc, args.agent, args.out or f"out/adapt_{Path(args.scenario).stem}", args.seed, args.every,
            args.start, on_period=on_period, live=live))
    ctl = res.controller
    best = ctl.record.best_params()
    print(f"{len(ctl.decisions)} decisions, {ctl.agent.online_updates} online updates, "
          f"{sum(d['reverted'] for d in ctl.decisions)} reverts to best")
    if best:
        from ..experiments.optimisation.steady import format_deg as deg
        print(f"best at the end: A = {deg(best['amplitudes_deg'])} deg, lags = {deg(best['phase_lags_deg'])} deg, "
              f"reward {best['reward']:.2f}")
    return 0


def _agent_arguments(p: argparse.ArgumentParser) -> None:
    """SCENARIO --agent AGENT [--seed S] of `adapt` and `compare`."""
    p.add_argument("scenario", help="scenario file (TOML), e.g. scenarios/adapt_actuator_fault.toml")
    p.add_argument("--agent", required=True, help="agent.pt of `robofish train` (with best_params.json next to it)")
    p.add_argument("--seed", type=seed_number, default=0, help="seeds the online replay sampling")


def add_parsers(sub) -> None:
    """run, adapt and compare, in `robofish --help`'s order."""
    from ..experiments.adaptation.compare import DEFAULT_FINAL_PERIODS, DEFAULT_FRACTION

    p = sub.add_parser("run", help="co-simulate a scenario file: trace.mcap, summary.json, plots")
    p.add_argument("scenario", help="scenario file (TOML), e.g. scenarios/calm.toml")
    p.add_argument("--out", default=None, help="output folder (default: out/<scenario>)")
    p.add_argument("--duration", type=float, default=None, help="simulated time (s), overrides the file")
    p.add_argument("--no-trace", action="store_true", help="do not write trace.mcap")
    p.add_argument("--no-plots", action="store_true", help="do not draw trajectory.png and signals.png (most of a "
                                                          "short run's time; `robofish trace plot` draws them later "
                                                          "from the trace)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _live_arguments(p)
    p.set_defaults(func=_run)

    p = sub.add_parser("adapt", help="one continuous swim of a scenario with a trained agent learning online "
                                     "(exploration off): trace, adapted agent, best parameters")
    _agent_arguments(p)
    p.add_argument("--out", default=None, help="output folder (default: out/adapt_<scenario>)")
    p.add_argument("--every", type=int, default=None, help="periods per decision (default: the scenario's, or 3)")
    p.add_argument("--start", choices=["optimised", "scenario"], default=None,
                   help="start from the agent's best_params.json (default) or the scenario's [cpg]")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _live_arguments(p)
    p.set_defaults(func=_adapt)

    p = sub.add_parser("compare", help="fixed initial / fixed optimised / frozen agent / online agent on one "
                                       "scenario and seed: table per disturbance phase and a plot")
    _agent_arguments(p)
    p.add_argument("--fraction", type=float, default=DEFAULT_FRACTION,
                   help="recovery: fraction of the pre-disturbance reward to reach (default %(default)s)")
    p.add_argument("--final-periods", type=int, default=DEFAULT_FINAL_PERIODS,
                   help="periods of the final row (default %(default)s)")
    p.add_argument("--out", default=None, help="folder for comparison.json / .png (default: out/compare_<scenario>)")
    _live_arguments(p)
    p.set_defaults(func=_compare)


def _compare(args) -> int:
    from ..experiments.adaptation.compare import main
    with _live_view(args) as live:
        return main(args, live=live)
