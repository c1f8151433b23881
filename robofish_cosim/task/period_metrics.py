"""Every period's swimming metrics at once (a trace's /metrics/period): `swim_metrics`
(task/metrics.py) of each of a run's consecutive windows, vectorised over the windows."""
from __future__ import annotations

import numpy as np

from .metrics import DEFAULT_IMU_DISTANCE, SwimInputs, point_lateral_velocity
from .paper import G


#: the keys of `swim_metrics_per_period`: the metrics that describe one period by itself
PER_PERIOD_KEYS = ("net_speed", "speed_through_water", "head_yaw_amplitude_deg", "lateral_velocity_range_imu",
                   "tail_excursion", "tail_excursion_body_lengths", "strouhal_number", "mean_power",
                   "mean_positive_power", "mean_dissipated_power", "cost_of_transport", "mean_electrical_power",
                   "saturation_fraction")


def swim_metrics_per_period(s: SwimInputs, length: int, frequency: float, mass: float, body_length: float,
                            imu_distance: float = DEFAULT_IMU_DISTANCE) -> dict[str, np.ndarray] | None:
    """`swim_metrics` of each of the K consecutive windows of `length` steps in `s` (window
    k: samples k length .. (k + 1) length), in one pass of numpy calls for all of them
    rather than some hundred calls for each: a trace's /metrics/period.  The keys of
    `PER_PERIOD_KEYS` (the servo ones when `s` has servos), each (K,) or (K, 4) (per
    joint), NaN where `swim_metrics` has None.  Only for windows that are at most one
    whole period ending on their last sample, as the periods of a run are when the period
    is a whole number of steps; None for any other (the caller takes `swim_metrics` of
    each window)."""
    t = np.asarray(s.t, float)
    k = (len(t) - 1) // length if length > 0 else 0
    if k < 1:
        return None
    i0 = np.arange(k) * length
    i1 = i0 + length
    t0, tl = t[i0], t[i1]
    if frequency > 0:  # as Window.of: n whole periods from t0; at most one, ending on the last sample
        period = 1.0 / frequency
        n = np.floor((tl - t0) / period + 1e-9)
        t1 = np.where(n == 1, t0 + period, tl)
        # the period's end on the last sample to round-off (swim_metrics would interpolate elsewhere)
        if np.any(n > 1) or np.any(np.abs(t1 - tl) > 16 * np.spacing(np.maximum(1.0, tl))):
            return None
    else:
        t1 = tl
    duration = t1 - t0  # (each step as swim_metrics takes it, so that the two agree to round-off)
    early = t1 < tl  # the period ends a hair before the last sample: swim_metrics interpolates there
    weight = (t1 - t[i1 - 1]) / (t[i1] - t[i1 - 1])

    def at_end(a) -> np.ndarray:  # values at t1, as np.interp (1-D) and _at (n x k) give them in the window
        a = np.asarray(a, float)
        if a.ndim == 1:
            return np.where(early, np.interp(t1, t, a), a[i1])
        w = weight[:, None]
        return np.where(early[:, None], (1.0 - w) * a[i1 - 1] + w * a[i1], a[i1])

    def windows(a) -> np.ndarray:  # (K, length + 1) or (K, 4, length + 1): each window's samples
        return np.lib.stride_tricks.sliding_window_view(np.asarray(a, float), length + 1, axis=0)[::length][:k]

    def rate(cumulative) -> np.ndarray:  # mean_rate of a running integral in each window
        c = np.asarray(cumulative, float)
        return (at_end(c) - c[i0]) / (duration[:, None] if c.ndim > 1 else duration)

    wt = windows(t)

    def detrended_range(w: np.ndarray, end: np.ndarray) -> np.ndarray:  # ptp of `_detrended` in each window
        va = w[:, :1]
        return np.ptp(w - (va + (end[:, None] - va) * (wt - t0[:, None]) / duration[:, None]), axis=1)

    x, y = np.asarray(s.x, float), np.asarray(s.y, float)
    dx, dy = at_end(x) - x[i0], at_end(y) - y[i0]
    water = []
    for c in (s.current_x, s.current_y):  # water_displacement: the trapezoid rule from t0 to t1
        c = np.asarray(c, float)
        ts, cs = wt.copy(), windows(c).copy()
        ts[:, -1], cs[:, -1] = np.where(early, t1, tl), at_end(c)
        water.append(np.trapezoid(cs, ts, axis=1) + np.where(t1 > tl, (t1 - tl) * c[i1], 0.0))
    through = np.hypot(dx - water[0], dy - water[1]) / duration
    moved = np.hypot(dx, dy)
    psi = windows(s.psi)
    heading = np.mean(psi, axis=1)  # where the head did not move (tail_excursion)
    ex = np.where(moved > 1e-9, dx / np.where(moved > 1e-9, moved, 1.0), np.cos(heading))
    ey = np.where(moved > 1e-9, dy / np.where(moved > 1e-9, moved, 1.0), np.sin(heading))
    tip_x, tip_y = np.asarray(s.tip_x, float), np.asarray(s.tip_y, float)
    lateral = -windows(tip_x) * ey[:, None] + windows(tip_y) * ex[:, None]  # across each window's path
    lateral_end = lateral[:, -1].copy()
    for j in np.flatnonzero(early):  # as np.interp has it between the last two samples
        pair = -tip_x[i1[j] - 1:i1[j] + 1] * ey[j] + tip_y[i1[j] - 1:i1[j] + 1] * ex[j]
        lateral_end[j] = np.interp(t1[j], t[i1[j] - 1:i1[j] + 1], pair)
    excursion = detrended_range(lateral, lateral_end)
    moving = through > 1e-9
    per_speed = np.where(moving, 1.0 / np.where(moving, through, 1.0), np.nan)
    positive = np.sum(rate(s.positive_work), axis=1)
    m = {"net_speed": moved / duration, "speed_through_water": through,
         "head_yaw_amplitude_deg": np.degrees(0.5 * detrended_range(psi, at_end(s.psi))),
         "lateral_velocity_range_imu": np.ptp(windows(point_lateral_velocity(s.v, s.r, imu_distance)), axis=1),
         "tail_excursion": excursion, "tail_excursion_body_lengths": excursion / body_length,
         "strouhal_number": excursion * frequency * per_speed,
         "mean_power": np.sum(rate(s.work), axis=1), "mean_positive_power": positive,
         "mean_dissipated_power": rate(s.hydro_work), "cost_of_transport": positive * per_speed / (mass * G)}
    if s.electrical_energy is not None:
        m["mean_electrical_power"] = np.sum(rate(s.electrical_energy), axis=1)
        m["cost_of_transport"] = m["mean_electrical_power"] * per_speed / (mass * G)
    if s.saturated_time is not None:
        m["saturation_fraction"] = rate(s.saturated_time)
    return m
