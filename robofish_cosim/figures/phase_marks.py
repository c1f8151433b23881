"""What happens when in a run, for its plots: each disturbance's onset and end (with its label,
its ramps shaded) and each scheduled CPG change, from a scenario's settings
(`Scenario.settings()`, which a trace also keeps in its metadata), drawn on time axes.

The envelope is scenario/disturbances.py's own (`Envelope.boundaries`): a disturbance ramps in over
`ramp` from `start` and, with an `end`, ramps out over `ramp` from `end` (gone at end + ramp)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from ..scenario.disturbances import Envelope

#: the schedule's keys, short, as the trace's log writes a command
_COMMAND_NAMES = {"amplitudes_deg": ("A", "deg"), "phase_lags_deg": ("lags", "deg"), "frequency": ("f", "Hz"),
                  "offsets_deg": ("offsets", "deg")}


@dataclass(frozen=True)
class Mark:
    """A labelled event line at `time` (s)."""
    time: float
    text: str


@dataclass(frozen=True)
class Ramp:
    """A disturbance ramping in or out between `start` and `stop` (s): shaded."""
    start: float
    stop: float
    text: str


@dataclass(frozen=True)
class PhaseMarks:
    lines: tuple[Mark, ...] = ()
    ramps: tuple[Ramp, ...] = ()

    def __bool__(self) -> bool:
        return bool(self.lines or self.ramps)

    def labels(self) -> list[tuple[float, str]]:
        """One text per event time (events at the same time on lines of their own), in time order."""
        by_time: dict[float, list[str]] = {}
        for m in self.lines:
            by_time.setdefault(round(m.time, 9), []).append(m.text)
        return [(t, "\n".join(texts)) for t, texts in sorted(by_time.items())]


def _number(v: Any) -> str:
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(format(float(x), ".4g") for x in v) + "]"
    return format(float(v), ".4g")


def _change_text(change: Mapping[str, Any]) -> str:
    parts = []
    for k, v in change.items():
        if k == "time":
            continue
        name, unit = _COMMAND_NAMES.get(k, (k, ""))
        parts.append(f"{name} = {_number(v)}{' ' + unit if unit else ''}")
    return "CPG: " + ", ".join(parts) if parts else "CPG change"


def phase_marks(settings: Mapping[str, Any]) -> PhaseMarks:
    """The events of a run with these settings (`disturbances`: the scenario's disturbance tables,
    `schedule`: its CPG changes, `duration`), those inside [0, duration]."""
    duration = float(settings.get("duration", math.inf))
    lines: list[Mark] = []
    ramps: list[Ramp] = []
    for spec in settings.get("disturbances", ()) or ():
        label = str(spec.get("label", spec.get("type", "disturbance")))
        end = spec.get("end")
        envelope = Envelope(float(spec.get("start", 0.0)), float(spec.get("ramp", 0.0)),
                            None if end is None else float(end))
        ramp, corners = envelope.ramp, envelope.boundaries()  # in: corners[0:2], out: corners[2:4]
        lines.append(Mark(corners[0], f"{label}" + (f"\n(in over {ramp:g} s)" if ramp > 0 else "")))
        if len(corners) > 2:
            lines.append(Mark(corners[2], f"{label} ends" + (f"\n(out over {ramp:g} s)" if ramp > 0 else "")))
        if ramp > 0:
            ramps += [Ramp(a, b, f"{label} ramps {way}") for (a, b), way in
                      zip(zip(corners[::2], corners[1::2]), ("in", "out"))]
    for change in settings.get("schedule", ()) or ():
        if float(change.get("time", 0.0)) > 0:
            lines.append(Mark(float(change["time"]), _change_text(change)))
    return PhaseMarks(tuple(m for m in lines if 0 <= m.time <= duration),
                      tuple(r for r in ramps if r.start < duration))


def draw_phase_marks(axes, marks: PhaseMarks, boundaries=()) -> None:
    """Lines at every event and at both ends of every ramp (the summary's phase boundaries; and
    at `boundaries`, unlabelled) on every axis, ramps shaded; the events' labels written once,
    along their lines in the top axis."""
    from matplotlib.transforms import blended_transform_factory
    times = sorted({round(m.time, 9) for m in marks.lines} | {round(b, 9) for b in boundaries}
                   | {round(x, 9) for r in marks.ramps for x in (r.start, r.stop)})
    for ax in axes:
        for b in times:
            if b > 0:
                ax.axvline(b, color="k", lw=0.6, ls=":")
        for r in marks.ramps:
            ax.axvspan(r.start, r.stop, color="0.6", alpha=0.25, lw=0)
    if not len(axes):
        return
    top = axes[0]
    where = blended_transform_factory(top.transData, top.transAxes)
    for t, text in marks.labels():
        top.text(t, 0.97, text, transform=where, rotation=90, ha="left", va="top", fontsize=6.5, linespacing=1.0,
                 color="0.15", bbox=dict(boxstyle="square,pad=0.1", fc="white", ec="none", alpha=0.7),
                 gid="phase-label", zorder=6)  # above the legend
