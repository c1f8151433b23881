"""Pike FMU: physics by invariants and known limits, driven by prescribed analytic joint motion.

The gait is theta_i = s(t) A_i sin(2 pi f t - phi_i) with a C2 ramp s(t) (quintic
smoothstep over `RAMP` seconds) and its exact first and second derivatives, handed to
the FMU at the start of every communication step as theta, dtheta, ddtheta.  No CPG.
"""
from __future__ import annotations

import math
import re

import numpy as np
import pytest

from robofish_cosim.cosim.fmu import FMU
from robofish_cosim.cosim.fmu_errors import FMUError
from robofish_cosim.paths import fmu_path

DEG = math.pi / 180
PAPER_A = np.array([10.0, 15.0, 20.0, 25.0]) * DEG * 1.053   # N-CPG steady overshoot 5.3 %
PAPER_LAGS = np.array([30.0, 15.0, 15.0]) * DEG
RAMP = 2.0
H = 0.01                       # communication step of the RL loop
OUT = ("x", "y", "psi", "u", "v", "r", "vx", "vy", "com_x", "com_y", "power", "thrust")
JOINT = [f"{n}[{i}]" for n in ("theta", "dtheta", "ddtheta") for i in range(1, 5)]


@pytest.fixture(scope="session")
def pike_fmu():
    return fmu_path("Pike")


def gait(A=PAPER_A, lags=PAPER_LAGS, f=1.0, ramp=RAMP):
    A = np.asarray(A, float)
    phi = np.concatenate([[0.0], np.cumsum(lags)])
    w = 2 * math.pi * f

    def at(t):
        if t >= ramp:
            s, s1, s2 = 1.0, 0.0, 0.0
        else:
            x = t / ramp
            s = x**3 * (10 - 15 * x + 6 * x * x)
            s1 = 30 * x * x * (1 - x) ** 2 / ramp
            s2 = 60 * x * (1 - x) * (1 - 2 * x) / ramp**2
        a = w * t - phi
        sn, cs = np.sin(a), np.cos(a)
        return np.concatenate([A * s * sn, A * (s1 * sn + s * w * cs),
                               A * (s2 * sn + 2 * s1 * w * cs - s * w * w * sn)])
    return at


class Swim:
    """One Pike instance stepped with a prescribed gait and a current function."""

    def __init__(self, path, h=H, motion=None, current=None, unzip_dir=None, **params):
        self.fmu = FMU(path, unzip_dir=unzip_dir)
        self.h = h
        self.motion = motion or gait()
        self.current = current
        self.inp = self.fmu.buffer(JOINT + ["current_x", "current_y"])
        self.cur = self.fmu.buffer(["current_x", "current_y"])
        self.out = self.fmu.buffer(OUT)
        self.k = 0
        self._set_inputs(0.0)
        self.fmu.initialize(parameters=params)

    def _set_inputs(self, t):
        self.inp.values[:12] = self.motion(t)
        c = self.current(t) if self.current else ((0.0, 0.0), (0.0, 0.0))
        self.inp.values[12:] = c[0]
        self.fmu.set_real(self.inp)
        if self.current and self.fmu.can_interpolate_inputs:
            self.fmu.set_real_input_derivatives(self.cur, 1, np.asarray(c[1], float))

    def run(self, T):
        n = int(round(T / self.h))
        rec = np.empty((n + 1, len(OUT)))
        rec[0] = self.fmu.get_real(self.out)
        for i in range(n):
            t = self.k * self.h
            self._set_inputs(t)
            self.fmu.do_step(self.h)
            self.k += 1
            rec[i + 1] = self.fmu.get_real(self.out)
        return {name: rec[:, j] for j, name in enumerate(OUT)} | {
            "t": (np.arange(n + 1) + self.k - n) * self.h}

    def close(self):
        self.fmu.close()


def swim(path, T, **kw):
    s = Swim(path, **kw)
    try:
        return s.run(T)
    finally:
        s.close()


def last_period(r, f=1.0):
    m = r["t"] >= r["t"][-1] - 1.0 / f - 1e-9
    return {k: v[m] for k, v in r.items()}


# ---------------------------------------------------------------- momentum and symmetry

def test_centre_of_mass_stays_put_in_vacuum(pike_fmu):
    """rho = 0: no external force, so the CoM of the whole fish cannot move while the
    tail flaps (the head does move: it recoils)."""
    big = np.array([20.0, 30.0, 40.0, 50.0]) * DEG
    r = swim(pike_fmu, 10.0, motion=gait(A=big), rho=0.0)
    drift = np.hypot(r["com_x"] - r["com_x"][0], r["com_y"] - r["com_y"][0]).max()
    assert drift < 1e-6, drift
    assert np.ptp(r["x"]) > 1e-3 and np.ptp(r["psi"]) > 0.1      # the head recoils


def test_vacuum_servo_work_over_a_period_vanishes(pike_fmu):
    """rho = 0 and periodic shape: the kinetic energy is periodic, so the servos' work over
    one period (integral of the `power` output, i.e. of sum torque_i dtheta_i) is zero.
    Checks the tail-to-head torque recursion.  Small h = dt: where a new step's inputs
    differ from the end of the last step's second-order expansion (by O(h^2) in rate), the
    joint-rate jump does impulsive work that `power` does not see, O(h) per period."""
    r = swim(pike_fmu, 2.0, h=1e-4, motion=gait(ramp=1.0), rho=0.0, dt=1e-4)
    p = last_period(r)["power"][:-1]
    assert abs(p.mean()) < 0.01 * np.abs(p).mean(), (p.mean(), np.abs(p).mean())


def test_symmetric_gait_swims_straight(pike_fmu):
    """No offsets: the mean heading per period settles to a constant.  A steady turn at a
    yaw rate below 3e-4 rad/s would need a radius beyond 1 km at 0.3 m/s: call it straight."""
    r = swim(pike_fmu, 20.0)
    t, psi = r["t"], r["psi"]
    means = np.array([psi[(t >= k) & (t < k + 1 - 1e-9)].mean() for k in range(10, 20)])
    rate = np.polyfit(np.arange(10, 20) + 0.5, means, 1)[0]
    assert abs(rate) < 3e-4, rate
    assert np.ptp(means) < 1e-3, means


def test_mirrored_gait_mirrors_the_trajectory(pike_fmu):
    """Reflection symmetry y -> -y: negated joint angles give y, psi, v, r negated."""
    a = swim(pike_fmu, 5.0)
    b = swim(pike_fmu, 5.0, motion=gait(A=-PAPER_A))
    for k, sgn in (("x", 1), ("u", 1), ("y", -1), ("psi", -1), ("v", -1), ("r", -1)):
        np.testing.assert_allclose(b[k], sgn * a[k], rtol=0, atol=1e-12, err_msg=k)


# ---------------------------------------------------------------- speed versus amplitude

AMPLITUDE_SCALES = (0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75)


def test_zero_amplitude_means_no_motion(pike_fmu):
    r = swim(pike_fmu, 3.0, motion=gait(A=np.zeros(4)))
    for k in ("x", "y", "psi", "u", "v", "r", "power", "thrust"):
        assert np.all(r[k] == 0.0), k


def test_forward_speed_grows_with_amplitude(pike_fmu):
    """At 1 Hz, the paper's amplitude pattern scaled by 0.25 .. 1.75 (the last joint up to
    46 deg): the mean forward speed rises monotonically (doc.md: it saturates near 2x, where
    the fin works broadside to the flow at the ends of its stroke)."""
    speeds = []
    for k in AMPLITUDE_SCALES:
        r = last_period(swim(pike_fmu, 14.0, motion=gait(A=k * PAPER_A)))
        speeds.append(r["u"][:-1].mean())
    assert speeds[0] > 0.005
    assert np.all(np.diff(speeds) > 0.01), speeds


def test_paper_gait_speed_and_lateral_range(pike_fmu):
    """Prescribed paper gait (times the N-CPG's 1.053) against the calibration targets
    0.30 m/s and 0.24 m/s (the coupled check is in tests/test_calibration.py)."""
    r = last_period(swim(pike_fmu, 20.0))
    u, vrange = r["u"][:-1].mean(), np.ptp(r["v"])
    assert abs(u - 0.30) < 0.01, u
    assert abs(vrange - 0.24) < 0.02, vrange
    assert r["thrust"][:-1].mean() > 0 and r["power"][:-1].mean() > 0


# ---------------------------------------------------------------- convergence

def test_internal_step_convergence_is_fourth_order(pike_fmu):
    """RK4 at dt = 10, 5, 2.5 ms with the same 10 ms communication step (the joint motion
    within a step is the same quadratic for every dt, so only the integrator changes),
    against a 0.3125 ms reference: the observed order over the two halvings,
    log2(e_10 / e_2.5) / 2, of the whole 10 s pose trajectory is about 4.7 (3.5 for the
    first halving, 5.9 for the second: the quadratic drag |w| w is only C1 where a
    body's normal velocity changes sign, so single halvings scatter around 4).  A first-
    or second-order integrator would show 1 or 2.  At the default 1 ms, halving dt moves
    the 10 s pose by less than 1e-8 m."""
    def pose(dt):
        r = swim(pike_fmu, 10.0, dt=dt)
        return np.array([r["x"], r["y"], r["psi"]])
    ref = pose(0.0003125)
    e = {dt: np.abs(pose(dt) - ref).max() for dt in (0.01, 0.005, 0.0025)}
    order = math.log2(e[0.01] / e[0.0025]) / 2
    print(f"observed order {order:.2f} (errors {e})")
    assert 3.3 < order < 6.0, (order, e)
    assert e[0.01] > e[0.005] > e[0.0025]
    end = lambda r: np.array([r["x"][-1], r["y"][-1], r["psi"][-1]])  # noqa: E731
    assert np.abs(end(swim(pike_fmu, 10.0, dt=0.001)) - end(swim(pike_fmu, 10.0, dt=0.0005))).max() < 1e-8


# ---------------------------------------------------------------- currents

def test_uniform_current_is_galilean(pike_fmu):
    """A fish at rest relative to a uniform steady current swims exactly as in still water,
    carried along by the current: pose(t) = pose_still(t) + c t."""
    c = np.array([-0.1, 0.07])
    still = swim(pike_fmu, 5.0)
    moving = swim(pike_fmu, 5.0, current=lambda t: (c, (0.0, 0.0)), u0=c[0], v0=c[1])
    np.testing.assert_allclose(moving["x"], still["x"] + c[0] * still["t"], atol=1e-9)
    np.testing.assert_allclose(moving["y"], still["y"] + c[1] * still["t"], atol=1e-9)
    np.testing.assert_allclose(moving["psi"], still["psi"], atol=1e-9)


def test_head_on_current_lowers_ground_speed(pike_fmu):
    still = last_period(swim(pike_fmu, 14.0))
    head_on = last_period(swim(pike_fmu, 14.0, current=lambda t: ((-0.1, 0.0), (0.0, 0.0))))
    dv = still["vx"][:-1].mean() - head_on["vx"][:-1].mean()
    assert abs(dv - 0.1) < 0.01, dv


def test_cross_current_drifts_the_fish_sideways(pike_fmu):
    """A 0.1 m/s cross current switched on at t = 0 turns the fish a little while the water
    gets it moving (about 6 deg), then it swims straight again and is carried along:
    mean ground velocity - current = the still-water mean velocity turned by the heading
    change (Galilean invariance of the steady state)."""
    c = np.array([0.0, 0.1])
    still = last_period(swim(pike_fmu, 16.0))
    cross = last_period(swim(pike_fmu, 16.0, current=lambda t: (c, (0.0, 0.0))))
    vs = np.array([still["vx"][:-1].mean(), still["vy"][:-1].mean()])
    vc = np.array([cross["vx"][:-1].mean(), cross["vy"][:-1].mean()])
    dpsi = cross["psi"][:-1].mean() - still["psi"][:-1].mean()
    rot = np.array([[math.cos(dpsi), -math.sin(dpsi)], [math.sin(dpsi), math.cos(dpsi)]])
    np.testing.assert_allclose(vc - c, rot @ vs, atol=2e-3)
    assert vc[1] > 0.05 and abs(dpsi) < 0.2


def test_accelerating_current_carries_a_neutrally_buoyant_fish(pike_fmu):
    """Still tail, current ramping at a = 0.05 m/s2 (values and first derivatives handed to
    the FMU): Froude-Krylov plus added-mass forces accelerate a fish of the water's density
    with the water, vx = a t (the default masses are rho V to 4 digits)."""
    a = 0.05
    r = swim(pike_fmu, 4.0, motion=gait(A=np.zeros(4)), current=lambda t: ((a * t, 0.0), (a, 0.0)))
    np.testing.assert_allclose(r["vx"], a * r["t"], rtol=0, atol=1e-3 * a * 4.0)
    assert np.abs(r["vy"]).max() < 1e-12 and np.abs(r["psi"]).max() < 1e-12


# ---------------------------------------------------------------- FMI behaviour

@pytest.mark.parametrize("name,value", [("theta[2]", float("nan")), ("dtheta[3]", float("inf")),
                                        ("theta[4]", 95 * DEG), ("theta[1]", -91 * DEG),
                                        ("current_x", float("-inf"))])
def test_bad_input_is_refused_naming_the_variable(pike_fmu, name, value):
    s = Swim(pike_fmu)
    try:
        s.run(0.1)
        with pytest.raises(FMUError, match=re.escape(name)):
            s.fmu.set({name: value})
        s.run(0.1)                                   # the refused call changed nothing
    finally:
        s.close()


@pytest.mark.parametrize("name,value", [("head_mass", 0.0), ("link_length[2]", 0.0),
                                        ("fin_aspect_ratio", 0.0), ("rho", -1.0)])
def test_bad_parameter_is_refused(pike_fmu, name, value):
    f = FMU(pike_fmu)
    try:
        with pytest.raises(FMUError, match=re.escape(name)):
            f.set({name: value})
    finally:
        f.close()


def test_two_instances_do_not_interfere(pike_fmu):
    alone = swim(pike_fmu, 2.0)
    a = Swim(pike_fmu)
    b = Swim(pike_fmu, motion=gait(A=2 * PAPER_A, f=1.7), rho=800.0, ct=0.1)
    try:
        ra, rb = [], []
        for _ in range(20):
            ra.append(a.run(0.1))
            rb.append(b.run(0.1))
        x = np.concatenate([ra[0]["x"][:1]] + [r["x"][1:] for r in ra])
        np.testing.assert_array_equal(x, alone["x"])
    finally:
        a.close()
        b.close()


def test_serialized_state_continues_bit_identically(pike_fmu):
    s = Swim(pike_fmu, current=lambda t: ((0.05 * math.sin(t), 0.02), (0.05 * math.cos(t), 0.0)))
    try:
        s.run(3.0)
        state = s.fmu.get_state()
        blob = s.fmu.serialize_state(state)
        s.fmu.free_state(state)
        k, t = s.k, s.fmu.time
        first = s.run(2.0)
        restored = s.fmu.deserialize_state(blob)
        s.fmu.set_state(restored, t)
        s.fmu.free_state(restored)
        s.k = k
        again = s.run(2.0)
        for key in OUT:
            np.testing.assert_array_equal(again[key], first[key], err_msg=key)
    finally:
        s.close()
