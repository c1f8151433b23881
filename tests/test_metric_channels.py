"""The trace's swimming metrics: `swim_metrics_per_period` is `swim_metrics` of each
window (property test over random signals, the servo and current terms included), and
/metrics/period and /metrics/point, written a chunk at a time, hold for every period what
`swim_metrics` gives for its rows: across chunk flushes in mid-period, a frequency change
and a period that is no whole number of steps."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from robofish_cosim.cosim.body import BodyGeometry
from robofish_cosim.cosim.fish import PikeSystem, swim_inputs, tail_tip
from robofish_cosim.io.metric_channels import PERIOD_TOPIC, POINT_TOPIC, MetricChannels
from robofish_cosim.io.trace import TraceWriter
from robofish_cosim.io.trace_reader import read_trace
from robofish_cosim.task.metrics import SwimInputs, swim_metrics
from robofish_cosim.task.period_metrics import PER_PERIOD_KEYS, swim_metrics_per_period

H = 0.01


def _random_swim(rng: np.random.Generator, n: int, current: float, still: bool, servo: bool) -> SwimInputs:
    t = np.arange(n) * H
    walk = lambda scale, k=None: np.cumsum(rng.normal(0.0, scale, (n,) if k is None else (n, k)), axis=0)  # noqa: E731
    x = np.zeros(n) if still else 0.3 * t + walk(1e-3)
    y = np.zeros(n) if still else walk(1e-3)
    growing = lambda k: np.cumsum(rng.uniform(0.0, 0.05, (n, k)), axis=0)  # noqa: E731  running integrals
    return SwimInputs(
        t=t, x=x, y=y, psi=0.2 * np.sin(2 * np.pi * t) + walk(1e-3), u=0.3 + walk(1e-3), v=walk(1e-3), r=walk(1e-2),
        vx=walk(1e-3), vy=walk(1e-3), current_x=current * (1 + np.sin(t)), current_y=np.full(n, -0.5 * current),
        tip_x=x - 0.7 + walk(1e-3), tip_y=y + 0.05 * np.sin(2 * np.pi * t), work=walk(0.02, 4),
        positive_work=growing(4), hydro_work=growing(1)[:, 0],
        electrical_energy=growing(4) if servo else None, saturated_time=growing(4) * 0.01 if servo else None)


def _assert_same(batch: dict, each: list[dict]) -> None:
    for key in PER_PERIOD_KEYS:
        if key not in batch:
            assert all(key not in m for m in each), key
            continue
        want = np.array([np.nan if m[key] is None else m[key] for m in each], float)
        assert batch[key].shape == want.shape, key
        assert np.allclose(batch[key], want, rtol=1e-9, atol=1e-12, equal_nan=True), key


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), length=st.integers(2, 150), k=st.integers(1, 6),
       shorter=st.booleans(), current=st.sampled_from([0.0, 0.07]), still=st.booleans(), servo=st.booleans(),
       start=st.sampled_from([0.0, 1000.0, 20000.0]), off=st.sampled_from([0.0, 5e-7, -5e-7, 1e-5]))
def test_per_period_metrics_are_swim_metrics_of_each_window(seed, length, k, shorter, current, still, servo, start,
                                                            off):
    """Windows of one whole period (f = 1 / (length h)) or shorter than one (a lower f),
    late in a run too: each metric as `swim_metrics` has it for the window alone, None as
    NaN; a period a little shorter than the window (`off` > 0, relative) is left to
    swim_metrics, a little longer is a window shorter than its period."""
    rng = np.random.default_rng(seed)
    s = _random_swim(rng, k * length + 1 + int(rng.integers(0, length)), current, still, servo)  # a spare tail
    s = SwimInputs(**{**{f: getattr(s, f) for f in s.__dataclass_fields__}, "t": start + s.t})
    f = 1.0 / (length * H) * (rng.uniform(0.3, 0.95) if shorter else 1.0 + off)
    batch = swim_metrics_per_period(s, length, f, 2.5, 0.9, 0.03)
    if off > 0 and not shorter:  # the period ends inside the window: swim_metrics interpolates there
        assert batch is None
        return
    assert batch is not None
    windows = (len(s.t) - 1) // length
    each = [swim_metrics(s.take(slice(i * length, (i + 1) * length + 1)), f, 2.5, 0.9, 0.03) for i in range(windows)]
    _assert_same(batch, each)
    assert ("mean_electrical_power" in batch) == servo and ("saturation_fraction" in batch) == servo


def test_windows_longer_than_their_period_are_left_to_swim_metrics():
    """A period at 0.7 Hz as the run steps it (143 steps of 10 ms for 1.4286 s): its whole
    period ends inside the window, which only `swim_metrics` interpolates."""
    s = _random_swim(np.random.default_rng(1), 3 * 143 + 1, 0.0, False, False)
    assert swim_metrics_per_period(s, 143, 0.7, 2.5, 0.9) is None
    assert swim_metrics_per_period(s, 100, 1.0, 2.5, 0.9) is not None  # the same samples, aligned
    assert swim_metrics_per_period(s.take(slice(0, 50)), 100, 1.0, 2.5, 0.9) is None  # no whole window


def test_trace_metrics_are_those_of_each_period_across_flushes_and_frequency_changes(tmp_path):
    """The master's loop of experiments/single_run/run.py over 1 Hz, 0.7 Hz (143 steps: no whole
    number) and 1.25 Hz periods in a cross current, the trace flushing a chunk every few
    periods and in mid-period: every /metrics/period row is `swim_metrics` of its period's
    rows, every /metrics/point the tail tip and the IMU's lateral velocity of its step."""
    flushes, fed = [], [0]  # the last step given to the trace at each of its flushes
    imu = 0.04
    with PikeSystem() as system:
        m = system.master
        body = BodyGeometry.of_system(system)
        system.set_current(0.02, -0.05)
        all_t, all_rows, periods = [np.array([0.0])], [m.signals[None, :].copy()], []
        with TraceWriter(tmp_path / "t.mcap", m.signal_index, chunk_size=12_000) as w:
            mc = MetricChannels(w, m.signal_index, body, system.fish_mass(), imu, point_every=5)
            w.on_rows(lambda *_: flushes.append(fed[0]))
            w.write_rows(np.array([0]), all_t[0], all_rows[0])
            for f, count in ((1.0, 3), (0.7, 3), (1.25, 4)):
                system.set_cpg(frequency=f)
                for _ in range(count):
                    n = int(round(1.0 / f / H))
                    rows = np.empty((n, len(m.signals)))
                    k0 = m.step_index
                    m.step(n, record=rows)
                    steps = k0 + 1 + np.arange(n)
                    t = m.start_time + steps * m.step_size
                    for half in (slice(0, n // 2), slice(n // 2, n)):  # the trace flushes in mid-period
                        fed[0] = int(steps[half][-1])
                        w.write_rows(steps[half], t[half], rows[half])
                    mc.end_period(m.step_index, n, f)
                    all_t.append(t)
                    all_rows.append(rows)
                    periods.append((m.step_index, n, f))
        t, rows = np.concatenate(all_t), np.concatenate(all_rows)
    ends = {end for end, _, _ in periods}
    assert len(flushes) > 10 and len([k for k in flushes if k not in ends]) > 5  # many of them in mid-period
    tr = read_trace(tmp_path / "t.mcap")
    per = tr.table(PERIOD_TOPIC)
    assert len(per["t"]) == len(periods) == 10
    assert np.allclose(per["t"], [t[end] for end, _, _ in periods])
    s = swim_inputs(t, rows, m.signal_index, body)
    for i, (end, n, f) in enumerate(periods):
        want = swim_metrics(s.take(slice(end - n, end + 1)), f, system.fish_mass(), body.length, imu)
        for name in ("net_speed", "speed_through_water", "head_yaw_amplitude_deg", "tail_excursion",
                     "strouhal_number", "mean_power", "mean_positive_power", "mean_dissipated_power",
                     "cost_of_transport"):
            assert per[name][i] == pytest.approx(want[name], rel=1e-9, abs=1e-12), (i, name)
    assert not math.isclose(per["speed_through_water"][0], per["net_speed"][0], rel_tol=1e-3)  # the current counts
    point = tr.table(POINT_TOPIC)
    every5 = np.flatnonzero(np.arange(len(t)) % 5 == 0)
    assert np.array_equal(point["t"], t[every5])
    assert np.allclose(point["tail_tip"], tail_tip(t, rows, m.signal_index, body)[every5], rtol=0, atol=1e-12)
    v, r = rows[every5, m.signal_index["pike.v"]], rows[every5, m.signal_index["pike.r"]]
    assert np.allclose(point["v_imu"], v + imu * r, rtol=0, atol=1e-15)
