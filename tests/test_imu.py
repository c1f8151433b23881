"""Imu.fmu (fmu_src/imu/doc.md) by invariants and known limits: at rest it reads its bias
plus gravity on z with the noise the datasheet's density and its filter give; a constant
yaw rate gives the centripetal and lever-arm terms; a sine is attenuated at the bandwidth
as the filter says; outputs step by one LSB and stop at the full-scale range; the same
seed gives the same samples, another seed other noise; an FMU state replays exactly."""
from __future__ import annotations

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from robofish_cosim.paths import fmu_path

G = 9.80665
QUIET = {"acc_noise_density": 0.0, "gyro_noise_density": 0.0, "acc_bias_sigma": 0.0, "gyro_bias_sigma": 0.0,
         "acc_bias_walk": 0.0, "gyro_bias_walk": 0.0}
FINE = {"acc_lsb": 1e-9, "gyro_lsb": 1e-9}


@pytest.fixture(scope="module")
def imu(tmp_path_factory):
    fmu = fmu_path("Imu")
    md = read_model_description(str(fmu))
    return fmu, md, {v.name: v.valueReference for v in md.modelVariables}, extract(str(fmu), str(tmp_path_factory.mktemp("imu")))


def open_imu(imu, seed: int = 0, name: str = "imu", **params) -> FMU2Slave:
    fmu, md, vr, d = imu
    s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier="Imu", instanceName=name)
    s.vr = vr
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.setInteger([vr["seed"]], [seed])
    for k, v in params.items():
        s.setReal([vr[k]], [float(v)])
    s.enterInitializationMode()
    s.exitInitializationMode()
    s.t = 0.0
    return s


def run(s: FMU2Slave, inputs: np.ndarray, h: float, outputs) -> np.ndarray:
    """Step with inputs (n x 3: u, v, r); the outputs after each step."""
    ins = [s.vr[n] for n in ("u", "v", "r")]
    outs = [s.vr[n] for n in outputs]
    rows = []
    for u, v, r in inputs:
        s.setReal(ins, [float(u), float(v), float(r)])
        s.doStep(s.t, h)
        s.t += h
        rows.append(s.getReal(outs))
    return np.array(rows)


def butterworth(fc: float, dt: float):
    k = np.tan(np.pi * fc * dt)
    norm = 1.0 / (1.0 + np.sqrt(2.0) * k + k * k)
    b0 = k * k * norm
    return np.array([b0, 2 * b0, b0]), np.array([1.0, 2 * (k * k - 1) * norm, (1 - np.sqrt(2.0) * k + k * k) * norm])


def noise_gain(fc: float, dt: float, n: int = 4000) -> float:
    """sqrt(sum h^2) of the filter's impulse response: white noise of one sample through it."""
    b, a = butterworth(fc, dt)
    x = np.zeros(n)
    x[0] = 1.0
    y = np.zeros(n)
    for i in range(n):
        y[i] = sum(b[j] * x[i - j] for j in range(3) if i - j >= 0) - sum(a[j] * y[i - j] for j in (1, 2) if i - j >= 0)
    return float(np.sqrt(np.sum(y ** 2)))


def test_at_rest_it_reads_bias_plus_gravity_with_the_datasheet_noise(imu):
    s = open_imu(imu, seed=3, acc_bias_walk=0.0, gyro_bias_walk=0.0)
    vr = s.vr
    params = dict(zip(("acc_noise_density", "acc_bandwidth", "gyro_noise_density", "gyro_bandwidth", "dt"),
                      s.getReal([vr[n] for n in ("acc_noise_density", "acc_bandwidth", "gyro_noise_density",
                                                 "gyro_bandwidth", "dt")])))
    names = [f"acc[{i}]" for i in (1, 2, 3)] + [f"gyro[{i}]" for i in (1, 2, 3)]
    bias_names = [f"acc_bias[{i}]" for i in (1, 2, 3)] + [f"gyro_bias[{i}]" for i in (1, 2, 3)]
    bias = np.array(s.getReal([vr[n] for n in bias_names]))
    n = 20000
    y = run(s, np.zeros((n, 3)), params["dt"], names)[200:]  # one sample per step
    s.freeInstance()
    assert np.all(bias != 0.0) and np.all(np.abs(bias[:3]) < 5 * 0.196133) and np.all(np.abs(bias[3:]) < 5 * 0.01746)
    dt = params["dt"]
    sd = [params["acc_noise_density"] * np.sqrt(0.5 / dt) * noise_gain(params["acc_bandwidth"], dt)] * 3 + \
         [params["gyro_noise_density"] * np.sqrt(0.5 / dt) * noise_gain(params["gyro_bandwidth"], dt)] * 3
    expected_mean = bias + np.array([0.0, 0.0, G, 0.0, 0.0, 0.0])
    # the filtered noise is correlated over a few samples: the mean's tolerance allows for it
    assert np.all(np.abs(y.mean(axis=0) - expected_mean) < 6 * np.array(sd) / np.sqrt(len(y) / 10))
    assert np.allclose(y.std(axis=0), sd, rtol=0.05), (y.std(axis=0), sd)
    # 0.019 m/s2 and 2.7e-3 rad/s for the BMI088 at 145 Hz and 116 Hz
    assert 0.015 < sd[0] < 0.025 and 0.002 < sd[3] < 0.0032


def test_a_constant_yaw_rate_gives_the_centripetal_and_lever_arm_terms(imu):
    u, r, px, py = 0.3, 1.2, 0.05, 0.02
    s = open_imu(imu, mount_x=px, mount_y=py, **QUIET, **FINE)
    ins = np.tile([u, 0.0, r], (50, 1))
    s.setReal([s.vr[n] for n in ("u", "v", "r")], [u, 0.0, r])  # also at the start: steady from t = 0
    y = run(s, ins, 0.01, ["acc[1]", "acc[2]", "acc[3]", "gyro[3]", "true_acc[1]", "true_acc[2]"])
    s.freeInstance()
    fx, fy = -r * r * px, r * u - r * r * py   # -r^2 p_x; r u - r^2 p_y
    assert np.allclose(y[-1], [fx, fy, G, r, fx, fy], atol=1e-7)


def test_a_sine_is_attenuated_at_the_bandwidth_as_the_filter_says(imu):
    dt = 1e-3
    s = open_imu(imu, **QUIET, **FINE)
    fc = s.getReal([s.vr["acc_bandwidth"]])[0]
    gains = {}
    for f in (2.0, fc, 400.0):
        t = np.arange(1, 3001) * dt
        w = 2 * np.pi * f
        amp = 0.1 / w  # du/dt of amplitude about 0.1 m/s2 (the discrete difference a little less)
        u = -amp * np.cos(w * t)
        s.reset()
        s.setupExperiment(startTime=0.0)
        s.setReal([s.vr[k] for k in QUIET], list(QUIET.values()))
        s.setReal([s.vr[k] for k in FINE], list(FINE.values()))
        s.setReal([s.vr["u"]], [-amp])
        s.enterInitializationMode()
        s.exitInitializationMode()
        s.t = 0.0
        y = run(s, np.c_[u, np.zeros_like(u), np.zeros_like(u)], dt, ["acc[1]"])[:, 0]
        x = np.diff(np.r_[-amp, u]) / dt   # what the IMU differentiates: the step's du/dt
        tail = slice(1000, None)
        fit = np.c_[np.sin(w * t[tail]), np.cos(w * t[tail])]
        gains[f] = (np.hypot(*np.linalg.lstsq(fit, y[tail], rcond=None)[0]) /
                    np.hypot(*np.linalg.lstsq(fit, x[tail], rcond=None)[0]))
    s.freeInstance()
    assert abs(gains[2.0] - 1.0) < 1e-3
    assert abs(gains[fc] - 1 / np.sqrt(2)) < 2e-3, gains   # -3 dB at the bandwidth
    b, a = butterworth(fc, dt)  # the filter at fc, evaluated at 400 Hz
    z = np.exp(-1j * 2 * np.pi * 400.0 * dt)
    h400 = abs((b[0] + b[1] * z + b[2] * z * z) / (a[0] + a[1] * z + a[2] * z * z))
    assert abs(gains[400.0] - h400) < 2e-3 and h400 < 0.2


def test_outputs_step_by_one_lsb_and_stop_at_the_full_scale(imu):
    s = open_imu(imu, **QUIET)
    lsb, fs, glsb, gfs = s.getReal([s.vr[n] for n in ("acc_lsb", "acc_full_scale", "gyro_lsb", "gyro_full_scale")])
    ramp = np.c_[np.zeros(400), np.zeros(400), np.linspace(0.0, 0.02, 400)]   # r: a slow ramp of the yaw rate
    y = run(s, ramp, 0.01, ["gyro[3]", "acc[1]"])
    levels = np.unique(y[:, 0])
    assert len(levels) > 40 and np.allclose(np.diff(levels), glsb, rtol=1e-9)
    assert np.allclose(y[:, 1] / lsb, np.round(y[:, 1] / lsb), atol=1e-6)
    # saturation: r u far beyond +-3 g, r beyond +-500 deg/s; the largest code, symmetric
    big = run(s, np.tile([10.0, 0.0, 50.0], (20, 1)), 0.01, ["acc[2]", "gyro[3]", "true_acc[2]"])[-1]
    assert big[0] == pytest.approx(np.floor(fs / lsb) * lsb, rel=1e-12) and big[2] > 10 * fs
    assert big[1] == pytest.approx(np.floor(gfs / glsb) * glsb, rel=1e-12)
    neg = run(s, np.tile([10.0, 0.0, -50.0], (20, 1)), 0.01, ["acc[2]", "gyro[3]"])[-1]
    assert neg[0] == -big[0] and neg[1] == -big[1]
    s.freeInstance()


def test_same_seed_same_samples_other_seed_other_noise(imu):
    ins = np.c_[0.3 * np.sin(np.arange(300) * 0.01), 0.1 * np.cos(np.arange(300) * 0.06), np.zeros(300) + 0.2]
    outs = ["acc[1]", "acc[2]", "gyro[3]", "acc_bias[1]"]
    a = run(open_imu(imu, seed=7, name="a"), ins, 0.01, outs)
    b = run(open_imu(imu, seed=7, name="b"), ins, 0.01, outs)
    c = run(open_imu(imu, seed=8, name="c"), ins, 0.01, outs)
    assert np.array_equal(a, b)
    assert np.mean(a[:, :3] != c[:, :3]) > 0.9 and a[0, 3] != c[0, 3]


def test_fmu_state_get_set_and_serialize_reproduce_the_samples(imu):
    s = open_imu(imu, seed=5)
    ins = np.c_[np.linspace(0, 0.4, 200), 0.05 * np.sin(np.arange(200) * 0.3), 0.5 * np.cos(np.arange(200) * 0.2)]
    outs = ["acc[1]", "acc[2]", "gyro[3]", "acc_mean[1]", "gyro_bias[3]"]
    run(s, ins[:100], 0.01, outs)
    state = s.getFMUstate()
    blob = s.serializeFMUstate(state)
    t0 = s.t
    first = run(s, ins[100:], 0.01, outs)
    s.setFMUstate(state)
    s.t = t0
    assert np.array_equal(run(s, ins[100:], 0.01, outs), first)
    s.setFMUstate(s.deSerializeFMUstate(blob))
    s.t = t0
    assert np.array_equal(run(s, ins[100:], 0.01, outs), first)
    bad = bytearray(blob)
    bad[len(bad) // 2] ^= 1
    with pytest.raises(FMICallException):
        s.deSerializeFMUstate(bytes(bad))
    s.freeFMUstate(state)
    s.freeInstance()


def test_a_bandwidth_at_the_sample_rate_is_refused_with_a_message(imu):
    fmu, md, vr, d = imu
    s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier="Imu", instanceName="bad")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.setReal([vr["acc_bandwidth"]], [600.0])  # dt = 1 ms: Nyquist 500 Hz
    s.enterInitializationMode()
    with pytest.raises(FMICallException):
        s.exitInitializationMode()
    s.freeInstance()
