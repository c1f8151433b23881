"""Checking a scenario file's values: the error type and typed reads of TOML values that fail
with file, key, value and expectation (the checks against the FMUs: `fmu_checks`)."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping


class ScenarioError(ValueError):
    """A scenario file is wrong: the message names the file, the key, the value and what was expected."""


class Checker:
    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, value: Any, expected: str) -> None:
        raise ScenarioError(f"{self.source}: {key} = {show(value)}: expected {expected}")

    def table(self, key: str, value: Any, allowed: Mapping[str, str] | None) -> dict:
        if not isinstance(value, dict):
            self.fail(key, value, "a table")
        if allowed is not None:
            for k in value:
                if k not in allowed:
                    self.fail(f"{key}.{k}" if key else k, value[k],
                              f"a known key{' of [' + key + ']' if key else ''} (unknown key '{k}'; "
                              f"allowed: {', '.join(allowed)})")
        return value

    def number(self, key: str, value: Any, lo: float | None = None, hi: float | None = None,
               lo_open: bool = False, what: str = "") -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            self.fail(key, value, f"a finite number{range_text(lo, hi, lo_open)}{what}")
        v = float(value)
        if (lo is not None and (v < lo or (lo_open and v == lo))) or (hi is not None and v > hi):
            self.fail(key, value, f"a number{range_text(lo, hi, lo_open)}{what}")
        return v

    def integer(self, key: str, value: Any, lo: int | None = None, hi: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(key, value, f"a whole number{range_text(lo, hi, False)}")
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            self.fail(key, value, f"a whole number{range_text(lo, hi, False)}")
        return int(value)

    def boolean(self, key: str, value: Any) -> bool:
        if not isinstance(value, bool):
            self.fail(key, value, "true or false")
        return value

    def string(self, key: str, value: Any, choices: tuple[str, ...] | None = None) -> str:
        if not isinstance(value, str) or (choices is not None and value not in choices):
            self.fail(key, value, f"one of {', '.join(repr(c) for c in choices)}" if choices else "a string")
        return value

    def existing_file(self, key: str, value: Any, base_dir: Path | None, expected: str) -> Path:
        """A path given as a string, relative to `base_dir` (the file's folder) unless
        absolute, that must name an existing file: "`expected` (no file at PATH)" if not."""
        path = Path(self.string(key, value))
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        if not path.is_file():
            self.fail(key, value, f"{expected} (no file at {path})")
        return path

    def vector(self, key: str, value: Any, n: int, lo=None, hi=None, what: str = "") -> tuple[float, ...]:
        if not isinstance(value, list) or len(value) != n:
            self.fail(key, value, f"a list of {n} numbers{range_text(lo, hi, False)}{what}")
        return tuple(self.number(f"{key}[{i}]", v, lo, hi, what=what) for i, v in enumerate(value))


def duration_steps_problem(duration: float, comm_step: float) -> str | None:
    """What is wrong with `duration` as a run of communication steps of `comm_step` (None:
    nothing): a run is a whole number of steps (to 1e-9 of one: 1.0 / 0.01 is not exactly
    100), so that its end is the duration asked for; otherwise the nearest valid values."""
    steps = duration / comm_step
    n = round(steps)
    if n >= 1 and abs(steps - n) <= 1e-9 * max(1.0, n):
        return None
    below, above = math.floor(steps), math.ceil(steps)
    valid = [f"{round(k * comm_step, 12):g} s" for k in (below, above) if k >= 1]
    return (f"a whole number of communication steps of {comm_step:g} s ({duration:g} s is {steps:.6g} steps): "
            + " or ".join(valid))


def show(value: Any) -> str:
    s = repr(value)
    return s if len(s) <= 80 else s[:77] + "..."


def range_text(lo, hi, lo_open) -> str:
    if lo is not None and hi is not None:
        return f" in {'(' if lo_open else '['}{lo:g}, {hi:g}]"
    if lo is not None:
        return f" {'>' if lo_open else '>='} {lo:g}"
    if hi is not None:
        return f" <= {hi:g}"
    return ""
