"""Errors that mean "the input is wrong", not "the program is wrong".

The `robofish` command (cli/__init__.py) prints these as one line on stderr (`report_error`) and
exits with status 2; any other exception keeps its traceback.  `ScenarioError`
(scenario.py), `FMUError` (fmu.py) and `ControllerUnavailable` (controllers.py) are of
the same kind and live with the code that raises them.
"""
from __future__ import annotations

import sys


class InputError(ValueError):
    """A command-line value, an input file or the output folder is not usable; the
    message says what was wrong and where (flag or file, value, what was expected)."""


class OutputFolderBusy(InputError):
    """Another run holds the output folder's lock."""


class AgentFileError(InputError):
    """A file given as a trained agent (agent.pt) is not one."""


def report_error(line: str) -> None:
    """`line` on stderr, on a line of its own: after what stdout holds so far, and after any
    progress bar still drawn (tqdm draws on stderr; it is erased first)."""
    try:
        sys.stdout.flush()
    except (OSError, ValueError):
        pass
    tqdm_module = sys.modules.get("tqdm")
    if tqdm_module is not None:
        for bar in list(getattr(tqdm_module.tqdm, "_instances", ())):
            bar.leave = False
            bar.close()
    print(line, file=sys.stderr, flush=True)
