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
