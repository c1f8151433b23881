"""docs/data/results_seeds.csv: one row per (configuration, method, seed) of the optima
(`optima.optimum_of`, `optima.initial_row`), written atomically and read back (lists: one
column per joint; the long swim's figures in long_* columns; the convergence curve)."""
from __future__ import annotations

import csv
from pathlib import Path
from typing import Any, Mapping, Sequence

from ...errors import InputError
from ...task.paper import JOINTS
from .optima import LONG_KEYS

#: Per-seed CSV columns (lists: one column per joint).
CSV_COLUMNS = ("configuration", "method", "seed", "evaluations", "search_reward", "reward", "mean_u", "net_speed",
               "v_range", "head_yaw_amplitude_deg", "strouhal_number", "tail_excursion_body_lengths",
               "mean_positive_power", "mean_dissipated_power", "mean_electrical_power", "cost_of_transport_mechanical",
               "cost_of_transport_electrical", "gain_last_third", "wall_time")
CSV_LIST_COLUMNS = {"amplitudes_deg": JOINTS, "phase_lags_deg": JOINTS - 1, "joint_amplitude_deg": JOINTS,
                    "saturation_fraction": JOINTS, "thermal_equilibrium": JOINTS, "thermal_load": JOINTS}
#: The long swim's columns: long_KEY (lists: long_KEY[i]).
LONG_LIST = {"saturation_fraction": JOINTS, "thermal_load": JOINTS, "thermal_equilibrium": JOINTS,
             "joint_amplitude_deg": JOINTS}
#: The best reward found so far after each episode's worth of evaluations, space-separated.
CURVE_COLUMN = "curve"
_TEXT_COLUMNS = ("configuration", "method")
_INT_COLUMNS = ("seed", "evaluations")


def csv_header() -> list[str]:
    head = list(CSV_COLUMNS[:3])
    head += [f"{k}[{i}]" for k, n in CSV_LIST_COLUMNS.items() for i in range(1, n + 1)]
    head += list(CSV_COLUMNS[3:])
    for k in LONG_KEYS:
        head += [f"long_{k}[{i}]" for i in range(1, LONG_LIST[k] + 1)] if k in LONG_LIST else [f"long_{k}"]
    return head + [CURVE_COLUMN]


def csv_row(r: Mapping[str, Any]) -> dict[str, Any]:
    row = {k: r.get(k) for k in CSV_COLUMNS}
    for k, n in CSV_LIST_COLUMNS.items():
        vals = r.get(k) or [None] * n
        row.update({f"{k}[{i}]": vals[i - 1] for i in range(1, n + 1)})
    long = r.get("long") or {}
    for k in LONG_KEYS:
        if k in LONG_LIST:
            vals = long.get(k) or [None] * LONG_LIST[k]
            row.update({f"long_{k}[{i}]": vals[i - 1] for i in range(1, LONG_LIST[k] + 1)})
        else:
            row[f"long_{k}"] = long.get(k)
    row[CURVE_COLUMN] = " ".join(repr(float(x)) for x in r.get("curve") or [])
    return {k: "" if v is None else v for k, v in row.items()}


def write_seed_csv(rows: Sequence[Mapping[str, Any]], path: str | Path) -> Path:
    """One row per (configuration, method, seed), written atomically."""
    from ...outputs import atomic_path
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, csv_header())
            w.writeheader()
            for r in rows:
                w.writerow(csv_row(r))
    return Path(path)


def read_seed_csv(path: str | Path) -> list[dict[str, Any]]:
    """The rows `write_seed_csv` wrote, as `optimum_of` and `initial_row` return them (an
    empty cell: None; a column this version does not write is refused, naming the file)."""
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        unknown = sorted(set(reader.fieldnames or ()) - set(csv_header()))
        missing = sorted(set(("configuration", "method", "seed")) - set(reader.fieldnames or ()))
        if unknown or missing:
            raise InputError(f"{path}: columns {unknown or missing} {'unknown' if unknown else 'missing'}: expected "
                             "the columns studies/results.py writes (regenerate the file with it)")
        raw = list(reader)

    def value(text: str, key: str):
        if text == "":
            return None
        if key in _TEXT_COLUMNS:
            return text
        return int(text) if key in _INT_COLUMNS else float(text)

    def joints(r, prefix: str, n: int):
        vals = [r.get(f"{prefix}[{i}]", "") for i in range(1, n + 1)]
        return None if all(v == "" for v in vals) else [float(v) for v in vals]
    rows = []
    for r in raw:
        row: dict[str, Any] = {k: value(r.get(k, ""), k) for k in CSV_COLUMNS}
        row.update({k: joints(r, k, n) for k, n in CSV_LIST_COLUMNS.items()})
        long = {k: joints(r, f"long_{k}", LONG_LIST[k]) if k in LONG_LIST else value(r.get(f"long_{k}", ""), k)
                for k in LONG_KEYS}
        row["long"] = long if any(v is not None for v in long.values()) else None
        row["curve"] = [float(x) for x in r.get(CURVE_COLUMN, "").split()]
        rows.append(row)
    return rows
