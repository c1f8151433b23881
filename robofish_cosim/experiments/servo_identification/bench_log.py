"""A servo's bench log (a CSV of time, command, angle, current or torque, temperature; the
format of docs/servo_identification.md) read into SI units and checked: enough rows, time
increasing, fine enough samples, a command that excites the servo."""
from __future__ import annotations

import csv
import math
import re
from pathlib import Path
from typing import Mapping

import numpy as np

from ...errors import InputError
from .bench import ANGLE, COMMAND, CURRENT, SIM_UNITS, TEMPERATURE, TIME, TORQUE

#: Units a log's columns may be in, each with its factor to SI (temperatures are in degC or C only).
UNITS: Mapping[str, Mapping[str, float]] = {
    TIME: {"s": 1.0, "ms": 1e-3},
    COMMAND: {"rad": 1.0, "deg": math.pi / 180.0},
    ANGLE: {"rad": 1.0, "deg": math.pi / 180.0},
    CURRENT: {"A": 1.0, "mA": 1e-3},
    TORQUE: {"N.m": 1.0, "N m": 1.0, "Nm": 1.0},
    TEMPERATURE: {"degC": 1.0, "C": 1.0, "\u00b0C": 1.0},
}
REQUIRED = (TIME, COMMAND, ANGLE)

#: What a log must hold for the dynamic stages (the protocol's steps and sweep take ~25 s).
MIN_ROWS = 1000
MIN_DURATION = 4.0          # s
MAX_SAMPLE_INTERVAL = 0.005  # s: the loop's dynamics (a few Hz) need 200 Hz at least
MIN_COMMAND_RANGE = 0.02     # rad: below it the command is no excitation

_HEADER = re.compile(r"^\s*([A-Za-z_]+)\s*\[([^\]]*)\]\s*$")


def read_log(path: str | Path) -> dict[str, np.ndarray]:
    """The log's columns in SI units (time s, angles rad, current A, torque N m, temperature
    degC), checked: InputError naming the file, the line or column and what was expected."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such bench log")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: not UTF-8 text ({e})") from None
    rows = csv.reader(text.splitlines())
    header = next(rows, None)
    if not header or not any(h.strip() for h in header):
        raise InputError(f"{path}: empty: expected a header line "
                         f"({', '.join(f'{c} [{SIM_UNITS[c]}]' for c in REQUIRED)}, current [A] or torque [N.m], ...)")
    columns: dict[str, tuple[int, float]] = {}
    for i, h in enumerate(header):
        m = _HEADER.match(h)
        name = m.group(1).lower() if m else h.strip().lower()
        if name not in UNITS:
            continue  # other columns are the lab's business
        if not m:
            raise InputError(f"{path}: column '{h.strip()}' has no unit: expected '{name} [unit]' with unit one of "
                             f"{', '.join(UNITS[name])}")
        unit = m.group(2).strip()
        if unit not in UNITS[name]:
            raise InputError(f"{path}: column '{h.strip()}': unknown unit '{unit}' (expected one of "
                             f"{', '.join(UNITS[name])})")
        if name in columns:
            raise InputError(f"{path}: column '{name}' appears twice in the header")
        columns[name] = (i, UNITS[name][unit])
    missing = [c for c in REQUIRED if c not in columns]
    if CURRENT not in columns and TORQUE not in columns:
        missing.append(f"{CURRENT} or {TORQUE}")
    if missing:
        found = ", ".join(h.strip() for h in header if h.strip()) or "nothing"
        raise InputError(f"{path}: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                         f"(found: {found})")
    if CURRENT in columns and TORQUE in columns:
        raise InputError(f"{path}: both a current and a torque column: keep one (the torque is the motor's, "
                         f"current times torque constant)")
    values: dict[str, list[float]] = {name: [] for name in columns}
    for line, row in enumerate(rows, start=2):
        if not row or not any(x.strip() for x in row):
            continue
        if len(row) != len(header):
            raise InputError(f"{path}: line {line}: {len(row)} fields, expected {len(header)} as in the header")
        for name, (i, _) in columns.items():
            cell = row[i].strip()
            try:
                x = float(cell)
            except ValueError:
                raise InputError(f"{path}: line {line}, column '{header[i].strip()}': '{cell}' is not a number") \
                    from None
            if not math.isfinite(x):
                raise InputError(f"{path}: line {line}, column '{header[i].strip()}': {cell} (expected a finite "
                                 f"number)")
            values[name].append(x)
    log = {name: np.asarray(v) * columns[name][1] for name, v in values.items()}
    t = log[TIME]
    n = len(t)
    duration = float(t[-1] - t[0]) if n else 0.0
    if n < MIN_ROWS or duration < MIN_DURATION:
        raise InputError(f"{path}: {n} rows over {duration:.3g} s: too short to identify a servo (expected at least "
                         f"{MIN_ROWS} rows and {MIN_DURATION:g} s: the protocol's steps and sweep)")
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        k = int(back[0]) + 1
        raise InputError(f"{path}: line {_line_of(text, k)}: time {t[k]:.9g} s is not after the previous row's "
                         f"{t[k - 1]:.9g} s (time must increase)")
    h = float(np.median(np.diff(t)))
    if h > MAX_SAMPLE_INTERVAL:
        raise InputError(f"{path}: samples {h * 1e3:.3g} ms apart: too coarse for the servo's dynamics (expected at "
                         f"most {MAX_SAMPLE_INTERVAL * 1e3:g} ms)")
    spread = float(np.ptp(log[COMMAND]))
    if spread < MIN_COMMAND_RANGE:
        raise InputError(f"{path}: the command is constant (it spans {spread:.3g} rad): no excitation (expected the "
                         f"protocol's steps and sine sweep, spanning at least {MIN_COMMAND_RANGE:g} rad)")
    return log


def _line_of(text: str, data_row: int) -> int:
    """The file's line number of data row `data_row` (0: the first after the header),
    blank lines counted."""
    seen = -1
    for line, s in enumerate(text.splitlines(), start=1):
        if line == 1 or not s.strip():
            continue
        seen += 1
        if seen == data_row:
            return line
    return line
