"""The model's verbs: build (the FMUs, or your own), new-fmu (a model of your own), plot (paper figures),
cpg (the CF fit), calibrate."""
from __future__ import annotations

from pathlib import Path

from .lazy import lazy_verb


def _build(args) -> int:
    import fmu_build
    from ..paths import fmu_dir
    argv = list(args.models) + (["--sanitize"] if args.sanitize else []) + ["--fmi-version", args.fmi_version]
    if args.model_dir is not None:
        argv += ["--model-dir", str(args.model_dir)]
    out = args.out if args.out is not None else (None if args.model_dir is not None else fmu_dir())
    if out is not None:
        argv += ["--out", str(out)]
    return fmu_build.main(argv)


def _new_fmu(args) -> int:
    from fmu_build.scaffold import ScaffoldError, new_fmu, written_message
    from ..errors import InputError
    try:
        folder = new_fmu(args.name, args.out)
    except ScaffoldError as e:
        raise InputError(str(e)) from None
    print(written_message(folder))
    return 0


def _plot(args) -> int:
    if args.what == "cpg":
        from ..experiments.cpg_tools.paper_figures import write_cpg_figures
        for p in write_cpg_figures(Path(args.out)):
            print(f"wrote {p}")
        return 0
    if args.what == "swim":
        from ..figures.swim import write_swim_figures
        for p in write_swim_figures(Path(args.out)):
            print(f"wrote {p}")
        return 0
    return 2


def _cpg(args) -> int:
    if args.action == "fit-cf":
        from ..experiments.cpg_tools.cf_fit import main as fit_main
        return fit_main(args)
    return 2


def add_parsers(sub) -> None:
    """build, new-fmu, plot, cpg and calibrate, in `robofish --help`'s order."""
    from ..paths import FMU_DIR

    p = sub.add_parser("build", help="compile the FMUs into fmus/ (build_fmus.py), or your own models (--model-dir)")
    p.add_argument("models", nargs="*", help="model names (default: all)")
    p.add_argument("--sanitize", action="store_true", help="ASan + UBSan build into fmus/sanitize/")
    p.add_argument("--model-dir", type=Path, default=None,
                   help="build your own models instead: DIR itself if it holds a model.toml (robofish new-fmu), "
                        "else each subfolder that does; each into its folder's fmus/ unless --out (docs/new_fmu.md)")
    p.add_argument("--out", type=Path, default=None,
                   help=f"output folder (default: {FMU_DIR}; with --model-dir: each model folder's fmus/)")
    p.add_argument("--fmi-version", choices=["2", "3", "both"], default="2",
                   help="the FMI 2.0 FMUs (2, the default; the ones the master runs), their FMI 3.0 twins "
                        "(3: into <out>/fmi3/, e.g. fmus/fmi3/Pike.fmu; docs/interop.md) or both")
    p.set_defaults(func=_build)

    p = sub.add_parser("new-fmu", help="a C FMU project of your own on the shared FMI wrapper: NAME/ with model.toml, "
                                       "model.c, doc.md, README.md and a scenario that couples it (docs/new_fmu.md)")
    p.add_argument("name", help="the model name, a C identifier (e.g. LowPass)")
    p.add_argument("--out", type=Path, default=Path("."), help="folder to create NAME/ in (default: .)")
    p.set_defaults(func=_new_fmu)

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
    p.set_defaults(func=lazy_verb("experiments.optimisation.calibration", "main"))
