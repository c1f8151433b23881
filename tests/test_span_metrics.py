"""Windows of any length in one pass (task/span_metrics.py): each window's figures are
`swim_metrics`'s to the bit (==, not to a tolerance), on random signals (multi-period
windows, windows shorter than a period, periods ending between samples, still heads,
currents, servos, windows overlapping and from several records) and on a real run (the
summary's phases against the per-phase loop of `swim_metrics` it replaced, the env's and the
optimisation's windows of several periods); the odd windows (one sample, no time, a period
without a sample, an empty phase) come out as `swim_metrics` has them."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from robofish_cosim.cosim.body import BodyGeometry
from robofish_cosim.cosim.fish import PikeSystem, metrics_of_windows, swim_inputs
from robofish_cosim.task.metrics import SwimInputs, swim_metrics
from robofish_cosim.task.span_metrics import concatenated, phase_summary, spans_metrics
from test_metric_channels import H, _random_swim

FACTS = (2.5, 0.9, 0.03)  # mass, body length, IMU point


def _with(s: SwimInputs, **changes) -> SwimInputs:
    return SwimInputs(**{**{f: getattr(s, f) for f in s.__dataclass_fields__}, **changes})


def _signal(rng, n, kind: int) -> SwimInputs:
    s = _random_swim(rng, n, 0.07 if kind % 2 else 0.0, kind % 5 == 0, kind % 3 == 0)
    if kind % 3 == 0:  # servos: their winding temperature too
        s = _with(s, thermal_load=np.abs(np.cumsum(rng.normal(0, 0.01, (n, 4)), axis=0)))
    return _with(s, t=s.t + (20000.0 if kind % 4 == 0 else 0.0))


def _reference_phase_summary(s, frequency, boundaries, duration, settle_periods, mass, body_length, imu, label_at):
    """phase_summary as it was (283d824): `swim_metrics` of each phase's window, one by one."""
    t = np.asarray(s.t, float)
    cuts = [0.0] + sorted(b for b in set(boundaries) if 0.0 < b < duration) + [duration]
    out = []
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
        m: dict = {}
        if len(w):
            win = np.concatenate([[max(w[0] - 1, 0)], w])
            if len(win) >= 2 and t[win[-1]] > t[win[0]]:
                m = swim_metrics(s.take(win), f, mass, body_length, imu)
        xs, ys = np.asarray(s.x)[i0:idx[-1] + 1], np.asarray(s.y)[i0:idx[-1] + 1]
        m.update({"start": a, "end": b, "measured_from": start,
                  "settled": start > a, "label": label_at(0.5 * (a + b)) if label_at else "",
                  "distance": float(np.sum(np.hypot(np.diff(xs), np.diff(ys)))),
                  "displacement": [float(xs[-1] - xs[0]), float(ys[-1] - ys[0])]})
        out.append(m)
    return out


def _same(got: dict, want: dict) -> None:
    assert list(got) == list(want)  # the same keys in the same order (summary.json)
    for key in want:
        # repr: a float's shortest round-trip form, so equal to the bit (and nan as nan)
        assert type(got[key]) is type(want[key]) and repr(got[key]) == repr(want[key]), (key, got[key], want[key])


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 700), k=st.integers(1, 6), kind=st.integers(0, 59))
def test_each_span_is_swim_metrics_of_it_to_the_bit(seed, n, k, kind):
    """k windows (overlapping, of one sample to the whole record) at frequencies from none to
    tens of periods a window, periods ending on samples or between them."""
    rng = np.random.default_rng(seed)
    s = _signal(rng, n, kind)
    first = rng.integers(0, n, k)
    last = np.array([int(rng.integers(f, n)) if rng.random() < 0.9 else f for f in first])  # some of one sample
    steps = np.maximum(last - first, 1)
    choice = rng.integers(0, 4, k)  # none, whole steps a period, any period of >= 3 steps, one period exactly
    frequency = np.select([choice == 0, choice == 1, choice == 2],
                          [0.0, 1.0 / (rng.integers(3, 40, k) * H), rng.uniform(1.0, np.maximum(steps / 3, 1.0)) / (steps * H)],
                          1.0 / (steps * H))
    got = spans_metrics(s, first, last, frequency, *FACTS)
    for f, l, fr, m in zip(first, last, frequency, got):
        window = s.take(slice(f, l + 1))
        try:
            want = swim_metrics(window, float(fr), *FACTS)
        except (ValueError, IndexError, ZeroDivisionError) as e:  # what swim_metrics cannot measure: as it fails
            with pytest.raises(type(e)):
                spans_metrics(window, [0], [l - f], [fr], *FACTS)
            continue
        _same(m, want)
    # the windows of several records at once: concatenated
    others = [_signal(rng, int(rng.integers(2, 300)), kind) for _ in range(3)]
    joined, first, last = concatenated(others)
    assert [len(w.t) for w in others] == list(last - first + 1)
    for w, m in zip(others, spans_metrics(joined, first, last, [1.0 / (7 * H)] * 3, *FACTS)):
        _same(m, swim_metrics(w, 1.0 / (7 * H), *FACTS))


def test_odd_windows_are_as_swim_metrics_has_them():
    s = _signal(np.random.default_rng(1), 400, 3)
    # no time (one sample): nan as swim_metrics has it; a period of less than a step (periods
    # without a sample): swim_metrics fails, so does the pass
    with np.errstate(all="ignore"):
        _same(spans_metrics(s, [10], [10], [1.0], *FACTS)[0], swim_metrics(s.take(slice(10, 11)), 1.0, *FACTS))
    assert np.isnan(spans_metrics(s, [10], [10], [1.0], *FACTS)[0]["net_speed"])
    with pytest.raises(ValueError):
        swim_metrics(s.take(slice(10, 21)), 1.0 / (0.4 * H), *FACTS)
    with pytest.raises(ValueError):
        spans_metrics(s, [10], [20], [1.0 / (0.4 * H)], *FACTS)
    # the good windows beside an odd one are still measured, to the bit
    got = spans_metrics(s, [0, 50, 100], [399, 51, 150], [1.0, 0.0, 1.0 / (10 * H)], *FACTS)
    for (a, b, f), m in zip([(0, 399, 1.0), (50, 51, 0.0), (100, 150, 1.0 / (10 * H))], got):
        _same(m, swim_metrics(s.take(slice(a, b + 1)), f, *FACTS))
    assert got[0]["periods_measured"] == 3 and got[1]["periods_measured"] == 1 and got[2]["periods_measured"] == 5
    assert spans_metrics(s, [], [], [], *FACTS) == []


def test_phase_summary_is_the_per_phase_loop_to_the_bit_with_empty_and_short_phases():
    s = _signal(np.random.default_rng(2), 1001, 3)
    frequency = np.where(s.t < 6.0, 1.0, 1.6)
    # phases without a sample (6.0-6.001, 6.001-6.004), of a single step (6.004-6.01, 9.99-10),
    # shorter than a period (6.01-6.3), of one, two and four periods
    bounds = [2.5, 6.0, 6.001, 6.004, 6.01, 6.3, 9.99]
    args = (frequency, bounds, 10.0, 1.0, 2.5, 0.9, 0.03, lambda t: f"at {t:.3f}")
    got, want = phase_summary(s, *args), _reference_phase_summary(s, *args)
    assert len(got) == len(want) == 6  # the empty phases are left out
    assert [p["periods_measured"] for p in got] == [1, 2, 0, 0, 4, 0]
    for g, w in zip(got, want):
        _same(g, w)


def test_a_real_run_summary_and_multi_period_windows_are_swim_metrics_to_the_bit():
    with PikeSystem() as fish:
        fish.run(0.5, record=False)
        t0, before = fish.time, fish.master.signals.copy()
        swim = fish.run(6.0)
        t, rows = np.concatenate([[t0], swim.t]), np.vstack([before, swim.rows])
        geometry = BodyGeometry.of_system(fish)
        s = swim_inputs(t, rows, fish.master.signal_index, geometry)
        mass, frequency = fish.fish_mass(), fish.command.frequency
        windows = [(fish, t, rows, 0.03), (fish, t[:351], rows[:351], 0.03), (fish, t[50:300], rows[50:300], 0.0)]
        for (_, tw, rw, imu), m in zip(windows, metrics_of_windows(windows)):
            _same(m, swim_metrics(swim_inputs(tw, rw, fish.master.signal_index, geometry), frequency, mass,
                                  geometry.length, imu))
    s0 = _with(s, t=s.t - s.t[0])  # as a run's record: from t = 0
    args = (np.full(len(t), frequency), [1.3, 2.0], 6.0, 1.0, mass, geometry.length, 0.03, None)
    got, want = phase_summary(s0, *args), _reference_phase_summary(s0, *args)
    assert [p["periods_measured"] for p in got] == [1, 0, 3]
    for g, w in zip(got, want):
        _same(g, w)
