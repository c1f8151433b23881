"""A scenario's disturbances in the trace: their own signal channel and lines on /log.

    /disturbance   robofish/msg/Disturbance (CDR, at the signal channels' rate):
                   strength[n]    each disturbance's envelope, 0 (off) .. 1 (full), in the
                                  scenario's order (the channel's metadata `labels` names them)
                   efficiency[4]  (scenarios with an actuator fault) the fraction of its
                                  commanded amplitude each joint reaches
    /log           a line when each disturbance starts, reaches full strength, ends and is
                   gone (warning for an actuator fault, info for a current)

Values are those in effect during the step that ends at the message time (the
disturbance hook sets them at the step's start), the same convention as /cpg/command
and /current: on /cpg/command, amplitude_deg[i] = commanded amplitude x efficiency[i]
at the same message time.  Works on the scenario's `Disturbances` (and their specs) by
their attributes: this module imports nothing of the scenario layer.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from ..task.paper import JOINTS
from .channels import Column
from .trace import TraceWriter

TOPIC = "/disturbance"
SCHEMA = "robofish/msg/Disturbance"


def _label(item, spec: dict) -> str:
    return str(spec.get("label") or item.kind)


def _detail(item) -> str:
    kind = item.kind
    if kind == "actuator_fault":
        return f"joint {item.joint} reaches {100 * item.efficiency:g} % of its commanded amplitude"
    if kind == "servo_fault":
        what = (["stuck"] if item.stuck else []) + \
            ([f"{100 * item.stall_torque_factor:g} % of its torque"] if item.stall_torque_factor != 1 else []) + \
            ([f"{100 * item.speed_factor:g} % of its speed"] if item.speed_factor != 1 else [])
        return f"servo of joint {item.joint}: {', '.join(what) or 'no change'}"
    if kind == "current":
        return f"uniform current ({item.velocity[0]:g}, {item.velocity[1]:g}) m/s"
    if kind == "cross_current":
        return f"cross current {item.speed:g} m/s (to port)"
    if kind == "gust":
        return f"gusts ({item.amplitude[0]:g}, {item.amplitude[1]:g}) m/s at {item.frequency:g} Hz"
    if kind == "turbulence":
        return f"turbulence sigma {item.sigma:g} m/s, correlation time {item.correlation_time:g} s"
    return kind


class DisturbanceTrace:
    """Declares /disturbance on a writer and feeds it (with the /log lines) run by run."""

    def __init__(self, writer: TraceWriter, disturbances, specs: Sequence[dict], comm_step: float,
                 start_time: float = 0.0):
        self.writer = writer
        self.disturbances = disturbances
        self.comm_step, self.start_time = comm_step, start_time
        items = list(disturbances.items)
        specs = list(specs) + [{}] * (len(items) - len(specs))
        self.labels = [_label(d, s) for d, s in zip(items, specs)]
        self.has_faults = bool(getattr(disturbances, "faults", []))
        columns = [Column("strength", len(items), "1",
                          "envelope of each disturbance, 0 (off) to 1 (full): " + "; ".join(self.labels))]
        if self.has_faults:
            columns.append(Column("efficiency", JOINTS, "1",
                                  "fraction of its commanded amplitude each joint reaches (actuator faults)"))
        writer.add_signal_channel(TOPIC, SCHEMA, "What the scenario's disturbances do", columns)
        self.events: list[tuple[float, str, str, str]] = []  # (time, level, name, message), in time order
        for d, label in zip(items, self.labels):
            env, level = d.envelope, "warning" if d.kind in ("actuator_fault", "servo_fault") else "info"
            ramp = env.ramp
            self.events.append((env.start, level, label, f"{label} starts: {_detail(d)}"
                                + (f" (ramping up over {ramp:g} s)" if ramp > 0 else "")))
            if ramp > 0:
                self.events.append((env.start + ramp, level, label, f"{label} at full strength"))
            if env.end is not None:
                self.events.append((env.end, "info", label, f"{label} ends"
                                    + (f" (ramping down over {ramp:g} s)" if ramp > 0 else "")))
                if ramp > 0:
                    self.events.append((env.end + ramp, "info", label, f"{label} gone"))
        self.events.sort(key=lambda e: e[0])

    @classmethod
    def for_scenario(cls, writer: TraceWriter, scenario: Any, comm_step: float,
                     start_time: float = 0.0) -> "DisturbanceTrace | None":
        if not scenario.disturbances:
            return None
        return cls(writer, scenario.disturbances, scenario.disturbance_specs, comm_step, start_time)

    def feed(self, step_index: np.ndarray, t: np.ndarray) -> None:
        """The steps `step_index` ending at times `t`: their values and the events up to t[-1]."""
        t = np.asarray(t, float)
        if len(t) == 0:
            return
        while self.events and self.events[0][0] <= t[-1] + 1e-9:
            when, level, name, message = self.events.pop(0)
            self.writer.write_log(when, level, name, message)
        # the hook sets step k's values from the time at its start, start + k h (as here, to the bit)
        at = self.start_time + np.maximum(np.asarray(step_index) - 1, 0) * self.comm_step
        items = self.disturbances.items
        values = [np.column_stack([d.envelope(at)[0] for d in items])]
        if self.has_faults:
            values.append(self.disturbances.efficiency(at))
        self.writer.write_signals(TOPIC, step_index, t, np.concatenate(values, axis=1))
