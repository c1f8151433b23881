"""What a run has to say beyond its numbers: scenario events that fall after the end of
the run, and the FMUs' log messages of a status other than fmi2OK (summary.json's
`warnings`, printed by the CLI)."""
from __future__ import annotations

from typing import Iterable

from ...scenario import Scenario

#: kinds of FMU message kept in a summary (each with a count); more are counted, not listed
MAX_WARNINGS = 100


def scenario_warnings(sc: Scenario) -> list[dict]:
    """Scheduled changes and disturbances that start at or after the end of the run."""
    out = []
    for i, (d, spec) in enumerate(zip(sc.disturbances.items, sc.disturbance_specs)):
        if d.envelope.start >= sc.duration:
            out.append({"source": "scenario", "category": "after_end",
                        "message": f"{sc.source}: disturbance[{i}] ({spec.get('label', d.kind)}) starts at "
                                   f"{d.envelope.start:g} s, at or after the end of the run ({sc.duration:g} s): "
                                   "it has no effect"})
    for i, ch in enumerate(sc.schedule):
        if ch.time > 0 and ch.time >= sc.duration:
            what = ", ".join(f"{k} = {v}" for k, v in ch.changes.items())
            out.append({"source": "scenario", "category": "after_end",
                        "message": f"{sc.source}: cpg.schedule[{i}] ({what}) is at {ch.time:g} s, at or after the "
                                   f"end of the run ({sc.duration:g} s): it has no effect"})
    return out


class FMUWarnings:
    """The FMUs' logged messages of a status other than fmi2OK, deduplicated per
    (instance, status, category, message), with a count and the end time of the
    swimming period in which each was first seen."""

    def __init__(self, names: Iterable[str], fmus: Iterable):
        self.fmus = list(zip(names, fmus))
        self._seen = [(0, None)] * len(self.fmus)  # per FMU: messages read, the last one read
        self.entries: dict[tuple, dict] = {}
        self.dropped = 0

    def _new(self, i: int, msgs: list) -> list:
        n, last = self._seen[i]
        if len(msgs) >= n and (n == 0 or msgs[n - 1] is last):  # appended to since
            return msgs[n:]
        for j in range(len(msgs) - 1, -1, -1):  # the FMU dropped its oldest messages
            if msgs[j] is last:
                return msgs[j + 1:]
        return msgs

    def collect(self, t: float) -> None:
        for i, (name, f) in enumerate(self.fmus):
            msgs = getattr(f, "messages", None)
            if not msgs:
                continue
            new = self._new(i, msgs)
            self._seen[i] = (len(msgs), msgs[-1])
            for status, category, message in new:
                if status == "fmi2OK":
                    continue
                key = (name, status, category, message)
                if key in self.entries:
                    self.entries[key]["count"] += 1
                elif len(self.entries) < MAX_WARNINGS:
                    self.entries[key] = {"source": name, "status": status, "category": category,
                                         "message": message, "count": 1, "time": float(t)}
                else:
                    self.dropped += 1

    def list(self) -> list[dict]:
        out = list(self.entries.values())
        if self.dropped:
            out.append({"source": "robofish", "category": "warnings",
                        "message": f"{self.dropped} more FMU messages not listed (only {MAX_WARNINGS} kinds are kept)"})
        return out
