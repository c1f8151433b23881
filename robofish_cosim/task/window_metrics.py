"""The swimming metrics of K windows at once, each at most one whole period long: one pass
of numpy calls over all of them (`stacked_window_metrics`), where `swim_metrics`
(task/metrics.py) takes some hundred calls per window.  The windows are a `SwimInputs`
whose arrays have a leading window axis: t (K, n), x (K, n), work (K, n, 4), ...; each
window's first sample at its start.  Used by the env for its measured windows (a batched
env's N windows in one pass: `window_metrics_dicts`) and by the trace for every period
of a run (`task.period_metrics`).

The same definitions as `swim_metrics` (its docstring and task/metrics.py's module doc),
for the windows it measures over at most one period: n = 1 whole period from t0 to
t1 = t0 + T (values at t1 interpolated linearly between samples), or the window as it is
when it is shorter (n = 0).  A per-period quantity is then the quantity of the one
period.  The two agree to round-off (tests/test_window_metrics.py).  Every row is
computed by itself (elementwise operations and reductions along each row), so a window's
figures do not depend on the windows stacked with it.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from .metrics import DEFAULT_IMU_DISTANCE, SwimInputs, point_lateral_velocity
from .paper import G

#: keys whose value is None in `swim_metrics` where the speed through the water is ~0
NONE_WHEN_STILL = ("strouhal_number", "cost_of_transport", "cost_of_transport_mechanical",
                   "cost_of_transport_electrical")
#: per-joint keys (lists of 4 in `swim_metrics`)
PER_JOINT_KEYS = ("mean_joint_power", "mean_joint_electrical_power", "saturation_fraction", "max_thermal_load")


def stack(windows: Sequence[SwimInputs]) -> SwimInputs:
    """One `SwimInputs` of windows with the same number of samples and the same signals."""
    fields = SwimInputs.__dataclass_fields__
    if len(windows) == 1:  # (views: nothing copied)
        return SwimInputs(**{k: None if (a := getattr(windows[0], k)) is None else np.asarray(a, float)[None]
                             for k in fields})
    return SwimInputs(**{k: None if getattr(windows[0], k) is None else
                         np.stack([np.asarray(getattr(w, k), float) for w in windows]) for k in fields})


def whole_periods(t: np.ndarray, frequency: float) -> np.ndarray:
    """Whole periods in each window (K,), as `Window.of` counts them (1 without a frequency)."""
    t = np.asarray(t, float)
    if not frequency > 0:
        return np.ones(len(t), dtype=np.int64)
    return np.floor((t[:, -1] - t[:, 0]) / (1.0 / frequency) + 1e-9).astype(np.int64)


def stacked_window_metrics(s: SwimInputs, frequency: float, mass: float, body_length: float,
                           imu_distance: float = DEFAULT_IMU_DISTANCE) -> dict[str, np.ndarray] | None:
    """The keys of `swim_metrics` for each of the K stacked windows of `s`, as arrays (K,)
    or (K, 4) (NaN where `swim_metrics` says None); None when a window holds more than one
    whole period (take `swim_metrics` of it) or fewer than two samples."""
    t = np.asarray(s.t, float)
    if t.ndim != 2 or t.shape[1] < 2:
        return None
    periods = whole_periods(t, frequency)
    if np.any(periods > 1):
        return None
    t0, tl = t[:, 0], t[:, -1]
    period = 1.0 / frequency if frequency > 0 else tl - t0
    t1 = np.where(periods == 1, t0 + period, tl)
    duration = t1 - t0
    tol = 1e-9 * np.maximum(1.0, np.abs(t1))
    inside = (t >= (t0 - 1e-9 * np.maximum(1.0, np.abs(t0)))[:, None]) & (t <= (t1 + tol)[:, None])
    # t1 between samples j and j + 1 (weight w of j + 1), as np.interp has it
    j = np.clip(np.sum(t <= t1[:, None], axis=1) - 1, 0, t.shape[1] - 2)
    rows = np.arange(len(t))
    w = np.clip((t1 - t[rows, j]) / (t[rows, j + 1] - t[rows, j]), 0.0, 1.0)

    def at_t1(a) -> np.ndarray:
        a = np.asarray(a, float)
        ww = w if a.ndim == 2 else w[:, None]
        return (1.0 - ww) * a[rows, j] + ww * a[rows, j + 1]

    def rate(cumulative) -> np.ndarray:  # mean rate of a running integral over the window
        c = np.asarray(cumulative, float)
        return (at_t1(c) - c[:, 0]) / (duration if c.ndim == 2 else duration[:, None])

    everywhere = bool(inside.all())  # (the common case: no sample after t1)

    def ptp_inside(a: np.ndarray) -> np.ndarray:
        if everywhere:
            return a.max(axis=1) - a.min(axis=1)
        return np.where(inside, a, -np.inf).max(axis=1) - np.where(inside, a, np.inf).min(axis=1)

    later = inside[:, 1:]
    count = later.sum(axis=1)

    def mean_after_start(a) -> np.ndarray:  # mean over the samples inside after the first (all of a short one)
        a = np.asarray(a, float)
        if everywhere:
            return a[:, 1:].sum(axis=1) / count
        return np.where(count > 0, np.where(later, a[:, 1:], 0.0).sum(axis=1) / np.maximum(count, 1),
                        a.mean(axis=1))

    def detrended(a: np.ndarray) -> np.ndarray:  # minus the chord from its value at t0 to its value at t1
        a0 = a[:, :1]
        return a - (a0 + (at_t1(a)[:, None] - a0) * (t - t0[:, None]) / duration[:, None])

    x, y = np.asarray(s.x, float), np.asarray(s.y, float)
    dx, dy = at_t1(x) - x[:, 0], at_t1(y) - y[:, 0]
    cx, cy = np.asarray(s.current_x, float), np.asarray(s.current_y, float)
    water = [np.zeros(len(t)), np.zeros(len(t))]
    if np.any(cx) or np.any(cy):  # the trapezoid rule over the samples strictly inside, from t0 to t1
        before_t1 = t < t1[:, None]
        for n, c in enumerate((cx, cy)):
            ts = np.concatenate([np.where(before_t1, t, t1[:, None]), t1[:, None]], axis=1)
            cs = np.concatenate([np.where(before_t1, c, at_t1(c)[:, None]), at_t1(c)[:, None]], axis=1)
            water[n] = np.trapezoid(cs, ts, axis=1)
    through = np.hypot(dx - water[0], dy - water[1]) / duration
    moving = through > 1e-9
    per_speed = np.where(moving, 1.0 / np.where(moving, through, 1.0), np.nan)
    moved = np.hypot(dx, dy)
    psi = np.asarray(s.psi, float)
    heading = np.where(inside, psi, 0.0).sum(axis=1) / inside.sum(axis=1)  # where the head did not move
    step_on = moved > 1e-9
    ex = np.where(step_on, dx / np.where(step_on, moved, 1.0), np.cos(heading))
    ey = np.where(step_on, dy / np.where(step_on, moved, 1.0), np.sin(heading))
    lateral = -np.asarray(s.tip_x, float) * ey[:, None] + np.asarray(s.tip_y, float) * ex[:, None]
    excursion = ptp_inside(detrended(lateral))
    joint_power = rate(s.work)
    positive = np.sum(rate(s.positive_work), axis=1)
    v = np.asarray(s.v, float)
    m = {"mean_forward_speed": mean_after_start(s.u),
         "lateral_velocity_range": ptp_inside(v),
         "mean_ground_velocity": np.stack([mean_after_start(s.vx), mean_after_start(s.vy)], axis=1),
         "net_speed": moved / duration, "speed_through_water": through,
         "imu_distance": np.full(len(t), float(imu_distance)),
         "lateral_velocity_range_imu": ptp_inside(point_lateral_velocity(v, s.r, imu_distance)),
         "head_yaw_amplitude_deg": np.degrees(0.5 * ptp_inside(detrended(psi))),
         "tail_excursion": excursion, "tail_excursion_body_lengths": excursion / body_length,
         "strouhal_number": excursion * frequency * per_speed,
         "mean_power": np.sum(joint_power, axis=1), "mean_joint_power": joint_power,
         "mean_positive_power": positive, "mean_dissipated_power": rate(s.hydro_work),
         "cost_of_transport_mechanical": positive * per_speed / (mass * G), "periods_measured": periods}
    m["cost_of_transport"] = m["cost_of_transport_mechanical"]
    if s.electrical_energy is not None:
        per_servo = rate(s.electrical_energy)
        m["mean_electrical_power"] = np.sum(per_servo, axis=1)
        m["mean_joint_electrical_power"] = per_servo
        m["cost_of_transport_electrical"] = m["mean_electrical_power"] * per_speed / (mass * G)
        m["cost_of_transport"] = m["cost_of_transport_electrical"]
    if s.saturated_time is not None:
        m["saturation_fraction"] = rate(s.saturated_time)
    if s.thermal_load is not None:
        m["max_thermal_load"] = np.max(np.where(inside[:, :, None], np.asarray(s.thermal_load, float), -np.inf),
                                       axis=1)
    return m


def window_metrics_dicts(windows: Sequence[SwimInputs], frequency: float, mass: float, body_length: float,
                         imu_distance: float = DEFAULT_IMU_DISTANCE) -> list[dict[str, Any]] | None:
    """`swim_metrics` of each window (the same keys and types: floats, lists of 4, None),
    all in one `stacked_window_metrics` pass; None where that cannot take them."""
    if not windows or len({len(w.t) for w in windows}) != 1 or \
            len({tuple(getattr(w, k) is None for k in SwimInputs.__dataclass_fields__) for w in windows}) != 1:
        return None
    m = stacked_window_metrics(stack(windows), frequency, mass, body_length, imu_distance)
    if m is None:
        return None
    basis = "electrical" if windows[0].electrical_energy is not None else "positive_mechanical"
    out = []
    for k in range(len(windows)):
        d: dict[str, Any] = {}
        for key, a in m.items():
            v = a[k]
            if key in PER_JOINT_KEYS or key == "mean_ground_velocity":
                d[key] = [float(x) for x in v]
            elif key == "periods_measured":
                d[key] = int(v)
            elif key in NONE_WHEN_STILL and not np.isfinite(v):
                d[key] = None
            else:
                d[key] = float(v)
        d["cost_of_transport_basis"] = basis
        out.append(d)
    return out
