"""The swimming metrics of `task.metrics` in the trace: two signal channels of their own.

    /metrics/point   robofish/msg/MetricPoint (CDR, at the 3D scene's rate, 20 Hz: a
                     channel for plots and the viewer; the per-period metrics below are
                     taken from every step):
                     v_imu        lateral velocity at the IMU's point, v + r d (head frame,
                                  to port; d = imu_distance ahead of the head's centre of
                                  mass, in the channel's metadata), m/s
                     tail_tip[2]  world position of the caudal fin's trailing edge, m
    /metrics/period  robofish/msg/MetricPeriod (CDR), one message at the end of each whole
                     swimming period (never decimated), the metrics of that period as a
                     summary's phase has them (`task.metrics.swim_metrics`): net_speed,
                     speed_through_water (m/s), head_yaw_amplitude_deg (deg),
                     lateral_velocity_range_imu (m/s), tail_excursion (m),
                     tail_excursion_body_lengths (1), strouhal_number (1; NaN when the
                     fish does not move through the water), mean_power,
                     mean_positive_power, mean_dissipated_power (W), cost_of_transport (1,
                     on the basis of the channel's metadata `cost_of_transport_basis`),
                     with servos mean_electrical_power (W) and saturation_fraction[4] (1)

Both are computed from the master's recorded rows, so a trace holds what the summary
reads; they are written when the trace flushes a chunk (`MetricChannels`).
"""
from __future__ import annotations

import json
from typing import Mapping

import numpy as np

from ..cosim.body import BodyGeometry
from ..cosim.fish import swim_input_signals, swim_inputs
from ..task.metrics import SwimInputs, point_lateral_velocity
from ..task.period_metrics import swim_metrics_per_period
from ..task.span_metrics import spans_metrics
from .channels import Column
from .trace import TraceWriter

POINT_TOPIC, POINT_SCHEMA = "/metrics/point", "robofish/msg/MetricPoint"
PERIOD_TOPIC, PERIOD_SCHEMA = "/metrics/period", "robofish/msg/MetricPeriod"

#: /metrics/period's fields: summary key, size, unit, description
PERIOD_FIELDS = (
    ("net_speed", 1, "m/s", "head displacement over the period / its duration"),
    ("speed_through_water", 1, "m/s", "the same relative to the water"),
    ("head_yaw_amplitude_deg", 1, "deg", "half the range of the heading over the period, steady turn taken off"),
    ("lateral_velocity_range_imu", 1, "m/s", "range of the lateral velocity at the IMU's point"),
    ("tail_excursion", 1, "m", "peak-to-peak lateral excursion of the tail tip across the path"),
    ("tail_excursion_body_lengths", 1, "1", "tail_excursion / body length"),
    ("strouhal_number", 1, "1", "tail_excursion * f / speed_through_water"),
    ("mean_power", 1, "W", "mean mechanical power of the joints (work integrals)"),
    ("mean_positive_power", 1, "W", "mean positive mechanical power of the joints"),
    ("mean_dissipated_power", 1, "W", "mean power lost to the water"),
    ("cost_of_transport", 1, "1", "energy / (m g distance through the water)"),
)
SERVO_FIELDS = (
    ("mean_electrical_power", 1, "W", "mean electrical power of the four servos"),
    ("saturation_fraction", 4, "1", "fraction of the period each servo was at its torque limit"),
)


class MetricChannels:
    """Declares /metrics/point and /metrics/period on a writer and feeds them.

    The rows are the ones the writer is given (`TraceWriter.write_rows`), the periods'
    ends come with `end_period`; both channels are written when the trace flushes a
    chunk (and when it closes), in one pass over the rows since: the period metrics of a
    whole chunk cost a handful of numpy calls (`swim_metrics_per_period`) instead of some
    hundred for each period.  A period's metrics go with the chunk after its last row at
    the latest (a chunk that fills up within the period's last rows is flushed before the
    period is known to have ended): a killed run's trace may have a period's rows and not
    yet its metrics."""

    def __init__(self, writer: TraceWriter, index: Mapping[str, int], geometry: BodyGeometry, mass: float,
                 imu_distance: float, point_every: int = 1):
        self.writer, self.geometry = writer, geometry
        names = swim_input_signals(index)  # the columns kept: what swim_inputs reads
        self._columns = np.array([index[n] for n in names])
        self.index = {n: i for i, n in enumerate(names)}
        self.point_every = max(1, int(point_every))  # steps between /metrics/point messages
        self.mass, self.imu_distance = float(mass), float(imu_distance)
        self.servo = "servo.electrical_energy[1]" in self.index
        self.fields = PERIOD_FIELDS + (SERVO_FIELDS if self.servo else ())
        self._steps: list[np.ndarray] = []  # rows kept from the last call on: from the end of the last period
        self._t: list[np.ndarray] = []
        self._rows: list[np.ndarray] = []
        self._periods: list[tuple[int, int, float]] = []  # (last step, steps, frequency) since the last call
        self._points_to = -1  # the last step /metrics/point has had
        writer.add_signal_channel(POINT_TOPIC, POINT_SCHEMA, "Lateral velocity at the IMU's point, tail tip", [
            Column("v_imu", 1, "m/s", f"lateral velocity (head frame, to port) {self.imu_distance:g} m ahead of "
                                      "the head's centre of mass, v + r d"),
            Column("tail_tip", 2, "m", "world x, y of the caudal fin's trailing edge")])
        writer.add_signal_channel(PERIOD_TOPIC, PERIOD_SCHEMA, "Swimming metrics of each whole period",
                                  [Column(*f) for f in self.fields], decimated=False)
        writer.add_metadata("metrics", {"imu_distance": json.dumps(self.imu_distance),
                                        "body_length": json.dumps(geometry.length), "fish_mass": json.dumps(self.mass),
                                        "cost_of_transport_basis": "electrical" if self.servo
                                        else "positive_mechanical"})
        writer.on_rows(self.write_rows)

    def end_period(self, step: int, steps: int, frequency: float) -> None:
        """The `steps` steps up to `step` were one whole period at `frequency` (Hz)."""
        self._periods.append((int(step), int(steps), float(frequency)))

    def write_rows(self, steps: np.ndarray, t: np.ndarray, rows: np.ndarray) -> None:
        """/metrics/point and /metrics/period for the master's rows of `steps` (times `t`),
        consecutive with the ones before, and the periods that ended since the last call."""
        if len(rows):  # (copies: the writer reuses its arrays)
            self._steps.append(np.array(steps))
            self._t.append(np.array(t, float))
            self._rows.append(rows[:, self._columns])
        elif not self._periods:
            return  # nothing new
        if not self._rows:
            return
        steps, t, rows = np.concatenate(self._steps), np.concatenate(self._t), np.concatenate(self._rows)
        periods, self._periods = self._periods, []
        # keep the rows from the end of the last period on (all of them if none ended): the next one's
        keep = int(np.searchsorted(steps, periods[-1][0])) if periods else 0
        self._steps, self._t, self._rows = [steps[keep:]], [t[keep:]], [rows[keep:]]
        s = swim_inputs(t, rows, self.index, self.geometry)
        new = (steps > self._points_to) & (steps % self.point_every == 0)
        if np.any(new):
            values = np.column_stack([point_lateral_velocity(s.v[new], s.r[new], self.imu_distance),
                                      s.tip_x[new], s.tip_y[new]])
            self.writer.write_signals(POINT_TOPIC, steps[new], t[new], values)
        self._points_to = int(steps[-1])
        groups: list[list[tuple[int, int, float]]] = []  # consecutive periods of the same steps and frequency
        for p in periods:
            g = groups[-1] if groups else None
            if g and p[1:] == g[-1][1:] and p[0] - p[1] == g[-1][0]:
                g.append(p)
            else:
                groups.append([p])
        if groups:
            values = np.vstack([self._period_values(s, steps, g) for g in groups])
            ends = np.array([p[0] for p in periods])
            self.writer.write_signals(PERIOD_TOPIC, ends, t[np.searchsorted(steps, ends)], values)

    def _period_values(self, s: SwimInputs, rows_steps: np.ndarray,
                       periods: list[tuple[int, int, float]]) -> np.ndarray:
        """/metrics/period's values (a row each) of consecutive periods (last step, steps,
        frequency) of the same steps and frequency, from the samples `s` of `rows_steps`."""
        (end, steps, frequency), ends = periods[0], np.searchsorted(rows_steps, [p[0] for p in periods])
        if ends[0] < steps or rows_steps[ends[0] - steps] != end - steps:  # (rows not from one master's steps)
            raise ValueError(f"/metrics/period: the trace has no row of step {end - steps}, where the period of "
                             f"{steps} steps ending at step {end} started")
        window = s.take(slice(ends[0] - steps, ends[-1] + 1))
        args = (frequency, self.mass, self.geometry.length, self.imu_distance)
        m = swim_metrics_per_period(window, steps, *args)
        if m is None:  # not a whole number of steps: swim_metrics of each, in one pass
            k = np.arange(len(ends))
            each = spans_metrics(window, k * steps, (k + 1) * steps, [frequency] * len(ends), *args[1:])
            m = {name: np.array([np.nan if e.get(name) is None else e[name] for e in each], float)
                 for name, _, _, _ in self.fields}
        return np.column_stack([np.asarray(m[name], float).reshape(len(ends), size)
                                for name, size, _, _ in self.fields])

