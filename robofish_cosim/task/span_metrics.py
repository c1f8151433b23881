"""The swimming metrics of many windows of any length in one pass, each to the bit what
`swim_metrics` (task/metrics.py) gives for it: a run's phases (`phase_summary`, summary.json),
the env's and the optimisation's windows of more than one period (cosim.fish.
metrics_of_windows) and the trace's periods that are not a whole number of steps
(io/metric_channels.py).

A window is a span of samples first..last (both included, first at the window's start) of
one `SwimInputs` (`spans_metrics`; `concatenated` joins the windows of separate records
into one).  What `swim_metrics` computes period by period (`lateral_range_per_period` of v
and of the IMU's point, `yaw_amplitude`, `tail_excursion`: some twenty numpy calls per
period) is computed here for all the periods of all the windows at once: the same
floating-point operations in the same order on the same numbers, elementwise (np.interp's
formula, the chord, max - min over each period's samples), so that the figures are equal
to the bit; each window's mean over its periods and its whole-window figures
(`window_swim_metrics`) are the very calls `swim_metrics` makes.  A window that
`swim_metrics` cannot measure as such (fewer than two samples, no time, a period without
a sample) is left to `swim_metrics` itself.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from .metrics import (DEFAULT_IMU_DISTANCE, SwimInputs, Window, _inside, point_lateral_velocity, swim_metrics,
                      window_swim_metrics)


def concatenated(windows: Sequence[SwimInputs]) -> tuple[SwimInputs, np.ndarray, np.ndarray]:
    """One `SwimInputs` of the windows one after the other (the same signals present in
    each), and each window's first and last sample in it."""
    fields = SwimInputs.__dataclass_fields__
    lengths = np.array([len(w.t) for w in windows], dtype=np.int64)
    last = np.cumsum(lengths) - 1
    joined = SwimInputs(**{k: None if getattr(windows[0], k) is None else
                           np.concatenate([np.asarray(getattr(w, k), float) for w in windows]) for k in fields})
    return joined, last - lengths + 1, last


class _At:
    """np.interp of signals at times `x` (one per row), each row in the span lo..hi of the
    samples: np.interp's own formula and cases (compiled_base.c), elementwise."""

    def __init__(self, t: np.ndarray, x: np.ndarray, lo: np.ndarray, hi: np.ndarray, j: np.ndarray):
        self.x, self.lo, self.hi = x, lo, hi
        self.j = np.clip(j, lo, hi - 1)  # dx[j] <= x < dx[j + 1]
        self.tj, self.tj1 = t[self.j], t[self.j + 1]
        self.exact = x == self.tj
        self.right, self.left = x >= t[hi], x < t[lo]

    def of(self, v: np.ndarray, vj=None, vj1=None) -> np.ndarray:
        """The signal v (samples, or its values at j and j + 1 given) at x."""
        vj = v[self.j] if vj is None else vj
        vj1 = v[self.j + 1] if vj1 is None else vj1
        with np.errstate(all="ignore"):
            slope = (vj1 - vj) / (self.tj1 - self.tj)
            r = slope * (self.x - self.tj) + vj
            bad = np.isnan(r)
            if np.any(bad):  # as np.interp: from the other end, then the flat value
                alt = slope * (self.x - self.tj1) + vj1
                r = np.where(bad, np.where(np.isnan(alt) & (vj == vj1), vj, alt), r)
        r = np.where(self.exact, vj, r)
        if v is not None:
            r = np.where(self.right, v[self.hi], r)
            r = np.where(self.left, v[self.lo], r)
        return r


def _per_period(s: SwimInputs, windows: list[tuple[int, int, Window]], imu_distance: float) -> list[tuple]:
    """(lateral range of v, of the IMU's point, yaw amplitude, tail excursion) of each
    window (first, last, Window), as `swim_metrics` has them."""
    t = np.asarray(s.t, float)
    counts = np.array([max(w.periods, 1) for _, _, w in windows])
    row = np.repeat(np.arange(len(windows)), counts)  # each period's window
    k = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)  # its number in the window
    lo = np.array([a for a, _, _ in windows])[row]
    hi = np.array([b for _, b, _ in windows])[row]
    t0, period = np.array([w.t0 for *_, w in windows])[row], np.array([w.period for *_, w in windows])[row]
    whole = np.array([w.periods > 0 for *_, w in windows])[row]
    a = np.where(whole, t0 + k * period, t0)  # Window.edges
    b = np.where(whole, t0 + (k + 1) * period, np.array([w.t1 for *_, w in windows])[row])
    h = 1e-9 * np.maximum(1.0, np.abs(b))  # _inside: the samples in [a - h, b + h]
    search = [(np.searchsorted(t[f:l + 1], a[row == i] - h[row == i], "left") + f,
               np.searchsorted(t[f:l + 1], b[row == i] + h[row == i], "right") - 1 + f,
               np.searchsorted(t[f:l + 1], a[row == i], "right") - 1 + f,
               np.searchsorted(t[f:l + 1], b[row == i], "right") - 1 + f) for i, (f, l, _) in enumerate(windows)]
    first_in, last_in, ja, jb = (np.concatenate(c) for c in zip(*search))
    if np.any(last_in < first_in):
        raise _Unmeasurable
    idx = np.minimum(first_in[:, None] + np.arange(int(np.max(last_in - first_in)) + 1), last_in[:, None])
    at_a, at_b = _At(t, a, lo, hi, ja), _At(t, b, lo, hi, jb)  # (padding: the last sample again)

    def ptp(values: np.ndarray) -> np.ndarray:
        return values.max(axis=1) - values.min(axis=1)

    def detrended(values: np.ndarray, va: np.ndarray, vb: np.ndarray) -> np.ndarray:  # _detrended, per row
        return values - (va[:, None] + (vb - va)[:, None] * (t[idx] - a[:, None]) / (b - a)[:, None])

    v, psi = np.asarray(s.v, float), np.asarray(s.psi, float)
    lateral = ptp(v[idx])
    lateral_imu = ptp(point_lateral_velocity(v, s.r, imu_distance)[idx])
    yaw = 0.5 * ptp(detrended(psi[idx], at_a.of(psi), at_b.of(psi)))
    x, y = np.asarray(s.x, float), np.asarray(s.y, float)
    d = np.stack([at_b.of(x) - at_a.of(x), at_b.of(y) - at_a.of(y)])  # tail_excursion's path in each period
    norm = np.hypot(d[0], d[1])
    moving = norm > 1e-9
    e = d / np.where(moving, norm, 1.0)
    for p in np.flatnonzero(~moving):  # the mean heading where the head did not move
        mean_heading = float(np.mean(psi[idx[p, 0]:last_in[p] + 1]))
        e[:, p] = np.array([np.cos(mean_heading), np.sin(mean_heading)])
    tip_x, tip_y = np.asarray(s.tip_x, float), np.asarray(s.tip_y, float)

    def across(i: np.ndarray) -> np.ndarray:  # the tip's lateral position at the samples i, per row
        return -tip_x[i] * e[1].reshape((-1,) + (1,) * (i.ndim - 1)) + tip_y[i] * e[0].reshape((-1,) + (1,) * (i.ndim - 1))

    la = np.where(at_a.right, across(at_a.hi), np.where(at_a.left, across(at_a.lo), at_a.of(None, across(at_a.j),
                                                                                           across(at_a.j + 1))))
    lb = np.where(at_b.right, across(at_b.hi), np.where(at_b.left, across(at_b.lo), at_b.of(None, across(at_b.j),
                                                                                           across(at_b.j + 1))))
    excursion = ptp(detrended(across(idx), la, lb))
    ends = np.cumsum(counts)
    return [tuple(float(np.mean(q[e0 - c:e0])) for q in (lateral, lateral_imu, yaw, excursion))
            for e0, c in zip(ends, counts)]


class _Unmeasurable(Exception):
    """A window `swim_metrics` is to measure itself."""


def spans_metrics(s: SwimInputs, first: Sequence[int], last: Sequence[int], frequency: Sequence[float],
                  mass: float, body_length: float, imu_distance: float = DEFAULT_IMU_DISTANCE) -> list[dict]:
    """`swim_metrics(s.take(slice(first[i], last[i] + 1)), frequency[i], ...)` of each
    window i, in one pass (module docstring)."""
    views = [s.take(slice(int(f), int(l) + 1)) for f, l in zip(first, last)]
    out: list[dict | None] = [None] * len(views)
    todo = []
    for i, (f, l, w) in enumerate(zip(first, last, views)):
        t = np.asarray(w.t, float)
        if len(t) >= 2 and t[-1] > t[0]:
            fr = float(frequency[i])
            todo.append((i, int(f), int(l), Window.of(t, 1.0 / fr if fr > 0 else float(t[-1] - t[0])), fr))
        else:
            out[i] = swim_metrics(w, float(frequency[i]), mass, body_length, imu_distance)
    try:
        per_period = _per_period(s, [(f, l, w) for _, f, l, w, _ in todo], imu_distance) if todo else []
    except _Unmeasurable:
        per_period = [None] * len(todo)
    for (i, _f, _l, w, fr), pp in zip(todo, per_period):
        if pp is None:
            out[i] = swim_metrics(views[i], fr, mass, body_length, imu_distance)
        else:
            out[i] = window_swim_metrics(views[i], w, fr, mass, body_length, imu_distance, *pp)
    return out


def phase_summary(s: SwimInputs, frequency: np.ndarray, boundaries: list[float], duration: float,
                  settle_periods: float, mass: float, body_length: float,
                  imu_distance: float = DEFAULT_IMU_DISTANCE, label_at=None) -> list[dict]:
    """Metrics per phase (task/metrics.py's module docstring) of a run's samples `s` (the
    first at t = 0, the initial state); `frequency` (n,) the CPG's frequency at each sample;
    `label_at(t)` names the phase.  All the phases' windows in one `spans_metrics` pass."""
    t = np.asarray(s.t, float)
    cuts = [0.0] + sorted(b for b in set(boundaries) if 0.0 < b < duration) + [duration]
    out, spans, metrics = [], [], {}
    for a, b in zip(cuts[:-1], cuts[1:]):
        inside = (t > a + 1e-12) & (t <= b + 1e-12)
        if not np.any(inside):
            continue
        f = float(frequency[np.argmax(inside)])
        period = 1.0 / f if f > 0 else b - a
        settle = settle_periods * period
        start = a + settle if b - (a + settle) >= period - 1e-9 else a
        w = np.where(inside & (t > start + 1e-12))[0]
        idx = np.where(inside)[0]
        i0 = max(idx[0] - 1, 0)
        if len(w):
            win = np.concatenate([[max(w[0] - 1, 0)], w])  # from the sample at the window's start
            if len(win) >= 2 and t[win[-1]] > t[win[0]]:
                if w[0] == 0:  # (the first sample twice: not a span)
                    metrics[len(out)] = swim_metrics(s.take(win), f, mass, body_length, imu_distance)
                else:
                    spans.append((len(out), int(win[0]), int(win[-1]), f))
        xs, ys = np.asarray(s.x)[i0:idx[-1] + 1], np.asarray(s.y)[i0:idx[-1] + 1]
        out.append({"start": a, "end": b, "measured_from": start,
                    "settled": start > a, "label": label_at(0.5 * (a + b)) if label_at else "",
                    "distance": float(np.sum(np.hypot(np.diff(xs), np.diff(ys)))),
                    "displacement": [float(xs[-1] - xs[0]), float(ys[-1] - ys[0])]})
    if spans:
        n, first, last, f = zip(*spans)
        metrics.update(zip(n, spans_metrics(s, first, last, f, mass, body_length, imu_distance)))
    return [{**metrics.get(i, {}), **phase} for i, phase in enumerate(out)]
