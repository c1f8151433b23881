"""Every period's swimming metrics at once (a trace's /metrics/period): `swim_metrics`
(task/metrics.py) of each of a run's consecutive windows, in the one vectorised pass of
task/window_metrics.py that the env measures its windows with."""
from __future__ import annotations

import numpy as np

from .metrics import DEFAULT_IMU_DISTANCE, SwimInputs
from .window_metrics import stacked_window_metrics

#: the keys of `swim_metrics_per_period`: the metrics that describe one period by itself
PER_PERIOD_KEYS = ("net_speed", "speed_through_water", "head_yaw_amplitude_deg", "lateral_velocity_range_imu",
                   "tail_excursion", "tail_excursion_body_lengths", "strouhal_number", "mean_power",
                   "mean_positive_power", "mean_dissipated_power", "cost_of_transport", "mean_electrical_power",
                   "saturation_fraction")


def consecutive_windows(s: SwimInputs, length: int, k: int) -> SwimInputs:
    """The K windows of `length` steps of `s` (window k: samples k length .. (k + 1) length,
    so that consecutive windows share their end sample), stacked as
    `stacked_window_metrics` takes them: views, nothing copied."""
    def windows(a):
        view = np.lib.stride_tricks.sliding_window_view(np.asarray(a, float), length + 1, axis=0)[::length][:k]
        return view if view.ndim == 2 else np.moveaxis(view, -1, 1)  # (K, length + 1[, joints])
    return SwimInputs(**{f: None if getattr(s, f) is None else windows(getattr(s, f))
                         for f in SwimInputs.__dataclass_fields__})


def swim_metrics_per_period(s: SwimInputs, length: int, frequency: float, mass: float, body_length: float,
                            imu_distance: float = DEFAULT_IMU_DISTANCE) -> dict[str, np.ndarray] | None:
    """`swim_metrics` of each of the K consecutive windows of `length` steps in `s` (window
    k: samples k length .. (k + 1) length): a trace's /metrics/period.  The keys of
    `PER_PERIOD_KEYS` (the servo ones when `s` has servos), each (K,) or (K, 4) (per
    joint), NaN where `swim_metrics` has None.  Only for windows that are at most one
    whole period ending on their last sample, as the periods of a run are when the period
    is a whole number of steps; None for any other (the caller takes `swim_metrics` of
    each window)."""
    t = np.asarray(s.t, float)
    k = (len(t) - 1) // length if length > 0 else 0
    if k < 1:
        return None
    t0, tl = t[np.arange(k) * length], t[np.arange(1, k + 1) * length]
    if frequency > 0:  # as Window.of: n whole periods from t0; at most one, ending on the last sample
        period = 1.0 / frequency
        n = np.floor((tl - t0) / period + 1e-9)
        t1 = np.where(n == 1, t0 + period, tl)
        if np.any(n > 1) or np.any(np.abs(t1 - tl) > 16 * np.spacing(np.maximum(1.0, tl))):
            return None
    m = stacked_window_metrics(consecutive_windows(s, length, k), frequency, mass, body_length, imu_distance)
    if m is None:
        return None
    return {key: m[key] for key in PER_PERIOD_KEYS if key in m}
