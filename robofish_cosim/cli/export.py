"""The verbs that export the controller or the system: export-firmware (C99) and export-ssp."""
from __future__ import annotations

from pathlib import Path

from .arguments import seed_number


def _export_ssp(args) -> int:
    from ..cosim.fish import DEFAULT_COMM_STEP
    from ..errors import InputError
    from ..io.ssp import export_ssp
    if Path(args.out).is_dir():
        raise InputError(f"{args.out}: expected the name of the .ssp file to write, but it is a folder")
    kw = {}
    if args.scenario:
        from ..scenario import load_scenario
        sc = load_scenario(args.scenario)
        from ..cosim.system import PIKE_NCPG
        if sc.system.names != PIKE_NCPG.names or set(sc.system.connections) != set(PIKE_NCPG.connections):
            raise InputError(f"{args.scenario}: [system] couples {', '.join(sc.system.names)}: expected the pike "
                             "and N-CPG system alone (the SSP export writes that system only)")
        kw = dict(pike_fmu=sc.fmus["pike"], ncpg_fmu=sc.fmus["ncpg"], pike_parameters=sc.parameters["pike"],
                  ncpg_parameters=sc.parameters["ncpg"], cpg=sc.cpg, duration=sc.duration)
    print(f"wrote {export_ssp(args.out, **kw)} (default communication step {DEFAULT_COMM_STEP} s)")
    return 0


def _export_firmware(args) -> int:
    from ..experiments.export.firmware import export_firmware
    for p in export_firmware(args.agent, args.out, online_learning=not args.frozen, seed=args.seed,
                             start=args.start, joint_speed_limit=args.joint_speed_limit):
        print(f"wrote {p}")
    return 0


def add_parsers(sub) -> None:
    """export-firmware and export-ssp, in `robofish --help`'s order."""
    p = sub.add_parser("export-firmware", help="the N-CPG and a trained agent as a C99 library for the robot's "
                                               "microcontroller (docs/firmware.md)")
    p.add_argument("--agent", required=True, help="agent.pt of `robofish train`")
    p.add_argument("--out", default="out/firmware", help="output folder (default: %(default)s)")
    p.add_argument("--seed", type=seed_number, default=0, help="seeds the online replay sampling, as `robofish adapt --seed`")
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
