"""The argument types and argument groups that several verbs share (--seed, --workers, --ray)."""
from __future__ import annotations

import argparse


def worker_count(value: str) -> int:
    """--workers N, --points-per-job K: a whole number >= 1."""
    try:
        n = int(value)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"{value!r}: expected a whole number >= 1")
    return n


def seed_number(value: str) -> int:
    """--seed S: a whole number in [0, 2**32 - 1] (numpy, torch and the firmware's sampler take it)."""
    try:
        n = int(value)
    except ValueError:
        n = -1
    if not 0 <= n <= 2 ** 32 - 1:
        raise argparse.ArgumentTypeError(f"{value!r}: expected a whole number in [0, {2 ** 32 - 1}]")
    return n


def add_execution_arguments(p: argparse.ArgumentParser, default_workers: str = "the CPUs this process may use") -> None:
    p.add_argument("--workers", type=worker_count, default=None,
                   help=f"worker processes (default: {default_workers}); with --ray: the CPUs of the local Ray")
    p.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="run on Ray: a local Ray started for the run, or a running cluster's address "
                        "('auto', 'host:6379'); needs the ray extra (docs/ray.md)")
