"""A run's plots: the servo panel with servos (and none without), the phases' events labelled
and their ramps shaded, the same from a run and from its trace."""
from __future__ import annotations

import numpy as np
import pytest
from matplotlib.patches import Polygon, Rectangle

from robofish_cosim.figures import pyplot
from robofish_cosim.figures import run_plots
from robofish_cosim.figures.phase_marks import phase_marks
from robofish_cosim.figures.servo_panel import running_mean

SERVO_TITLES = ["servos: saturation", "servos: thermal load", "servos: electrical power"]

FAULT = """
name = "plotted_fault"
duration = 2.0
servo = "standard"

[[disturbance]]
type = "servo_fault"
label = "tail servo stuck"
joint = 4
stuck = true
start = 0.5
ramp = 0.2
end = 1.2

[[cpg.schedule]]
time = 1.5
frequency = 1.2
"""


def _signals(n=300, servos=True):
    t = np.linspace(0.0, 3.0, n)
    rng = np.random.default_rng(0)
    sig = {k: rng.normal(size=n) for k in ("x", "y", "u", "v", "power", "current_x", "current_y")}
    sig["theta"] = rng.normal(size=(n, 4))
    if servos:
        sig.update(saturation=rng.uniform(size=(n, 4)), thermal_load=np.linspace(0, 0.3, n)[:, None] * np.ones(4),
                   electrical_power=rng.uniform(1, 5, size=(n, 4)))
    return t, sig


def _titles(fig) -> list[str]:
    return [a.get_title(loc="left") for a in fig.axes]


def _phase_labels(fig) -> list[str]:
    return [tx.get_text().strip() for a in fig.axes for tx in a.texts if tx.get_gid() == "phase-label"]


def _event_lines(fig) -> list[list[float]]:
    return [sorted(round(float(ln.get_xdata()[0]), 9) for ln in ax.lines if ln.get_linestyle() == ":")
            for ax in fig.axes]


def _shaded_spans(ax) -> list[tuple[float, float]]:
    spans = []
    for p in ax.patches:
        if isinstance(p, (Polygon, Rectangle)):
            x = p.get_xy()[:, 0] if isinstance(p, Polygon) else np.array([p.get_x(), p.get_x() + p.get_width()])
            spans.append((round(float(x.min()), 9), round(float(x.max()), 9)))
    return sorted(spans)


def test_the_servo_panel_is_there_with_servos_and_absent_without():
    plt = pyplot()
    t, sig = _signals()
    fig = run_plots.signals_figure(t, sig, "x")
    try:
        assert _titles(fig)[-3:] == SERVO_TITLES and len(fig.axes) == 7
        sat_ax, thermal_ax, power_ax = fig.axes[-3:]
        assert len(sat_ax.lines) == 4 and [ln.get_label() for ln in sat_ax.lines] == [f"joint {j}" for j in range(1, 5)]
        assert np.allclose(thermal_ax.lines[0].get_ydata(), sig["thermal_load"][:, 0])
        assert "electrical" in power_ax.get_ylabel() and "(W)" in power_ax.get_ylabel()
    finally:
        plt.close(fig)
    t, kinematic = _signals(servos=False)
    fig = run_plots.signals_figure(t, kinematic, "x")
    try:
        assert len(fig.axes) == 4 and not any(s.startswith("servos") for s in _titles(fig))
    finally:
        plt.close(fig)


def test_the_saturation_is_drawn_as_the_fraction_of_the_last_second():
    t = np.arange(0, 3.0, 0.01)
    y = (np.arange(len(t)) % 4 == 0).astype(float)[:, None]  # at the limit one step in four
    m = running_mean(t, y, 1.0)
    assert np.allclose(m[150:], 0.25, atol=0.01) and m[0, 0] == 1.0


def test_events_are_labelled_and_ramps_shaded():
    marks = phase_marks({"duration": 30.0, "disturbances": [
        {"type": "servo_fault", "label": "tail servo stuck", "start": 10.0, "ramp": 0.2, "end": 20.0},
        {"type": "current", "start": 5.0}], "schedule": [{"time": 25.0, "frequency": 1.2}]})
    t, sig = _signals(3000)
    t = t * 10  # 0..30 s
    plt = pyplot()
    fig = run_plots.signals_figure(t, sig, "x", marks=marks)
    try:
        labels = _phase_labels(fig)
        assert labels == ["current", "tail servo stuck\n(in over 0.2 s)", "tail servo stuck ends\n(out over 0.2 s)",
                          "CPG: f = 1.2 Hz"]
        for ax in fig.axes:  # every axis: the ramps in and out shaded, a line at every event
            assert _shaded_spans(ax) == [(10.0, 10.2), (20.0, 20.2)]
            lines = {round(float(ln.get_xdata()[0]), 9) for ln in ax.lines if ln.get_linestyle() == ":"}
            assert lines == {5.0, 10.0, 10.2, 20.0, 20.2, 25.0}
        assert fig.axes[0].get_title().endswith("grey: a disturbance ramping in or out")
    finally:
        plt.close(fig)


@pytest.fixture(scope="module")
def fault_run(tmp_path_factory):
    from robofish_cosim.experiments.single_run.run import run_scenario
    base = tmp_path_factory.mktemp("plotted")
    (base / "fault.toml").write_text(FAULT)
    seen = {}
    real = run_plots.signals_figure

    def keep(*a, **k):
        fig = real(*a, **k)
        seen["run"] = (_titles(fig), _phase_labels(fig), [_shaded_spans(ax) for ax in fig.axes], _event_lines(fig))
        return fig
    mp = pytest.MonkeyPatch()
    mp.setattr(run_plots, "signals_figure", keep)
    try:
        res = run_scenario(base / "fault.toml", base / "out", plots=True)
    finally:
        mp.undo()
    assert res.status == "complete"
    return base / "out", seen


def test_a_servo_run_and_its_trace_plot_the_same_panels_and_events(fault_run, tmp_path):
    out, seen = fault_run
    titles, labels, spans, lines = seen["run"]
    assert titles[-3:] == SERVO_TITLES
    assert labels == ["tail servo stuck\n(in over 0.2 s)", "tail servo stuck ends\n(out over 0.2 s)", "CPG: f = 1.2 Hz"]
    assert spans[0] == [(0.5, 0.7), (1.2, 1.4)] and lines[-1] == [0.5, 0.7, 1.2, 1.4, 1.5]
    real = run_plots.signals_figure
    again = {}

    def keep(*a, **k):
        fig = real(*a, **k)
        again["trace"] = (_titles(fig), _phase_labels(fig), [_shaded_spans(ax) for ax in fig.axes],
                          _event_lines(fig))
        return fig
    mp = pytest.MonkeyPatch()
    mp.setattr(run_plots, "signals_figure", keep)
    try:
        paths = run_plots.plot_trace(out / "trace.mcap", tmp_path)
    finally:
        mp.undo()
    assert again["trace"] == seen["run"]
    from PIL import Image
    for p in paths:
        with Image.open(p) as im:
            assert im.size[0] > 500
    with Image.open(tmp_path / "signals.png") as im, Image.open(out / "signals.png") as im_run:
        assert im.size == im_run.size and im.size[1] > 7 * 200  # seven axes stacked


def test_a_kinematic_run_has_no_servo_panel(tmp_path):
    from robofish_cosim.experiments.single_run.run import run_scenario
    (tmp_path / "k.toml").write_text('name = "k"\nduration = 0.5\nconfiguration = "paper"\n')
    seen = {}
    real = run_plots.signals_figure

    def keep(*a, **k):
        fig = real(*a, **k)
        seen["titles"] = _titles(fig)
        return fig
    mp = pytest.MonkeyPatch()
    mp.setattr(run_plots, "signals_figure", keep)
    try:
        assert run_scenario(tmp_path / "k.toml", tmp_path / "out", trace=False, plots=True).status == "complete"
    finally:
        mp.undo()
    assert len(seen["titles"]) == 4 and not any(s.startswith("servos") for s in seen["titles"])


def test_a_trace_with_unreadable_settings_is_plotted_without_events():
    class Trace:
        path = "t.mcap"
        metadata = {"scenario": {"settings": "{not json"}}
    notes = []
    assert not run_plots.trace_marks(Trace(), notes.append)
    assert len(notes) == 1 and "scenario.settings is unreadable" in notes[0]
