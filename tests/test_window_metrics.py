"""The env's window metrics in one pass (task/window_metrics.py): each window's figures are
`swim_metrics`'s (property test over random signals: servos, currents, a still fish, a
window shorter than its period, one whose period ends between samples), the same
whatever they are stacked with, and windows of more than one period are left to
`swim_metrics` (fish.metrics_of_windows)."""
from __future__ import annotations

import numpy as np
from hypothesis import given, settings, strategies as st

from robofish_cosim.cosim.body import BodyGeometry
from robofish_cosim.cosim.fish import PikeSystem, metrics_of_windows, swim_inputs
from robofish_cosim.task.metrics import SwimInputs, swim_metrics
from robofish_cosim.task.window_metrics import stacked_window_metrics, window_metrics_dicts
from test_metric_channels import H, _random_swim


def _close(a, b, key):
    if a is None or isinstance(a, str):
        assert a == b, key
        return
    assert b is not None, key
    assert np.allclose(np.asarray(a, float), np.asarray(b, float), rtol=1e-9, atol=1e-12), (key, a, b)
    assert type(a) is type(b) and np.shape(a) == np.shape(b), (key, type(a), type(b))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 160), k=st.integers(1, 5), stretch=st.floats(0.3, 1.0),
       current=st.sampled_from([0.0, 0.07]), still=st.booleans(), servo=st.booleans(),
       start=st.sampled_from([0.0, 20000.0]))
def test_each_window_is_swim_metrics_of_it(seed, n, k, stretch, current, still, servo, start):
    """k windows of n samples at a frequency whose period is the window (stretch 1), longer
    (a window shorter than one period) or ends between two samples."""
    rng = np.random.default_rng(seed)
    windows = []
    for _ in range(k):
        s = _random_swim(rng, n, current, still, servo)
        windows.append(SwimInputs(**{**{f: getattr(s, f) for f in s.__dataclass_fields__}, "t": start + s.t}))
    f = 1.0 / ((n - 1) * H) * (1.0 / stretch if rng.random() < 0.5 else stretch)
    got = window_metrics_dicts(windows, f, 2.5, 0.9, 0.03)
    if f * (n - 1) * H > 2 - 1e-6:  # two whole periods: not for this pass
        assert got is None
        return
    assert got is not None and len(got) == k
    for w, m in zip(windows, got):
        want = swim_metrics(w, f, 2.5, 0.9, 0.03)
        assert m.keys() == want.keys()
        for key in want:
            _close(want[key], m[key], key)
        alone = window_metrics_dicts([w], f, 2.5, 0.9, 0.03)[0]
        assert alone == m  # to the bit, whatever the window is stacked with


def test_more_than_one_period_is_refused_and_left_to_swim_metrics():
    s = _random_swim(np.random.default_rng(3), 301, 0.0, False, True)
    stacked = SwimInputs(**{f: None if getattr(s, f) is None else np.asarray(getattr(s, f))[None]
                            for f in s.__dataclass_fields__})
    assert stacked_window_metrics(stacked, 1.0, 2.5, 0.9) is None  # 3 s at 1 Hz
    assert stacked_window_metrics(stacked, 1 / 3.0, 2.5, 0.9) is not None
    with PikeSystem() as fish:
        fish.run(1.0, record=False)
        t0, before = fish.time, fish.master.signals.copy()
        swim = fish.run(2.5)
        t, rows = np.concatenate([[t0], swim.t]), np.vstack([before, swim.rows])
        long_window, short_window = metrics_of_windows([(fish, t, rows, 0.0), (fish, t[:101], rows[:101], 0.0)])
        assert long_window["periods_measured"] == 2 and short_window["periods_measured"] == 1
        # a window's figures are its own, whatever it is measured with: here with one of as many
        # samples over two periods (every other sample of 2 s)
        alone = metrics_of_windows([(fish, t[:101], rows[:101], 0.0)])[0]
        sparse, short_again = metrics_of_windows([(fish, t[::2][:101], rows[::2][:101], 0.0),
                                                  (fish, t[:101], rows[:101], 0.0)])
        assert sparse["periods_measured"] == 2 and short_again == alone == short_window
        geometry = BodyGeometry.of_system(fish)
        direct = swim_metrics(swim_inputs(t, rows, fish.master.signal_index, geometry), fish.command.frequency,
                              fish.fish_mass(), geometry.length, 0.0)
        assert long_window == direct  # the multi-period window is swim_metrics's own
