"""What docs/scenarios.md states is what the code does: the disturbance envelope (`start`,
`ramp`, `end`) for every kind, and the measured explanation of scenarios/servo_fault.toml."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from robofish_cosim.figures.phase_marks import phase_marks
from robofish_cosim.paths import SCENARIO_DIR
from robofish_cosim.scenario import parse_scenario
from robofish_cosim.scenario.disturbances import SERVO_FAULT_PARAMETERS, servo_fault_values

DOC = Path(__file__).resolve().parent.parent / "docs" / "scenarios.md"


def test_the_envelope_is_what_the_scenario_docs_say():
    """docs/scenarios.md: start = 10, ramp = 2, end = 20 is at half strength at 11 s and at
    21 s (end + ramp / 2: the ramp out begins at `end`), full from 12 s to 20 s, 0 from 22 s;
    for every kind, e scales as the doc's table says."""
    doc = {"name": "envelope", "duration": 30.0, "servo": "standard", "disturbance": [
        {"type": "current", "velocity": [-0.2, 0.1], "start": 10.0, "ramp": 2.0, "end": 20.0},
        {"type": "actuator_fault", "joint": 2, "efficiency": 0.4, "start": 10.0, "ramp": 2.0, "end": 20.0},
        {"type": "servo_fault", "joint": 4, "stall_torque_factor": 0.5, "stuck": True, "start": 10.0, "ramp": 2.0,
         "end": 20.0}]}
    sc = parse_scenario(doc)
    current, fault, servo = sc.disturbances.items
    times = np.array([9.99, 11.0, 12.0, 16.0, 20.0, 21.0, 22.0, 25.0])
    strength = np.array([0.0, 0.5, 1.0, 1.0, 1.0, 0.5, 0.0, 0.0])
    assert np.allclose(current.envelope(times)[0], strength)
    assert np.allclose(sc.disturbances.current(times)[0], strength[:, None] * [-0.2, 0.1])
    assert np.allclose(fault.factors(times)[:, 1], 1 - strength * (1 - 0.4))
    for t, e in zip(times, strength):
        torque, _speed, stuck = servo.levels(float(t))
        assert np.isclose(torque, 1 - e * 0.5) and np.isclose(stuck, e)
    base = {f"{n}[4]": 1.0 for n in SERVO_FAULT_PARAMETERS}
    assert servo_fault_values([servo], base, 21.0)["coulomb_friction[4]"] == pytest.approx(1.0 + 0.5 * 4.0)
    # the plots' marks and the summary's phases break at the same times
    marks = phase_marks(sc.settings())
    assert sorted({r.start for r in marks.ramps} | {r.stop for r in marks.ramps}) == \
        sc.disturbances.phase_boundaries(sc.duration) == [10.0, 12.0, 20.0, 22.0]



def test_the_docs_say_that_the_ramp_out_begins_at_end():
    text = " ".join(DOC.read_text().split())
    assert "when the ramp out **begins** (at least `start + ramp`)" in text
    assert "is at half strength at 11 s and at 21 s, full from 12 s to 20 s, and 0 from 22 s" in text


def test_the_servo_fault_ramp_phase_is_one_fifth_of_a_stroke_not_a_faster_fish(tmp_path):
    """docs/scenarios.md, "What scenarios/servo_fault.toml shows": the ramp phase's u is that
    of the same fifth of a healthy stroke, and over whole strokes the jam slows the fish."""
    from robofish_cosim.experiments.single_run.run import run_scenario
    from robofish_cosim.io.trace_reader import read_trace
    res = run_scenario(SCENARIO_DIR / "servo_fault.toml", tmp_path, duration=15.0, plots=False)
    ramp = next(p for p in res.summary["phases"] if p["label"] == "tail servo stuck (ramp)")
    before = next(p for p in res.summary["phases"] if p["label"] == "no disturbance")
    assert ramp["periods_measured"] == 0 and ramp["mean_forward_speed"] > before["mean_forward_speed"] + 0.04
    tr = read_trace(tmp_path / "trace.mcap")
    head, joints = tr.table("/head/state"), tr.table("/pike/joints")

    def u(a, b):
        return head["u"][(head["t"] >= a) & (head["t"] < b)].mean()
    assert ramp["mean_forward_speed"] == pytest.approx(u(9.0, 9.2), abs=0.005)  # the same fifth, healthy
    assert u(14.0, 15.0) < 0.7 * u(9.0, 10.0)
    tail = np.rad2deg(joints["joint_angle"][(joints["t"] >= 14.0) & (joints["t"] < 15.0), 3])
    assert np.ptp(tail) / 2 < 3.0  # the jammed tail hardly swings
