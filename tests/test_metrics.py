"""The swimming metrics (task/metrics.py) by their known limits: a straight translation,
a head yawing in place, a sinusoidal tail of known Strouhal number, running integrals
whose rate is known, a current that holds the fish in place."""
from __future__ import annotations

import math

import numpy as np
import pytest

from robofish_cosim.task.metrics import (SwimInputs, Window, cost_of_transport, mean_rate, net_speed,
                                         point_lateral_velocity, positive_power, speed_through_water,
                                         strouhal_number, swim_metrics, tail_excursion, yaw_amplitude)
from robofish_cosim.task.paper import G
from robofish_cosim.task.span_metrics import phase_summary

H = 0.01


def _swim(t, x, y, psi, u, v, r, tip_x=None, tip_y=None, current=(0.0, 0.0), power=(0.5, 0.5, 0.5, 0.5),
          positive=None, hydro=1.5, electrical=None):
    n = len(t)
    vx, vy = np.gradient(x, t), np.gradient(y, t)
    per_joint = lambda p: np.outer(t, p)  # noqa: E731  running integrals of constant powers
    return SwimInputs(t=t, x=x, y=y, psi=psi, u=u, v=v, r=r, vx=vx, vy=vy, current_x=np.full(n, current[0]),
                      current_y=np.full(n, current[1]), tip_x=x - 0.5 if tip_x is None else tip_x,
                      tip_y=y if tip_y is None else tip_y, work=per_joint(power),
                      positive_work=per_joint(positive or power), hydro_work=hydro * t,
                      electrical_energy=None if electrical is None else per_joint(electrical))


def test_positive_power_counts_no_negative_joint_work():
    tau = np.array([[1.0, -2.0], [-1.0, 3.0]])
    omega = np.array([[2.0, 1.0], [1.0, 1.0]])   # powers [[2, -2], [-1, 3]]
    assert positive_power(tau, omega).tolist() == [2.0, 3.0]


def test_cost_of_transport_is_energy_per_weight_and_distance():
    assert cost_of_transport(2.0, 2.5, 0.4) == pytest.approx(2.0 / (2.5 * G * 0.4))
    assert cost_of_transport(2.0, 2.5, 0.0) is None


def test_window_takes_whole_periods_only():
    t = np.arange(0, 3.55 + H / 2, H)
    w = Window.of(t, 1.0)
    assert (w.t0, w.t1, w.periods) == (0.0, 3.0, 3)
    assert len(w.edges()) == 3
    short = Window.of(t[:50], 1.0)  # less than a period: the window as it is
    assert short.periods == 0 and short.t1 == pytest.approx(0.49)


def test_straight_translation_has_net_speed_u_no_yaw_and_the_centre_of_mass_v():
    t = np.arange(0, 5 + H / 2, H)
    u = 0.3
    s = _swim(t, u * t, np.zeros_like(t), np.zeros_like(t), np.full_like(t, u), np.zeros_like(t), np.zeros_like(t))
    m = swim_metrics(s, 1.0, 2.5, 0.8, imu_distance=0.1)
    assert m["net_speed"] == pytest.approx(u, rel=1e-12)
    assert m["mean_forward_speed"] == pytest.approx(u, rel=1e-12)
    assert m["head_yaw_amplitude_deg"] == pytest.approx(0.0, abs=1e-12)
    assert m["lateral_velocity_range_imu"] == pytest.approx(0.0, abs=1e-12)
    assert m["tail_excursion"] == pytest.approx(0.0, abs=1e-12)
    assert m["periods_measured"] == 5


def test_a_head_circling_back_has_net_speed_zero_while_its_surge_is_positive():
    """The head swims forward (in its own frame) around a circle once per period: u > 0 all
    along, and it is back where it started after every period."""
    t = np.arange(0, 4 + H / 2, H)
    R, f = 0.2, 1.0
    phi = 2 * np.pi * f * t
    s = _swim(t, R * np.cos(phi), R * np.sin(phi), phi + np.pi / 2, np.full_like(t, R * 2 * np.pi * f), 0 * t,
              np.full_like(t, 2 * np.pi * f))
    m = swim_metrics(s, f, 2.5, 0.8)
    assert m["mean_forward_speed"] == pytest.approx(1.2566, rel=1e-3)
    assert m["net_speed"] == pytest.approx(0.0, abs=1e-9)
    assert m["strouhal_number"] is None and m["cost_of_transport"] is None


def test_yaw_amplitude_ignores_a_steady_turn():
    t = np.arange(0, 3 + H / 2, H)
    psi = 0.2 * np.sin(2 * np.pi * t) + 0.7 * t
    assert yaw_amplitude(t, psi, Window.of(t, 1.0)) == pytest.approx(0.2, rel=1e-3)


def test_lateral_velocity_at_a_point_ahead_is_v_plus_r_d():
    v, r = np.array([0.1, -0.2]), np.array([2.0, 1.0])
    assert point_lateral_velocity(v, r, 0.15).tolist() == pytest.approx([0.1 + 0.3, -0.2 + 0.15])
    # a head turning in place about its centre of mass: v = 0 there, r d at the nose
    t = np.arange(0, 2 + H / 2, H)
    psi = 0.3 * np.sin(2 * np.pi * t)
    r = 0.3 * 2 * np.pi * np.cos(2 * np.pi * t)
    s = _swim(t, 0.3 * t, 0 * t, psi, np.full_like(t, 0.3), 0 * t, r)
    m0, m_nose = swim_metrics(s, 1.0, 2.5, 0.8, 0.0), swim_metrics(s, 1.0, 2.5, 0.8, 0.15)
    assert m0["lateral_velocity_range_imu"] == 0.0 == m0["lateral_velocity_range"]
    assert m_nose["lateral_velocity_range_imu"] == pytest.approx(2 * 0.15 * 0.3 * 2 * np.pi, rel=1e-3)


@pytest.mark.parametrize("heading", [0.0, 1.0, -2.5])
def test_a_sinusoidal_tail_gives_its_known_strouhal_number(heading):
    t = np.arange(0, 6 + H / 2, H)
    U, f, a = 0.4, 1.5, 0.06   # speed, tail-beat frequency, tail amplitude (excursion 2a)
    e, n = np.array([math.cos(heading), math.sin(heading)]), np.array([-math.sin(heading), math.cos(heading)])
    head = np.outer(U * t, e) + [0.3, -0.1]
    tip = head - 0.7 * e + np.outer(a * np.sin(2 * np.pi * f * t), n)
    s = _swim(t, head[:, 0], head[:, 1], np.full_like(t, heading), np.full_like(t, U), 0 * t, 0 * t,
              tip_x=tip[:, 0], tip_y=tip[:, 1])
    m = swim_metrics(s, f, 2.5, 0.8)
    # a sampled sine's peak-to-peak is 2a within (pi f h)^2 / 2
    assert m["tail_excursion"] == pytest.approx(2 * a, rel=2e-3)
    assert m["tail_excursion_body_lengths"] == pytest.approx(2 * a / 0.8, rel=2e-3)
    assert m["strouhal_number"] == pytest.approx(2 * a * f / U, rel=2e-3)
    assert strouhal_number(2 * a, f, U) == pytest.approx(0.45)


def test_tail_excursion_is_across_the_path_not_along_it():
    t = np.arange(0, 2 + H / 2, H)
    x = 0.3 * t
    tip_x = x - 0.7 + 0.05 * np.sin(2 * np.pi * t)   # the tip moving only along the path
    w = Window.of(t, 1.0)
    assert tail_excursion(t, tip_x, 0 * t, x, 0 * t, 0 * t, w) == pytest.approx(0.0, abs=1e-12)


def test_mean_powers_come_from_the_running_integrals():
    t = np.arange(0, 4.5 + H / 2, H)
    s = _swim(t, 0.25 * t, 0 * t, 0 * t, np.full_like(t, 0.25), 0 * t, 0 * t, power=(0.1, 0.2, 0.3, 0.4),
              positive=(0.2, 0.3, 0.4, 0.5), hydro=0.9)
    m = swim_metrics(s, 1.0, 2.0, 0.8)
    assert m["mean_joint_power"] == pytest.approx([0.1, 0.2, 0.3, 0.4], rel=1e-9)
    assert m["mean_power"] == pytest.approx(1.0, rel=1e-9)
    assert m["mean_positive_power"] == pytest.approx(1.4, rel=1e-9)
    assert m["mean_dissipated_power"] == pytest.approx(0.9, rel=1e-9)
    assert m["cost_of_transport"] == pytest.approx(1.4 / (2.0 * G * 0.25), rel=1e-9)
    assert m["cost_of_transport_basis"] == "positive_mechanical"
    assert "mean_electrical_power" not in m
    with_servo = swim_metrics(_swim(t, 0.25 * t, 0 * t, 0 * t, np.full_like(t, 0.25), 0 * t, 0 * t,
                                    electrical=(1.0, 1.5, 2.0, 0.5)), 1.0, 2.0, 0.8)
    assert with_servo["mean_electrical_power"] == pytest.approx(5.0, rel=1e-9)
    assert with_servo["cost_of_transport"] == pytest.approx(5.0 / (2.0 * G * 0.25), rel=1e-9)
    assert with_servo["cost_of_transport_basis"] == "electrical"
    assert with_servo["cost_of_transport_mechanical"] == pytest.approx(2.0 / (2.0 * G * 0.25), rel=1e-9)


def test_mean_rate_is_over_whole_periods_only():
    """A power that is 1 W in whole periods and 100 W in the leftover half period."""
    t = np.arange(0, 2.5 + H / 2, H)
    energy = np.where(t <= 2.0, t, 2.0 + 100 * (t - 2.0))
    assert mean_rate(t, energy, Window.of(t, 1.0)) == pytest.approx(1.0, rel=1e-12)


def test_speed_is_taken_through_the_water_and_sway_is_not_progress():
    t = np.arange(0, 10 + H / 2, H)
    # held in place against a 0.3 m/s head-on current: it still swims 0.3 m/s through the water
    w = Window.of(t, 1.0)
    held = speed_through_water(t, 0 * t, 0.05 * np.sin(2 * np.pi * t), np.full_like(t, -0.3), 0 * t, w)
    assert held == pytest.approx(0.3, rel=1e-9)
    assert net_speed(t, 0 * t, 0.05 * np.sin(2 * np.pi * t), w) == pytest.approx(0.0, abs=1e-12)
    # swaying sideways while advancing at 0.2 m/s: the net speed is 0.2, not the mean |velocity|
    assert net_speed(t, 0.2 * t, 0.05 * np.sin(2 * np.pi * t), w) == pytest.approx(0.2, rel=1e-9)


def test_phase_summary_cuts_phases_and_skips_the_settling_periods():
    t = np.arange(0, 10 + H / 2, H)
    u = np.where(t <= 5.0, 0.2, 0.4)
    x = np.concatenate([[0.0], np.cumsum(u[1:] * H)])
    s = _swim(t, x, 0 * t, 0 * t, u, 0 * t, 0 * t)
    phases = phase_summary(s, np.ones_like(t), [5.0], 10.0, 1.0, 2.0, 0.8)
    assert [p["start"] for p in phases] == [0.0, 5.0]
    assert [p["measured_from"] for p in phases] == [1.0, 6.0]
    assert [p["periods_measured"] for p in phases] == [4, 4]
    assert phases[0]["net_speed"] == pytest.approx(0.2, rel=1e-9)
    assert phases[1]["net_speed"] == pytest.approx(0.4, rel=1e-9)
    assert phases[1]["displacement"][0] == pytest.approx(2.0, rel=1e-9)
