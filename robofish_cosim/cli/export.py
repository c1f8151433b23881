"""The verbs that export the controller or the system: export-firmware (C99) and export-ssp."""
from __future__ import annotations

from pathlib import Path

from .arguments import seed_number


def _export_ssp(args) -> int:
    from ..errors import InputError
    from ..io.ssp import PAPER_DESCRIPTION, configuration_ssp_system, export_system_ssp, scenario_ssp_system
    if Path(args.out).is_dir():
        raise InputError(f"{args.out}: expected the name of the .ssp file to write, but it is a folder")
    if args.scenario and args.configuration:
        raise InputError(f"--configuration {args.configuration} with --scenario {args.scenario}: give the "
                         "configuration in the scenario (its top-level configuration key)")
    if args.scenario:
        from ..scenario import load_scenario
        sc = load_scenario(args.scenario)
        system, description = scenario_ssp_system(sc), sc.description or f"scenario {sc.name} (robofish-cosim)"
    else:
        name = args.configuration or "paper"
        system = configuration_ssp_system(name)
        description = PAPER_DESCRIPTION if name == "paper" else f"configuration {name} (robofish-cosim)"
    out = export_system_ssp(args.out, system, description, announce=True)
    print(f"wrote {out}: {', '.join(system.components)} at a {system.step:g} s communication step "
          f"for {system.duration:g} s")
    return 0


def _export_firmware(args) -> int:
    from ..experiments.export.firmware import export_firmware
    for p in export_firmware(args.agent, args.out, online_learning=not args.frozen, seed=args.seed,
                             start=args.start, joint_speed_limit=args.joint_speed_limit, fmu=args.fmu):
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
    p.add_argument("--fmu", action="store_true", help="also build the firmware as Controller.fmu, an FMI 2.0 "
                                                      "co-simulation FMU (docs/firmware.md)")
    p.set_defaults(func=_export_firmware)

    p = sub.add_parser("export-ssp", help="write a system (the paper's, a configuration's or a scenario's) as an "
                                          "SSP 1.0 file (fmpy.ssp, OSP libcosim and OMSimulator run it; docs/interop.md)")
    p.add_argument("out", help="the .ssp file to write")
    p.add_argument("--scenario", default=None, help="the scenario's system: its FMUs, connections, parameters, CPG "
                                                    "start command, step and duration (its disturbances are not "
                                                    "exported: said on stderr)")
    p.add_argument("--configuration", default=None, choices=["paper", "bounded"],
                   help="a model configuration's system without --scenario (default: paper, the N-CPG and the "
                        "kinematic pike; bounded: the servos in the loop), 10 s at 10 ms")
    p.set_defaults(func=_export_ssp)
