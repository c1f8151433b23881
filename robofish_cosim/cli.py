"""The `robofish` command: one verb per job."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _build(args) -> int:
    import build_fmus
    argv = list(args.models) + (["--sanitize"] if args.sanitize else []) + ["--out", str(args.out)]
    return build_fmus.main(argv)


def _plot(args) -> int:
    if args.what == "cpg":
        from .cpg_figures import write_cpg_figures
        for p in write_cpg_figures(Path(args.out)):
            print(f"wrote {p}")
        return 0
    if args.what == "swim":
        from .swim_figures import write_swim_figures
        for p in write_swim_figures(Path(args.out)):
            print(f"wrote {p}")
        return 0
    return 2


def _cpg(args) -> int:
    if args.action == "fit-cf":
        from .cf_fit import main as fit_main
        return fit_main(args)
    return 2


def build_parser() -> argparse.ArgumentParser:
    from .paths import FMU_DIR
    ap = argparse.ArgumentParser(prog="robofish", description=__doc__)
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
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args) or 0


if __name__ == "__main__":
    sys.exit(main())
