"""The `robofish` command: one verb per job."""
from __future__ import annotations

# The verbs live in one module per group (model, optimise, runs, batch, servo, traces, export, console),
# each verb's parser beside its handler; here: the parser that gathers them, in `--help`'s
# order, and the command's one error boundary.
import argparse
import os
import sys

from ..errors import report_error
from ..figures import plot_worker
from . import batch, console, export, model, optimise, runs, servo, traces


class _Parser(argparse.ArgumentParser):
    """argparse's parser, whose refusal of a flag is one line on stderr (not the usage
    and then the error), status 2, as the error boundary's."""

    def error(self, message: str):
        report_error(f"{self.prog}: {message} (`{self.prog} --help` lists the arguments)")
        self.exit(2)


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="robofish", description=__doc__)
    sub = ap.add_subparsers(dest="verb", required=True)
    for group in (model, optimise, runs, batch, servo, traces, export, console):
        group.add_parsers(sub)
    return ap


def _input_error(e: BaseException) -> str | None:
    """The one-line message for an exception that means bad input, a bad input file or an
    unusable output folder / disk; None for anything else (a bug: keep its traceback)."""
    import zipfile
    from ..experiments.single_run.controllers import ControllerUnavailable
    from ..errors import InputError
    from ..cosim.fmu_errors import FMUError
    from ..scenario import ScenarioError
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
    argv = sys.argv[1:] if argv is None else list(argv)
    if _draws_plots(argv):  # with ROBOFISH_PLOT_WORKER=1: matplotlib imported in a worker while the command starts
        plot_worker.prestart()
    try:
        return _main(argv)
    finally:
        plot_worker.discard()


def _draws_plots(argv: list[str]) -> bool:
    """`robofish run` or `sweep` with its plots (a guess from the words alone: a wrong one
    costs a worker that is discarded); not with `--live`, whose server's threads want the
    start-up's CPU (the first message must follow the viewer's first clock) and whose run is
    watched, not waited for."""
    return argv[:1] in (["run"], ["sweep"]) and not {"--no-plots", "--live", "-h", "--help"} & set(argv)


def _main(argv: list[str]) -> int:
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
