"""The DQN, PSO, CMA-ES and TPE optima per model configuration over several seeds: docs/results.md,
docs/data/results_seeds.csv (one row per configuration, method and seed) and
docs/results_convergence.png (best reward so far against evaluations).

    nice -n 10 .venv/bin/python -m studies.results \
        [--config paper --config ideal --config standard --config high_torque --config bounded] \
        [--seeds 5] [--episodes 60] [--episode-steps 30] [--method dqn --method pso ...] [--workers N | --ray]
        [--fresh] [--remeasure] [--render]

`--config` (repeatable): a named model configuration (robofish_cosim/experiments/optimisation/optima.py,
CONFIGURATIONS: `paper`, the kinematic paper reproduction; `ideal`, `standard`,
`high_torque`, the paper's pike behind the servo presets; `bounded`, the bounded model of
cosim/configurations.py with its standard servo) or a scenario file whose system and
parameters are used.  Per seed: DQN (`agents/dqn.py`, episodes x episode-steps env steps)
and PSO, CMA-ES and TPE (`agents/pso.py`, `cmaes.py`, `tpe.py`, as many objective
evaluations, each as many co-simulated periods as an env step), each in the
configuration's env (its protocol and reward: the paper's for `paper`, `ideal`, `standard`
and `high_torque`, the robot's and the sustained reward for `bounded` and
`bounded_high_torque`); `--method` (repeatable) runs only those.  Every optimum is
re-measured in a fresh steady swim (`optima.steady_figures`) and, with servos, over the last
minute of a 20-minute swim (`optima.long_swim`), against issue 21's bar
(`optima.sustained_verdict`).  Each (configuration, method, seed) is one call of
`optima.optimum_of`, independent of the others, mapped over `--workers` local processes or
Ray (experiments/execution/executor.py).

Only the configurations named with `--config` are run.  The rows of every other
configuration are kept from the CSV (`--csv`) with the line of results.md that says which
run produced them, so that one section can be (re)generated without re-running the
others; `--fresh` drops them.  `--remeasure` re-measures the steady and long-swim figures
of the kept rows from their parameters with the current code (the optimisation itself,
its search reward, curve and wall time, are kept).  `--render` runs nothing and rewrites
results.md and the figure from the CSV (after a change of the tables' code).

Every section's run line records the git commit and the source fingerprint
(robofish_cosim/experiments/optimisation/provenance.py: the FMUs' sources, the agents, the env, the
task, the configurations and servo presets) of the code that trained it;
tests/test_results_provenance.py fails once the tree's fingerprint differs, i.e. when the
tables must be retrained (`--remeasure` keeps a section's old line: re-measured old optima
are not today's).  A run that trains DQN in the `paper` configuration with seed 0 also
replaces the shipped agent, agents/trained/seed0 (its provenance.json says by which run;
`--no-ship-agent` keeps it).

The text below the line `NOTES_MARKER` in results.md is kept across regenerations: it is
the reading of a run written by hand, dated, and says which run it reads.
"""
from __future__ import annotations

import argparse
import datetime
import os
import platform
import re
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

from robofish_cosim.experiments.optimisation import constraints, optima, optima_report, seed_csv
from robofish_cosim.outputs import write_text

NOTES_MARKER = "<!-- notes below this line are kept when studies/results.py regenerates the file -->"
#: the marker of pages written before the studies left docs/ (still read, so their notes are kept)
OLD_NOTES_MARKERS = ("<!-- notes below this line are kept when docs/results.py regenerates the file -->",)


def split_notes(text: str) -> tuple[str, str]:
    """(the generated part, the notes below the marker: "" without one), for either marker."""
    for marker in (NOTES_MARKER, *OLD_NOTES_MARKERS):
        if marker in text:
            head, notes = text.split(marker, 1)
            return head, notes
    return text, ""


def run(configs, seeds: int, budget: optima.Budget, progress=print, executor=None,
        methods=optima.METHODS, agent_dir: Path | None = None) -> list[dict]:
    """Every (configuration, method, seed) job on `executor` (experiments/execution/executor.py; default
    serial), in that order after each configuration's initial gait.  `agent_dir`: where the
    DQN training of `SHIPPED_AGENT` (configuration, seed) keeps its files."""
    from robofish_cosim.experiments.execution.executor import Executor, map_jobs
    jobs = [(c, method, seed, budget) + ((str(agent_dir),) if agent_dir is not None and method == "dqn"
                                         and (c.name, seed) == SHIPPED_AGENT else ())
            for c in configs for seed in range(seeds) for method in methods]
    results = iter(map_jobs(optima.optimum_job, jobs, executor or Executor.serial()))
    rows = []
    for c in configs:
        rows.append(optima.initial_row(c))
        for seed in range(seeds):
            for method in methods:
                r = next(results)
                progress(f"{c.name} {method} seed {seed}: A = {optima_report._list(r['amplitudes_deg'])}, "
                         f"u = {r['mean_u']:.3f} m/s, reward {r['reward']:.1f}, {r['wall_time']:.0f} s")
                rows.append(r)
    return rows


RUN_PREFIX = "Run: "
#: The (configuration, seed) whose DQN agent is shipped in agents/trained/seed0, what the
#: scenarios with an agent, `robofish adapt`, `compare` and `export-firmware` start from: the
#: paper configuration's, since online learning (experiments/single_run/controllers.py, agents/online.py,
#: the firmware's rf_learn) scores a period by eq. 14 on the mean forward speed, the paper
#: protocol's reward; the bounded configuration's sustained reward needs the servos' heat on
#: board (docs/adaptation.md).
SHIPPED_AGENT = (optima.PAPER, 0)
SHIPPED_AGENT_DIR = ROOT / "agents" / "trained" / "seed0"
SHIPPED_AGENT_FILES = ("agent.pt", "best_params.json", "training.csv")


def ship_agent(trained: Path, dest: Path, run_line: str) -> None:
    """The shipped agent's files from the DQN run in `trained`, each written atomically, with
    provenance.json saying which run and code produced them."""
    import json
    import shutil
    from robofish_cosim.outputs import atomic_path
    dest.mkdir(parents=True, exist_ok=True)
    for name in SHIPPED_AGENT_FILES:
        with atomic_path(dest / name) as tmp:
            shutil.copyfile(trained / name, tmp)
    from robofish_cosim.experiments.optimisation.provenance import git_commit, source_fingerprint
    write_text(dest / "provenance.json", json.dumps(
        {"configuration": SHIPPED_AGENT[0], "seed": SHIPPED_AGENT[1], "commit": git_commit(),
         "source_fingerprint": source_fingerprint(), "run": run_line}, indent=2) + "\n")


def markdown(sections, rows, png_name: str | None, csv_name: str, notes: str = "") -> str:
    """results.md: how it was measured, then per configuration (`sections`: (configuration,
    the run line that produced its rows)) its findings, the mean ± sd table and the
    per-seed tables; `notes` (the hand-written reading) at the end."""
    in_figure = sorted({r["configuration"] for r in rows if r.get("curve")})
    lines = [
        "# Optimised gaits per model configuration",
        "",
        "Generated by `studies/results.py`.  Each section names its model configuration and the run that produced "
        "its rows (command, machine, date, wall time, budget); sections can come from different runs "
        "(`studies/results.py --config NAME` re-runs only the configurations it names and keeps the others' rows "
        f"from `{csv_name}`).",
        "",
        "Budget per seed (the paper's protocol when 60 x 30): DQN `--episodes` x `--episode-steps` env steps; PSO "
        "(10 particles), CMA-ES (`cma`, population 9) and TPE (Optuna, multivariate) as many objective "
        "evaluations, each as many co-simulated periods as an env step (2 settled, 1 measured); one run of each "
        "method per seed.  Each configuration's env decides the protocol and the reward: the paper's (snapshot "
        "resets, eq. 14) for `paper`, `ideal`, `standard`, `high_torque`; the robot's (only the CPG parameters are "
        "reset, the heat stays) and the sustained reward (eq. 14 on the net speed minus the servos' thermal and "
        "saturation penalties, robofish_cosim/task/objective.py) for `bounded` and `bounded_high_torque`.",
        "",
        f"Every figure is re-measured in a fresh steady swim of the final parameters at 1 Hz: from rest, "
        f"{optima.SETTLE_PERIODS} periods settled, {optima.MEASURE_PERIODS} measured "
        "(`robofish_cosim/experiments/optimisation/optima.py`, `steady_figures`, through `optimisation.steady_window`), with "
        "the summaries' metric definitions (`robofish_cosim/task/metrics.py`, keys of docs/scenarios.md).  "
        "Mean u: the head's forward velocity; net speed (`net_speed`): the head's displacement over the measured "
        "whole periods / their duration; range v: max - min of the lateral head velocity; head yaw "
        "(`head_yaw_amplitude_deg`): half the range of the heading per period; Strouhal number "
        "(`strouhal_number`): the tail tip's peak-to-peak excursion x f / net speed through the water; "
        "electrical P (`mean_electrical_power`): the four servos' electrical energy over the measured periods / "
        "time (motor losses and standby included); positive mech. P (`mean_positive_power`): the joints' positive "
        "mechanical work / time; CoT (`cost_of_transport_electrical`, `_mechanical`) = P / (m g net speed through "
        "the water); saturation (`saturation_fraction`): fraction of the measured time a servo spent at its "
        "torque limit; thermal load, equilibrium: the winding's temperature rise, relative to the allowed one, "
        "that the measured swimming drives it to (above 0.9 the servo lowers its torque limit; a 20-period swim "
        "from a cold servo has not reached it).  Energies are differences of the FMUs' running integrals.  "
        "Reached amplitudes: half the peak-to-peak joint angle.  "
        f"Mean ± standard deviation over seeds (ddof 1); an amplitude within {constraints.BOUND_TOLERANCE_DEG:g} deg "
        "of 60 deg counts as on the bound.  'Best-reward gain in the last third': how much the best reward "
        "found rose over the last third of the budget (0: converged; the curves are in "
        + (f"`{png_name}`, for the configurations {', '.join(f'`{c}`' for c in in_figure) or 'none'}: the "
           "others' curves were not stored by the run that produced them)." if png_name else "the CSV only)."),
        "",
        f"Per-seed rows (every column, per joint, and the curves): `{csv_name}`.",
        "",
    ]
    for c, run_line in sections:
        rs = [r for r in rows if r["configuration"] == c.name]
        lines += [f"## Configuration `{c.name}`", "", f"Model: {c.description}.", "", RUN_PREFIX + run_line, ""]
        lines += optima_report.findings(c, rs) + [""]
        lines += optima_report.summary_table([r for r in rs if r["method"] in optima.METHODS]) + [""]
        lines += ["Per seed ('initial': the paper's initial parameters A = [10, 15, 20, 25] deg, lags "
                  "[30, 15, 15] deg in this configuration):", ""]
        lines += optima_report.seed_table(rs) + [""]
        if any(r.get("long") for r in rs):
            lines += [f"The same parameters over the last {optima.LONG_MEASURE_PERIODS} periods of "
                      f"{optima.LONG_SWIM_PERIODS} swum from rest (20 min, about three thermal time constants of the "
                      "windings; thermal load: the winding's temperature rise relative to the allowed one at the end, "
                      "the torque limit falls above 0.9; saturation: the fraction of that minute at the torque limit; "
                      f"issue 21's bar: net speed at least {optima.SUSTAINED_GAIN_MIN:.0%} above the paper gait's with "
                      f"no servo saturated more than {optima.SUSTAINED_SATURATION_MAX:.0%} of the minute):", ""]
            lines += optima_report.long_summary_table([r for r in rs if r["method"] in optima.METHODS]) + [""]
            lines += optima_report.long_seed_table(rs) + [""]
    lines += [NOTES_MARKER, notes.strip("\n"), ""]
    return "\n".join(lines)


def kept_run_lines(text: str) -> dict[str, str]:
    """Per configuration, the run line of its section in an existing results.md; for a
    file written before sections had one, the file's own command and machine lines."""
    text = split_notes(text)[0]
    out: dict[str, str] = {}
    for m in re.finditer(r"^## Configuration `([^`]+)`\n(.*?)(?=^## |\Z)", text, re.S | re.M):
        line = next((ln for ln in m.group(2).splitlines() if ln.startswith(RUN_PREFIX)), None)
        if line:
            out[m.group(1)] = line[len(RUN_PREFIX):]
    old_cmd = re.search(r"command:\n\n    (.+)\n\nMachine: (.+)\n", text)
    if old_cmd:
        legacy = f"`{old_cmd.group(1).strip()}`; {old_cmd.group(2).strip()}"
        for name in re.findall(r"^## Configuration `([^`]+)`", text, re.M):
            out.setdefault(name, legacy)
    if "kinematic" in out:   # the first runs' name of the paper configuration
        out.setdefault(optima.PAPER, out.pop("kinematic") + " (this configuration was called `kinematic` then)")
    return out


def machine() -> str:
    """Architecture, CPU model (Linux: /proc/cpuinfo) and CPU count."""
    model = platform.processor() or "unknown CPU"
    try:
        model = next(ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
                     if ln.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{platform.machine()} ({model}), {os.cpu_count()} CPUs"


def kept_notes(path: Path) -> str:
    if not path.is_file():
        return ""
    return split_notes(path.read_text())[1]


def section_configuration(name: str) -> optima.ModelConfiguration:
    """The configuration of kept rows: a named one, else (a scenario file's) by its name."""
    if name in optima.CONFIGURATIONS:
        return optima.CONFIGURATIONS[name]
    return optima.ModelConfiguration(name, "a scenario-file configuration (its rows kept from the CSV; the scenario "
                                           "is named in the run line)")


def ordered(names):
    """The named configurations in `optima.DEFAULT_CONFIGURATIONS` order, then the others."""
    names = list(dict.fromkeys(names))
    rank = {n: i for i, n in enumerate(optima.DEFAULT_CONFIGURATIONS)}
    return sorted(names, key=lambda n: (rank.get(n, len(rank)), names.index(n)))


def remeasure(rows, progress=print) -> list[dict]:
    """`rows` with their steady and long-swim figures re-measured from their parameters."""
    out = []
    for r in rows:
        if r["configuration"] not in optima.CONFIGURATIONS:
            progress(f"kept {r['configuration']} {r['method']} seed {r['seed']} as stored: not a named configuration")
            out.append(r)
            continue
        c = optima.CONFIGURATIONS[r["configuration"]]
        figures = optima.steady_figures(c, r["amplitudes_deg"], r["phase_lags_deg"])
        figures["long"] = optima.long_swim(c, r["amplitudes_deg"], r["phase_lags_deg"])
        out.append({**r, **figures})
        progress(f"re-measured {r['configuration']} {r['method']} seed {r['seed']}: u = {figures['mean_u']:.3f} m/s "
                 f"(was {r['mean_u']:.3f})")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m studies.results", description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", action="append", default=None,
                    help=f"model configuration to run: {', '.join(optima.CONFIGURATIONS)} or a scenario .toml "
                         f"(repeatable; default: {' '.join(optima.DEFAULT_CONFIGURATIONS)})")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--episodes", type=int, default=optima.PAPER_EPISODES)
    ap.add_argument("--episode-steps", type=int, default=optima.PAPER_EPISODE_STEPS)
    ap.add_argument("--method", action="append", default=None, choices=optima.METHODS,
                    help=f"optimiser to run (repeatable; default: all of {' '.join(optima.METHODS)})")
    ap.add_argument("--fresh", action="store_true", help="drop the rows of the configurations not run")
    ap.add_argument("--remeasure", action="store_true",
                    help="re-measure the figures of the kept rows from their parameters")
    ap.add_argument("--render", action="store_true",
                    help="run nothing: rewrite results.md and the figure from the CSV's rows")
    ap.add_argument("--workers", type=int, default=1,
                    help="the optimisations on this many local worker processes (experiments/execution/executor.py)")
    ap.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                    help="the optimisations on Ray (a local Ray, or a cluster's address)")
    ap.add_argument("--no-ship-agent", dest="ship_agent", action="store_false",
                    help=f"keep agents/trained/seed0 as it is (default: replace it by the DQN agent of configuration "
                         f"{SHIPPED_AGENT[0]}, seed {SHIPPED_AGENT[1]}, when this run trains it)")
    ap.add_argument("--agent-out", default=None,
                    help=f"where the shipped agent goes (default: {SHIPPED_AGENT_DIR.relative_to(ROOT)} when --out is "
                         "the default docs/results.md, else nowhere: a run written elsewhere is not the shipped one)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "results.md"))
    ap.add_argument("--csv", default=str(ROOT / "docs" / "data" / "results_seeds.csv"))
    ap.add_argument("--figure", default=str(ROOT / "docs" / "results_convergence.png"))
    args = ap.parse_args(argv)
    if args.seeds < 1 or args.episodes < 1 or args.episode_steps < 1:
        ap.error("--seeds, --episodes and --episode-steps: expected integers >= 1")
    if args.render and (args.config or args.fresh):
        ap.error("--render runs nothing: expected no --config and no --fresh with it")
    out, csv_path, png = Path(args.out), Path(args.csv), Path(args.figure)
    try:
        configs = [] if args.render else [optima.configuration(c) for c in (args.config or optima.DEFAULT_CONFIGURATIONS)]
        run_names = {c.name for c in configs}
        kept = [] if args.fresh or not csv_path.is_file() else \
            [r for r in seed_csv.read_seed_csv(csv_path) if r["configuration"] not in run_names]
    except (ValueError, OSError) as e:
        print(f"studies/results.py: {e}", file=sys.stderr)
        return 2
    if args.render and not kept:
        print(f"studies/results.py: --render: no rows to render in {csv_path}", file=sys.stderr)
        return 2
    old_lines = kept_run_lines(out.read_text()) if out.is_file() else {}
    budget = optima.Budget(args.episodes, args.episode_steps)
    t0 = time.perf_counter()
    progress = lambda line: print(line, flush=True)  # noqa: E731
    if kept and args.remeasure:
        kept = remeasure(kept, progress)
    from robofish_cosim.experiments.execution.executor import executor_for
    methods = tuple(dict.fromkeys(args.method)) if args.method else optima.METHODS
    import tempfile
    agent_tmp = Path(tempfile.mkdtemp(prefix="shipped_agent_", dir=ROOT / "out" if (ROOT / "out").is_dir() else None))
    default_out = Path(ap.get_default("out")).resolve()
    agent_out = args.agent_out or (str(SHIPPED_AGENT_DIR) if out.resolve() == default_out else None)
    ship = args.ship_agent and agent_out is not None and "dqn" in methods and args.seeds > SHIPPED_AGENT[1] and \
        SHIPPED_AGENT[0] in run_names
    new = run(configs, args.seeds, budget, progress=progress,
              executor=executor_for(args.workers, args.ray) if args.workers > 1 or args.ray else None,
              methods=methods, agent_dir=agent_tmp if ship else None)
    wall = time.perf_counter() - t0

    def rel(p: Path) -> str:
        p = p.resolve()
        return str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else str(p)
    command = "nice -n 10 .venv/bin/python -m studies.results " + " ".join(
        (["--render"] if args.render else
         [f"--config {c}" for c in (args.config or optima.DEFAULT_CONFIGURATIONS)]
         + [f"--seeds {args.seeds}", f"--episodes {args.episodes}", f"--episode-steps {args.episode_steps}"]
         + [f"--method {m}" for m in (args.method or [])])
        + (["--remeasure"] if args.remeasure else []) + (["--fresh"] if args.fresh else []))
    from robofish_cosim.experiments.optimisation.provenance import provenance_text
    this_run = (f"`{command}`; {provenance_text()}; {machine()}, Python {platform.python_version()}; "
                f"{datetime.date.today().isoformat()}; whole run {wall / 60:.1f} min; budget per seed DQN "
                f"{budget.episodes} episodes x {budget.episode_steps} actions ({budget.evaluations} env steps), PSO, "
                f"CMA-ES and TPE {budget.evaluations} objective evaluations; methods {', '.join(methods)}; "
                f"{args.seeds} seeds (0..{args.seeds - 1})")
    kept_names = list(dict.fromkeys(r["configuration"] for r in kept))
    sections = []
    for name in ordered(kept_names + [c.name for c in configs]):
        if name in run_names:
            sections.append((next(c for c in configs if c.name == name), this_run))
        else:
            line = old_lines.get(name, "a run whose command was not recorded")
            if args.remeasure:
                line += f"; its figures re-measured from the stored parameters by `{command}` on {datetime.date.today().isoformat()}"
            sections.append((section_configuration(name), line))
    order = [c.name for c, _ in sections]
    rows = sorted(kept + new, key=lambda r: order.index(r["configuration"]))
    csv_path.parent.mkdir(parents=True, exist_ok=True)
    seed_csv.write_seed_csv(rows, csv_path)
    optima_report.plot_convergence(rows, png, budget.episode_steps)
    write_text(out, markdown(sections, rows, rel(png), rel(csv_path), kept_notes(out)))
    if ship:
        ship_agent(agent_tmp, Path(agent_out), this_run)
        print(f"shipped the {SHIPPED_AGENT[0]} configuration's seed-{SHIPPED_AGENT[1]} DQN agent to {agent_out}")
    import shutil
    shutil.rmtree(agent_tmp, ignore_errors=True)
    print(f"wrote {out}, {csv_path}, {png} ({wall / 60:.1f} min)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
