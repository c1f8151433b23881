"""A trace for a person or a spreadsheet: its description (`robofish trace info`) and a topic
as CSV (`robofish trace csv`), and the topics one may ask for.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .channels import CONTROLLER_CHANNEL, SIGNAL_GROUPS, SIGNALS_TOPIC
from .trace_reader import is_indexed, read_trace


def info(path: str | Path) -> str:
    """A human-readable description of a trace (robofish trace info)."""
    tr = read_trace(path)
    lines = [f"{tr.path}: {'complete, indexed' if tr.complete and is_indexed(path) else 'complete' if tr.complete else 'TRUNCATED'}"]
    if tr.error:
        lines.append(f"  read up to the last complete record ({tr.error})")
    for name, md in tr.metadata.items():
        lines.append(f"  metadata {name}:")
        for k, v in md.items():
            v = v.replace("\n", " | ")
            lines.append(f"    {k}: {v if len(v) < 200 else v[:197] + '...'}")
    lines.append(f"  {'topic':<16} {'schema':<34} {'encoding':<9} {'messages':>9}  time range (s)")
    for topic, ch in tr.channels.items():
        times = tr.records[topic][0]
        rng = f"{times[0] / 1e9:.3f} .. {times[-1] / 1e9:.3f}" if times else "-"
        lines.append(f"  {topic:<16} {ch['schema_name']:<34} {ch['encoding']:<9} {len(times):>9}  {rng}")
    by_channel: dict[str, list[str]] = {}
    for group, (channel, _fields) in tr.views.items():
        if group not in tr.channels:
            by_channel.setdefault(channel, []).append(group)
    for channel, groups in by_channel.items():
        lines.append(f"  groups of {channel}, read as topics (csv --topic): {', '.join(groups)}")
    return "\n".join(lines)


def format_number(x) -> str:
    """A number as the CSV writes it: 15 significant digits, shortest form ('15', '0.3',
    '1.25e-07'): what a double holds reliably, without the binary noise of unit
    conversions (14.999999999999998 -> 15); integers as they are."""
    if isinstance(x, (bool, np.bool_)):
        return str(bool(x))
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    return format(float(x), ".15g")


def to_csv(path: str | Path, topic: str, out=None) -> int:
    """Write one topic as CSV (array fields expand to name[1], name[2], ...; each column
    named with its unit, e.g. `theta[1] (rad)`); returns rows.  The columns number from 1,
    as the FMI variables do (ncpg.theta[1]); Foxglove's message paths into the same array
    count from 0 (/signals.theta[0] is this theta[1]: docs/foxglove.md, "Index bases")."""
    import csv
    import sys
    tr = read_trace(path)
    tab = tr.table(topic)
    units = tr.units(topic)

    def head(name: str, k: str) -> str:
        return f"{name} ({units[k]})" if units.get(k) else name
    header, cols = [], []
    for k, v in tab.items():
        if v.dtype == object:
            header.append(head(k, k))
            cols.append([json.dumps(x) if isinstance(x, (dict, list)) else
                         "" if x is None else format_number(x) if isinstance(x, (int, float)) else x for x in v])
        elif v.ndim == 2:
            for j in range(v.shape[1]):
                header.append(head(f"{k}[{j + 1}]", k))
                cols.append([format_number(x) for x in v[:, j].tolist()])
        else:
            header.append(head(k, k))
            cols.append([format_number(x) for x in v.tolist()])
    w = csv.writer(out or sys.stdout)
    w.writerow(header)
    n = len(cols[0]) if cols else 0
    for i in range(n):
        w.writerow([c[i] for c in cols])
    return n


def signal_topics() -> list[str]:
    return [g.topic for g in SIGNAL_GROUPS] + [SIGNALS_TOPIC, CONTROLLER_CHANNEL.topic]



__all__ = ["info", "to_csv", "format_number"]
