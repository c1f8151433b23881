"""N-CPG FMU: the behaviour section 3 of the paper promises, by invariants and limits."""
from __future__ import annotations

import math

import numpy as np
import pytest

from robofish_cosim.cosim.fmu import FMU
from robofish_cosim.cosim.fmu_errors import FMUError
from robofish_cosim.experiments.cpg_tools.cpg_alone import OUTPUTS, run_ncpg, steady_frequency, steady_lags_deg
from robofish_cosim.task.command import cpg_inputs
from robofish_cosim.task.paper import PAPER_AMPLITUDES_DEG, PAPER_FREQUENCY_HZ, PAPER_PHASE_LAGS_DEG

PAPER = cpg_inputs(PAPER_AMPLITUDES_DEG, PAPER_PHASE_LAGS_DEG, PAPER_FREQUENCY_HZ)
DT = 1e-3
ALPHA, COUPLING = 20.0, 2.18
R_STEADY = math.sqrt(1 + COUPLING / ALPHA)   # steady radius of every oscillator


@pytest.fixture(scope="module")
def paper_run():
    return run_ncpg(12.0, start=PAPER)


def test_steady_state_has_commanded_lags_frequency_and_amplitude(paper_run):
    lags = steady_lags_deg(paper_run, PAPER_FREQUENCY_HZ)
    assert np.max(np.abs(lags - PAPER_PHASE_LAGS_DEG)) < 1.0, lags
    f = steady_frequency(paper_run)
    assert abs(f - PAPER_FREQUENCY_HZ) / PAPER_FREQUENCY_HZ < 0.005, f
    tail = paper_run.theta[-2000:]
    ratio = np.abs(tail).max(axis=0) / np.deg2rad(PAPER_AMPLITUDES_DEG)
    # Fig. 4: a fixed amplitude error, the same for every joint, 5.3 % at alpha = 20.
    assert np.all(np.abs(ratio - 1.053) < 0.005), ratio
    assert np.ptp(ratio) < 1e-3
    assert np.all(np.abs(ratio - R_STEADY) < 2e-3)


def test_start_from_rest_grows_without_overshoot(paper_run):
    """From r0 = 0.01 the tail starts straight and the amplitude grows to its steady value
    without overshooting it (CF must not turn the first-order radial growth into a
    second-order one)."""
    peak = np.abs(paper_run.theta).max(axis=0) / np.deg2rad(PAPER_AMPLITUDES_DEG)
    assert np.all(peak < R_STEADY * 1.005), peak
    assert np.abs(paper_run.theta[0]).max() < 0.01 * np.deg2rad(25)


@pytest.mark.parametrize("lags", [(0.0, 0.0, 0.0), (60.0, 60.0, 60.0), (5.0, 45.0, 20.0)])
def test_steady_lags_across_the_range(lags):
    run = run_ncpg(12.0, start=cpg_inputs((20, 20, 30, 40), lags, 2.0))
    assert np.max(np.abs(steady_lags_deg(run, 2.0) - lags)) < 1.0


def test_outputs_are_mutually_consistent(paper_run):
    th, dth, ddth = paper_run.theta, paper_run.dtheta, paper_run.ddtheta
    # explicit Euler: theta advances by exactly dtheta * dt in each control period
    assert np.max(np.abs((th[1:] - th[:-1]) / DT - dth[:-1])) < 1e-9
    steady = slice(4000, None)
    fd = (dth[1:] - dth[:-1]) / DT
    assert np.max(np.abs(fd[steady] - ddth[:-1][steady])) < 0.01 * np.max(np.abs(ddth[steady]))


def max_steady_step(amplitude_deg: float, frequency: float = 1.0) -> float:
    """Largest change of theta in one control period on the steady cycle."""
    return np.deg2rad(amplitude_deg) * R_STEADY * 2 * math.pi * frequency * DT


def test_amplitude_changes_keep_theta_continuous():
    schedule = [(3.0, cpg_inputs((20, 30, 40, 60), None, None)),    # increase
                (6.0, cpg_inputs((10, 15, 20, 25), None, None)),    # decrease by more than half
                (9.0, cpg_inputs((0, 15, 20, 60), None, None)),     # switch joint 1 off
                (16.0, cpg_inputs((30, 30, 30, 30), None, None))]   # and on again
    run = run_ncpg(26.0, start=PAPER, schedule=schedule)
    steps = np.abs(np.diff(run.theta, axis=0)).max(axis=0)
    assert np.all(steps <= 1.1 * max_steady_step(60.0)), steps
    # and the commanded amplitudes are reached
    assert np.allclose(np.abs(run.theta[-2000:]).max(axis=0), np.deg2rad(30) * R_STEADY, rtol=0.01)
    joint1_off = run.theta[int(15.0 / DT):int(16.0 / DT), 0]
    assert np.max(np.abs(joint1_off)) < 1e-3


DRASTIC = [(3.0, cpg_inputs((60, 60, 60, 60), (0, 0, 0), 2.0))]


def test_drastic_change_is_bounded_in_normalised_mode():
    run = run_ncpg(8.0, start=PAPER, schedule=DRASTIC, parameters={"r0": 1.0})
    steady_peak = np.deg2rad(60) * R_STEADY * 2 * math.pi * 2.0
    after = slice(int(3.0 / DT), None)
    peak = np.abs(run.dtheta[after]).max()
    assert peak < 1.05 * steady_peak, (peak, steady_peak)
    # CF (eq. 9) bounds the joint acceleration: below twice the steady peak A omega^2 r
    omega = 4 * math.pi
    steady_accel = np.deg2rad(60) * R_STEADY * omega ** 2
    accel = np.abs(np.diff(run.dtheta[after], axis=0)).max() / DT
    assert accel < 2.0 * steady_accel, (accel, steady_accel)


def test_cf_removes_the_derivative_jump_and_leaves_the_steady_cycle_alone():
    on = run_ncpg(8.0, start=PAPER, schedule=DRASTIC, parameters={"r0": R_STEADY})
    off = run_ncpg(8.0, start=PAPER, schedule=DRASTIC, parameters={"r0": R_STEADY, "constrain": False})
    before = slice(0, int(3.0 / DT))
    assert np.array_equal(on.theta[before], off.theta[before])  # the bound never touches the steady cycle
    after = slice(int(3.0 / DT) - 1, int(3.2 / DT))
    jump_on = np.abs(np.diff(on.dtheta[after], axis=0)).max()
    jump_off = np.abs(np.diff(off.dtheta[after], axis=0)).max()
    assert jump_off > 10 * jump_on, (jump_off, jump_on)


def test_original_mode_spikes_where_the_normalised_one_does_not():
    # The original CPG's learning rate matched to the normalised one at the start
    # amplitude (alpha A1^2 = 20): the jump to 60 deg overshoots (Fig. 3(c)).
    alpha = 20.0 / np.deg2rad(10.0) ** 2
    run = run_ncpg(8.0, start=PAPER, schedule=DRASTIC, parameters={"normalized": False, "alpha": alpha, "r0": 1.0})
    steady_peak = np.deg2rad(60) * 2 * math.pi * 2.0
    peak = np.abs(run.dtheta[int(3.0 / DT):]).max()
    assert peak > 5 * steady_peak, (peak, steady_peak)


def test_original_mode_divergence_is_reported_not_hidden():
    run = run_ncpg(5.0, start=PAPER, schedule=DRASTIC, stop_on_error=True,
                   parameters={"normalized": False, "alpha": 2000.0, "r0": 1.0})
    assert run.error and "diverged" in run.error and "oscillator" in run.error
    assert run.t[-1] < 3.1 and np.all(np.isfinite(run.theta))


def test_one_hour_of_random_jumps_stays_bounded():
    rng = np.random.default_rng(7)
    schedule = []
    for t in np.arange(1.0, 3600.0, 1.7):
        amps = np.sort(rng.uniform(0, 60, 4))
        schedule.append((float(t), cpg_inputs(amps, rng.uniform(0, 60, 3), float(rng.uniform(0.05, 10.0)))))
    run = run_ncpg(3600.0, start=PAPER, schedule=schedule, step=0.1)
    assert np.all(np.isfinite(run.theta)) and np.all(np.isfinite(run.dtheta))
    radius = np.hypot(run.x, run.y)
    assert radius.max() < 1.5, radius.max()
    assert np.abs(run.theta).max() < 1.5 * np.deg2rad(60)


def _run_alone(path, inputs, duration=3.0):
    return run_ncpg(duration, start=inputs, step=0.01, fmu=FMU(path))


def test_two_instances_do_not_interfere(ncpg_fmu):
    a_in = PAPER
    b_in = cpg_inputs((5, 30, 40, 50), (10, 20, 30), 2.5)
    alone_a = _run_alone(ncpg_fmu, a_in)
    alone_b = _run_alone(ncpg_fmu, b_in)
    with FMU(ncpg_fmu, "a") as a, FMU(ncpg_fmu, "b") as b:
        a.initialize(0.0, a_in)
        b.initialize(0.0, b_in)
        buf_a, buf_b = a.buffer(OUTPUTS), b.buffer(OUTPUTS)
        for _ in range(300):
            a.do_step(0.01)
            b.do_step(0.01)
        ya, yb = a.get_real(buf_a).copy(), b.get_real(buf_b).copy()
    assert np.array_equal(ya[:4], alone_a.theta[-1])
    assert np.array_equal(yb[:4], alone_b.theta[-1])


def test_serialized_state_continues_bit_identically(ncpg_fmu):
    with FMU(ncpg_fmu) as f:
        f.initialize(0.0, PAPER)
        buf = f.buffer(OUTPUTS)
        for _ in range(100):
            f.do_step(0.01)
        blob = f.serialize_state(f.get_state())
        t_mid = f.time
        f.set(cpg_inputs((20, 25, 30, 35), None, 1.5))
        first = []
        for _ in range(200):
            f.do_step(0.01)
            first.append(f.get_real(buf).copy())
        f.set_state(f.deserialize_state(blob), t_mid)
        f.set(cpg_inputs((20, 25, 30, 35), None, 1.5))
        second = []
        for _ in range(200):
            f.do_step(0.01)
            second.append(f.get_real(buf).copy())
    assert np.array_equal(np.array(first), np.array(second))


@pytest.mark.parametrize("name, value, words", [
    ("amplitude[1]", float("nan"), ["amplitude[1]", "not a finite"]),
    ("amplitude[2]", np.deg2rad(61.0), ["amplitude[2]", "outside its range"]),
    ("phase_lag[3]", -0.01, ["phase_lag[3]", "outside its range"]),
    ("frequency", 0.0, ["frequency", "outside its range [0.01, 10]"]),
    ("frequency", float("inf"), ["frequency", "not a finite"]),
    ("theta[1]", 0.1, ["theta[1]", "cannot be set"]),
])
def test_wrong_input_is_refused_with_a_message(ncpg_fmu, name, value, words):
    with FMU(ncpg_fmu) as f:
        f.initialize(0.0, PAPER)
        before = f.get(OUTPUTS)
        with pytest.raises(FMUError) as e:
            f.set({name: value})
        for w in words:
            assert w in str(e.value)
        f.do_step(0.01)  # the instance is still usable, nothing was stored
        assert f.get(["frequency"])["frequency"] == 1.0 and before


def test_wrong_state_and_step_are_refused(ncpg_fmu):
    with FMU(ncpg_fmu) as f:
        with pytest.raises(FMUError, match="not allowed in state 'instantiated'"):
            f.do_step(0.01)
        f.initialize(0.0, PAPER)
        with pytest.raises(FMUError, match="fixed and can only be set before initialization"):
            f.set({"alpha": 10.0})
        with pytest.raises(FMUError, match="must be > 0"):
            f.do_step(0.0)
        with pytest.raises(KeyError, match="no variable 'amplitude\\[5\\]'"):
            f.set({"amplitude[5]": 0.1})


def test_cf_fit_reproduces_the_default_coefficients(ncpg_fmu):
    """`robofish cpg fit-cf` gives the FMU's default CF slope (doc.md: c2 = 1.33, c0 = 0,
    with c0 floored at 2 in the defaults), and the steady changes sit inside the bound."""
    from fmpy import read_model_description
    from robofish_cosim.experiments.cpg_tools.cf_fit import fit
    c0, c2, omegas, accs = fit()
    start = {v.name: float(v.start) for v in read_model_description(str(ncpg_fmu)).modelVariables if v.name.startswith("cf_")}
    assert c2 == pytest.approx(start["cf_c2"], rel=0.01)
    assert c0 <= start["cf_c0"]
    assert np.all(accs < start["cf_c0"] + start["cf_c2"] * omegas ** 2)
    assert np.all(accs > 0.7 * (start["cf_c0"] + start["cf_c2"] * omegas ** 2) - start["cf_c0"])
