"""Jobs for the plot worker's tests (tests/test_plot_worker.py), importable by name in a
worker started with this folder on PYTHONPATH."""
from __future__ import annotations

import os
import time
from pathlib import Path

from robofish_cosim.outputs import atomic_path


def write_slowly(path: str, seconds: float) -> str:
    """A file written atomically that takes `seconds` between its first byte and its rename."""
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(b"half")
        time.sleep(seconds)
    return path


def process_id() -> int:
    return os.getpid()


class OddError(Exception):
    """An exception that pickles but does not unpickle (its __init__ takes two arguments)."""

    def __init__(self, path: str, why: str):
        super().__init__(f"{path}: {why}")


def fail_oddly(path: str) -> None:
    raise OddError(path, "refused")


def fail_plainly(path: str) -> None:
    raise FileNotFoundError(2, "No such file or directory", path)
