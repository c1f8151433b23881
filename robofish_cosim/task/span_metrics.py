"""The swimming metrics of many windows of any length in one pass, each to the bit what
`swim_metrics` (task/metrics.py) gives for it: a run's phases (`phase_summary`, summary.json),
the env's and the optimisation's windows of more than one period (cosim.fish.
metrics_of_windows) and the trace's periods that are not a whole number of steps
(io/metric_channels.py).

A window is a span of samples first..last (both included, first at the window's start) of
one `SwimInputs` (`spans_metrics`; `concatenated` joins the windows of separate records
into one).  Everything `swim_metrics` computes window by window and period by period
(`lateral_range_per_period` of v and of the IMU's point, `yaw_amplitude`, `tail_excursion`:
some twenty numpy calls per period; the rates, speeds and means of the window: some fifty
per window) is computed here for all the periods of all the windows at once, with the same
floating-point operations in the same order on the same numbers: np.interp's and `_at`'s
interpolation formulas elementwise, max - min over each period's samples, the means as the
same sums (a row's sum of a 2-d array is its 1-d sum: tests/test_span_metrics.py checks
every figure with ==).  Left window by window: the water's displacement where there is a
current (`water_displacement`), the means of u, vx, vy and the highest thermal load (one
call each).  A window that `swim_metrics` cannot measure as such (fewer than two samples,
no time, a period without a sample) is left to `swim_metrics` itself.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from .metrics import (DEFAULT_IMU_DISTANCE, SwimInputs, Window, cost_of_transport, point_lateral_velocity,
                      strouhal_number, swim_metrics, water_displacement)


def concatenated(windows: Sequence[SwimInputs]) -> tuple[SwimInputs, np.ndarray, np.ndarray]:
    """One `SwimInputs` of the windows one after the other (the same signals present in
    each), and each window's first and last sample in it."""
    fields = SwimInputs.__dataclass_fields__
    lengths = np.array([len(w.t) for w in windows], dtype=np.int64)
    last = np.cumsum(lengths) - 1
    joined = SwimInputs(**{k: None if getattr(windows[0], k) is None else
                           np.concatenate([np.asarray(getattr(w, k), float) for w in windows]) for k in fields})
    return joined, last - lengths + 1, last


def _interpolated(x, t_j, t_j1, v_j, v_j1, v_lo, v_hi, exact, right, left) -> np.ndarray:
    """np.interp of a signal at x from its values at the samples j, j + 1 around x (dx[j] <= x
    < dx[j + 1]) and at the span's ends lo, hi: np.interp's own formula and cases
    (numpy's compiled_base.c), elementwise."""
    slope = (v_j1 - v_j) / (t_j1 - t_j)
    r = slope * (x - t_j) + v_j
    bad = np.isnan(r)
    if bad.any():  # as np.interp: from the other end, then the flat value
        alt = slope * (x - t_j1) + v_j1
        r = np.where(bad, np.where(np.isnan(alt) & (v_j == v_j1), v_j, alt), r)
    return np.where(left, v_lo, np.where(right, v_hi, np.where(exact, v_j, r)))


def _per_period(s: SwimInputs, windows: list[tuple[int, int, Window]], imu_distance: float) -> list[tuple]:
    """(lateral range of v, of the IMU's point, yaw amplitude, tail excursion) of each
    window (first, last, Window), as `swim_metrics` has them."""
    t = np.asarray(s.t, float)
    facts = np.array([(f, l, w.t0, w.t1, w.period, w.periods) for f, l, w in windows], float)
    counts = np.maximum(facts[:, 5], 1).astype(np.int64)
    row = np.repeat(np.arange(len(windows)), counts)  # each period's window
    k = np.arange(len(row)) - np.repeat(np.cumsum(counts) - counts, counts)  # its number in the window
    lo, hi = facts[row, 0].astype(np.int64), facts[row, 1].astype(np.int64)
    t0, period, whole = facts[row, 2], facts[row, 4], facts[row, 5] > 0
    a = np.where(whole, t0 + k * period, t0)  # Window.edges
    b = np.where(whole, t0 + (k + 1) * period, facts[row, 3])
    h = 1e-9 * np.maximum(1.0, np.abs(b))  # _inside: the samples in [a - h, b + h]
    n = len(row)
    if len(windows) == 1:
        f, l = windows[0][0], windows[0][1]
        first_in = np.searchsorted(t[f:l + 1], a - h, "left") + f
        found = np.searchsorted(t[f:l + 1], np.concatenate([b + h, a, b]), "right") - 1 + f
    else:
        first_in, found = np.empty(n, np.int64), np.empty(3 * n, np.int64)
        ends = np.cumsum(counts)
        for (f, l, _), e, c in zip(windows, ends, counts):
            first_in[e - c:e] = np.searchsorted(t[f:l + 1], a[e - c:e] - h[e - c:e], "left") + f
            found[[*range(e - c, e), *range(n + e - c, n + e), *range(2 * n + e - c, 2 * n + e)]] = \
                np.searchsorted(t[f:l + 1], np.concatenate([b[e - c:e] + h[e - c:e], a[e - c:e], b[e - c:e]]),
                                "right") - 1 + f
    last_in = found[:n]
    if (last_in < first_in).any():
        raise _Unmeasurable
    # the edges a (rows :n) and b (rows n:) of every period, between their samples j and j + 1
    x, lo2, hi2 = np.concatenate([a, b]), np.concatenate([lo, lo]), np.concatenate([hi, hi])
    j = np.minimum(np.maximum(found[n:], lo2), hi2 - 1)
    t_j, t_j1 = t[j], t[j + 1]
    cases = (x == t_j, x >= t[hi2], x < t[lo2])
    at = np.concatenate([j, j + 1, lo2, hi2])
    psi, px, py = (np.asarray(c, float) for c in (s.psi, s.x, s.y))
    values = np.stack([psi[at], px[at], py[at]]).reshape(3, 4, 2 * n).transpose(1, 0, 2)
    psi_e, x_e, y_e = _interpolated(x, t_j, t_j1, *values, *cases)  # (all three at once, row by row)
    idx = np.minimum(first_in[:, None] + np.arange(int(np.max(last_in - first_in)) + 1), last_in[:, None])
    # (padding: the last sample again, which max - min does not see)
    d = np.stack([x_e[n:] - x_e[:n], y_e[n:] - y_e[:n]])  # tail_excursion's path in each period
    norm = np.hypot(d[0], d[1])
    moving = norm > 1e-9
    e = d / np.where(moving, norm, 1.0)
    for p in np.flatnonzero(~moving):  # the mean heading where the head did not move
        mean_heading = float(np.mean(psi[first_in[p]:last_in[p] + 1]))
        e[:, p] = np.array([np.cos(mean_heading), np.sin(mean_heading)])
    tip_x, tip_y = np.asarray(s.tip_x, float), np.asarray(s.tip_y, float)
    e2 = np.concatenate([e, e], axis=1)
    tip = -tip_x[at].reshape(4, 2 * n) * e2[1] + tip_y[at].reshape(4, 2 * n) * e2[0]  # across the path, at the edges
    tip_e = _interpolated(x, t_j, t_j1, *tip, *cases)
    t_in = t[idx]

    def detrended(values: np.ndarray, edges: np.ndarray) -> np.ndarray:  # _detrended, per row
        va, vb = edges[:n, None], edges[n:, None]
        return values - (va + (vb - va) * (t_in - a[:, None]) / (b - a)[:, None])

    v = np.asarray(s.v, float)
    inside = np.stack([v[idx], point_lateral_velocity(v, s.r, imu_distance)[idx], detrended(psi[idx], psi_e),
                       detrended(-tip_x[idx] * e[1][:, None] + tip_y[idx] * e[0][:, None], tip_e)])
    ptp = inside.max(axis=2) - inside.min(axis=2)
    ptp[2] *= 0.5  # yaw_amplitude: half the range
    # each window's mean over its periods: np.mean's sum and division (a row's sum as a 1-d array's)
    return [tuple((ptp[:, e0 - c:e0].sum(axis=1) / c).tolist()) for e0, c in zip(np.cumsum(counts), counts)]


def _whole_windows(s: SwimInputs, windows: list[tuple[int, int, Window, float]], per_period: list[tuple],
                   mass: float, body_length: float, imu_distance: float) -> list[dict]:
    """`window_swim_metrics` of each window (first, last, Window, frequency), all at once:
    its formulas elementwise (np.interp's and `_at`'s interpolation at t1, a sample's own
    value at t0), its sums and means as the same reductions of the same numbers."""
    t = np.asarray(s.t, float)
    first = np.array([f for f, *_ in windows], np.int64)
    last = np.array([l for _, l, *_ in windows], np.int64)
    t0, t1 = np.array([w.t0 for _, _, w, _ in windows]), np.array([w.t1 for _, _, w, _ in windows])
    frequency = np.array([fr for *_, fr in windows])
    duration = t1 - t0
    h = 1e-9 * np.maximum(1.0, np.abs(t1))  # _inside
    found = [(np.searchsorted(t[f:l + 1], [t0[k] - h[k], t1[k]], "left") + f,
              np.searchsorted(t[f:l + 1], [t1[k] + h[k], t1[k]], "right") - 1 + f)
             for k, (f, l, _, _) in enumerate(windows)]
    in_first = np.array([a[0] for a, _ in found], np.int64)
    i1 = np.array([a[1] for a, _ in found], np.int64)  # searchsorted(t, t1) of `_at`
    in_last = np.array([b[0] for _, b in found], np.int64)
    j = np.minimum(np.maximum(np.array([b[1] for _, b in found], np.int64), first), last - 1)
    cases = (t1 == t[j], t1 >= t[last], t1 < t[first])
    t_j, t_j1 = t[j], t[j + 1]

    def interp(v) -> np.ndarray:  # np.interp(t1, t, v) of each window
        v = np.asarray(v, float)
        return _interpolated(t1, t_j, t_j1, v[j], v[j + 1], v[first], v[last], *cases)

    exact = (i1 <= last) & (t[np.minimum(i1, last)] == t1)
    i = np.minimum(i1, last)
    w = ((t1 - t[i - 1]) / (t[i] - t[i - 1]))[:, None]

    def rate(c) -> list:  # mean_rate of a running integral (n, k): `_at` at t1, the first sample at t0
        c = np.asarray(c, float)
        at1 = np.where(exact[:, None], c[i], np.where((i1 > last)[:, None], c[last], (1.0 - w) * c[i - 1] + w * c[i]))
        return ((at1 - c[first]) / duration[:, None]).tolist()

    x, y = np.asarray(s.x, float), np.asarray(s.y, float)
    dx, dy = interp(x) - x[first], interp(y) - y[first]  # net_displacement
    net = np.hypot(dx, dy) / duration
    through = net.copy()
    cx, cy = np.asarray(s.current_x, float), np.asarray(s.current_y, float)
    for k, (f, l, win, _) in enumerate(windows):  # speed_through_water: the water's own displacement off
        if cx[f:l + 1].any() or cy[f:l + 1].any():
            water = water_displacement(t[f:l + 1], cx[f:l + 1], cy[f:l + 1], win)
            through[k] = np.hypot(dx[k] - water[0], dy[k] - water[1]) / duration[k]
    joint = rate(s.work)
    positive = np.sum(rate(s.positive_work), axis=1)
    dissipated = (interp(s.hydro_work) - np.asarray(s.hydro_work, float)[first]) / duration
    signals = np.stack([np.asarray(c, float) for c in (s.u, s.vx, s.vy)])
    electrical = None if s.electrical_energy is None else rate(s.electrical_energy)
    saturation = None if s.saturated_time is None else rate(s.saturated_time)
    out = []
    for k, (lateral, lateral_imu, yaw, excursion) in enumerate(per_period):
        a, b = (in_first[k] + 1, in_last[k] + 1) if in_last[k] > in_first[k] else (first[k], last[k] + 1)
        u, vx, vy = (signals[:, a:b].sum(axis=1) / (b - a)).tolist()  # np.mean's sum and division
        speed, fr = float(through[k]), float(frequency[k])
        m = {"mean_forward_speed": u, "lateral_velocity_range": lateral, "mean_ground_velocity": [vx, vy],
             "net_speed": float(net[k]), "speed_through_water": speed, "imu_distance": float(imu_distance),
             "lateral_velocity_range_imu": lateral_imu, "head_yaw_amplitude_deg": float(np.degrees(yaw)),
             "tail_excursion": excursion, "tail_excursion_body_lengths": excursion / body_length,
             "strouhal_number": strouhal_number(excursion, fr, speed),
             "mean_power": float(np.sum(joint[k])), "mean_joint_power": joint[k],
             "mean_positive_power": float(positive[k]), "mean_dissipated_power": float(dissipated[k]),
             "cost_of_transport_mechanical": cost_of_transport(float(positive[k]), mass, speed),
             "periods_measured": windows[k][2].periods}
        m["cost_of_transport"], m["cost_of_transport_basis"] = m["cost_of_transport_mechanical"], "positive_mechanical"
        if electrical is not None:
            m["mean_electrical_power"] = float(np.sum(electrical[k]))
            m["mean_joint_electrical_power"] = electrical[k]
            m["cost_of_transport_electrical"] = cost_of_transport(m["mean_electrical_power"], mass, speed)
            m["cost_of_transport"], m["cost_of_transport_basis"] = m["cost_of_transport_electrical"], "electrical"
        if saturation is not None:
            m["saturation_fraction"] = saturation[k]
        if s.thermal_load is not None:
            m["max_thermal_load"] = np.max(np.asarray(s.thermal_load)[in_first[k]:in_last[k] + 1], axis=0).tolist()
        out.append(m)
    return out


class _Unmeasurable(Exception):
    """A window `swim_metrics` is to measure itself."""


def spans_metrics(s: SwimInputs, first: Sequence[int], last: Sequence[int], frequency: Sequence[float],
                  mass: float, body_length: float, imu_distance: float = DEFAULT_IMU_DISTANCE) -> list[dict]:
    """`swim_metrics(s.take(slice(first[i], last[i] + 1)), frequency[i], ...)` of each
    window i, in one pass (module docstring)."""
    view = lambda i: s.take(slice(int(first[i]), int(last[i]) + 1))  # noqa: E731  (window i's samples)
    out: list[dict | None] = [None] * len(first)
    todo = []
    for i, (f, l) in enumerate(zip(first, last)):
        t = np.asarray(np.asarray(s.t)[int(f):int(l) + 1], float)
        if len(t) >= 2 and t[-1] > t[0]:
            fr = float(frequency[i])
            todo.append((i, int(f), int(l), Window.of(t, 1.0 / fr if fr > 0 else float(t[-1] - t[0])), fr))
        else:
            out[i] = swim_metrics(view(i), float(frequency[i]), mass, body_length, imu_distance)
    try:
        with np.errstate(all="ignore"):  # (as swim_metrics: nan where it has nan)
            per_period = _per_period(s, [(f, l, w) for _, f, l, w, _ in todo], imu_distance) if todo else []
    except _Unmeasurable:
        per_period = [None] * len(todo)
    if todo and per_period[0] is not None:
        with np.errstate(all="ignore"):
            whole = _whole_windows(s, [(f, l, w, fr) for _, f, l, w, fr in todo], per_period, mass, body_length,
                                   imu_distance)
    else:
        whole = [swim_metrics(view(i), fr, mass, body_length, imu_distance) for i, _, _, _, fr in todo]
    for (i, *_), m in zip(todo, whole):
        out[i] = m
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
        if not inside.any():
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
                    "distance": float(np.hypot(xs[1:] - xs[:-1], ys[1:] - ys[:-1]).sum()),  # (np.diff's)
                    "displacement": [float(xs[-1] - xs[0]), float(ys[-1] - ys[0])]})
    if spans:
        n, first, last, f = zip(*spans)
        metrics.update(zip(n, spans_metrics(s, first, last, f, mass, body_length, imu_distance)))
    return [{**metrics.get(i, {}), **phase} for i, phase in enumerate(out)]
