"""Turning with joint offsets (docs/turning.md, studies/turning.py, scenarios/turn.toml).

The documented convention: a positive offset on the joints bends the tail to starboard
(head-frame -y) and turns the fish clockwise seen from above (psi, counter-clockwise from
world x, decreases): a right turn.  Each test swims the paper's gait at 1 Hz from rest
(settle 10 periods, measure 12), a fraction of a second of CPU per run."""
from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from robofish_cosim.cosim.fish import PikeSystem
from robofish_cosim.experiments.single_run.run import run_scenario
from robofish_cosim.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"docs_{name}", ROOT / "studies" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


turning = _load("turning")
validation = _load("validation")


@pytest.fixture(scope="module")
def fish():
    with PikeSystem() as f:
        yield f


@pytest.fixture(scope="module")
def turns(fish):
    """(mode, offset) -> measured steady turn, computed once for the module."""
    out = {}
    for mode in turning.MODES:
        for b in (-15.0, -5.0, 0.0, 5.0, 10.0, 15.0, 20.0):
            out[mode, b] = turning.measure_turn(fish, turning.offsets_for(mode, b))
    return out


def test_positive_offset_bends_the_tail_to_starboard():
    geom = validation.pike_geometry()
    tip = validation.tail_tip(np.zeros(1), np.zeros(1), np.zeros(1), np.deg2rad([[10.0] * 4]), geom)
    assert tip[0, 1] < -0.1  # head frame: x forward, y to port; the tail tip goes to -y


@pytest.mark.parametrize("mode", list(turning.MODES))
def test_positive_offset_turns_clockwise(turns, mode):
    m = turns[mode, 10.0]
    assert m["turn"] == "right" and m["yaw_rate"] < -0.1  # rad/s: psi decreases
    # the circle's centre lies to the right of the direction of travel
    x, y, psi = m["x"], m["y"], m["psi"]
    heading = np.array([math.cos(psi[-100:].mean()), math.sin(psi[-100:].mean())])
    to_centre = np.array(m["centre"]) - np.array([x[-100:].mean(), y[-100:].mean()])
    assert heading[0] * to_centre[1] - heading[1] * to_centre[0] < 0
    assert abs(np.hypot(*to_centre) - m["radius"]) < 0.1 * m["radius"]


@pytest.mark.parametrize("mode", list(turning.MODES))
def test_negative_offset_turns_counter_clockwise(turns, mode):
    assert turns[mode, -5.0]["turn"] == "left" and turns[mode, -5.0]["yaw_rate"] > 0.05


@pytest.mark.parametrize("mode", list(turning.MODES))
def test_zero_offset_swims_straight(turns, mode):
    m = turns[mode, 0.0]
    assert m["turn"] == "straight" and m["radius"] == math.inf
    assert abs(m["yaw_rate"]) < 1e-6  # rad/s of period-mean heading
    # period-mean positions lie on a straight line (sway averages out over whole periods)
    n = turning.MEASURE_PERIODS
    px = np.array([c.mean() for c in np.array_split(m["x"], n)])
    py = np.array([c.mean() for c in np.array_split(m["y"], n)])
    d = np.array([px[-1] - px[0], py[-1] - py[0]])
    normal = np.array([-d[1], d[0]]) / np.hypot(*d)
    assert np.ptp(np.column_stack([px, py]) @ normal) < 1e-6


@pytest.mark.parametrize("mode", list(turning.MODES))
def test_larger_offset_gives_a_smaller_radius(turns, mode):
    radii = [turns[mode, b]["radius"] for b in (5.0, 10.0, 15.0, 20.0)]
    assert all(a > b for a, b in zip(radii, radii[1:])), radii
    rates = [abs(turns[mode, b]["yaw_rate"]) for b in (5.0, 10.0, 15.0, 20.0)]
    assert all(a < b for a, b in zip(rates, rates[1:])), rates


def test_all_joints_turn_tighter_than_tail_joints(turns):
    assert turns["all joints", 10.0]["radius"] < turns["tail joints 3-4", 10.0]["radius"]


@pytest.mark.parametrize("mode", list(turning.MODES))
@pytest.mark.parametrize("b", [5.0, 15.0])
def test_mirror_symmetry(turns, mode, b):
    plus, minus = turns[mode, b], turns[mode, -b]
    assert plus["turn"] == "right" and minus["turn"] == "left"
    assert abs(plus["radius"] / minus["radius"] - 1.0) < 0.02
    assert abs(plus["yaw_rate"] / -minus["yaw_rate"] - 1.0) < 0.02


def test_fit_circle_recovers_a_known_circle():
    t = np.linspace(0.0, 1.5, 300)
    x = 2.0 + 0.7 * np.cos(t) + 0.01 * np.sin(40 * t)
    y = -1.0 + 0.7 * np.sin(t)
    xc, yc, r = turning.fit_circle(x, y)
    assert abs(xc - 2.0) < 0.02 and abs(yc + 1.0) < 0.02 and abs(r - 0.7) < 0.02


def test_turn_scenario_turns_right_by_about_90_deg(tmp_path):
    sc = load_scenario(ROOT / "scenarios" / "turn.toml")
    assert [c.time for c in sc.schedule] == [5.0, 15.0]
    res = run_scenario(sc, tmp_path, trace=False, plots=False)
    phases = res.summary["phases"]
    assert [p["start"] for p in phases] == [0.0, 5.0, 15.0]
    before = math.degrees(math.atan2(*phases[0]["mean_ground_velocity"][::-1]))
    after = math.degrees(math.atan2(*phases[2]["mean_ground_velocity"][::-1]))
    change = (after - before + 180.0) % 360.0 - 180.0
    assert -120.0 < change < -60.0, change  # clockwise: a right turn
