"""The firmware's estimator (firmware/rf_estimator.c, docs/firmware.md "Speeds from the IMU")
and Controller.fmu deciding on it: the estimator recovers a known motion from its specific
forces and calibrates a bias away, refuses bad input; Controller.fmu with `signals = 1` in a
[system] of Pike + Imu + Controller rests for its calibration, then swims and decides on
estimates within the documented error of the truth, and its FMU state replays."""
from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from robofish_cosim.cli import main as cli_main
from robofish_cosim.paths import fmu_path

ROOT = Path(__file__).resolve().parents[1]
AGENT = ROOT / "agents" / "trained" / "seed0" / "agent.pt"
F, I32 = ctypes.c_float, ctypes.c_int32
FLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-Wdouble-promotion", "-Wconversion", "-fPIC", "-shared"]


@pytest.fixture(scope="module")
def est_lib(tmp_path_factory):
    out = tmp_path_factory.mktemp("est") / "est.so"
    r = subprocess.run(["gcc", *FLAGS, str(ROOT / "firmware" / "rf_estimator.c"), "-o", str(out), "-lm"],
                       capture_output=True, text=True)
    assert r.returncode == 0 and not r.stderr.strip(), r.stderr
    lib = ctypes.CDLL(str(out))
    lib.rf_est_size.restype = ctypes.c_size_t
    lib.rf_est_init.argtypes = [ctypes.c_void_p, F, F, F, F]
    for name in ("rf_est_calibrate", "rf_est_update"):
        getattr(lib, name).argtypes = [ctypes.c_void_p, F, F, F, I32]
    return lib


def estimator(lib, dt=1e-3, mount=(0.0, 0.0), lag=0.0):
    e = ctypes.create_string_buffer(lib.rf_est_size())
    assert lib.rf_est_init(e, dt, *mount, lag) == 0
    return e


def period(lib, e):
    u, vr = F(), F()
    status = lib.rf_est_period(e, ctypes.byref(u), ctypes.byref(vr))
    return status, u.value, vr.value


def test_constant_acceleration_from_rest_and_a_calibrated_bias(est_lib):
    lib = est_lib
    e = estimator(lib)
    bias = (0.19, -0.08, 0.012)
    for _ in range(2000):  # 2 s held still: the bias alone
        assert lib.rf_est_calibrate(e, *bias, 1) == 0
    assert lib.rf_est_start(e) == 0
    assert lib.rf_est_calibrate(e, *bias, 1) == 1   # not after the start
    a = 0.2
    for _ in range(1000):  # 1 s at 0.2 m/s2 forward, samples at 1 kHz
        assert lib.rf_est_update(e, a + bias[0], bias[1], bias[2], 1) == 0
    st, mean_u, v_range = period(lib, e)
    # u at the sample ends k dt, k = 1..1000: mean a dt (1001) / 2
    assert st == 0 and mean_u == pytest.approx(a * 1e-3 * 1001 / 2, rel=1e-4) and v_range < 1e-6


def test_the_lateral_range_of_a_sway_is_recovered_without_drift(est_lib):
    lib = est_lib
    e = estimator(lib)
    lib.rf_est_start(e)
    amp, w, dt = 0.05, 2 * np.pi, 1e-3   # v = amp sin(w t): dv/dt = amp w cos(w t)
    ranges = []
    for p in range(5):
        for k in range(1000):
            t = (p * 1000 + k + 0.5) * dt   # the derivative at the sample period's middle: exact for the Euler sum
            assert lib.rf_est_update(e, 0.0, amp * w * np.cos(w * t) + 0.003, 0.0, 1) == 0   # with a bias left
        st, mean_u, v_range = period(lib, e)
        ranges.append(v_range)
    assert np.allclose(ranges, 2 * amp, rtol=2e-3), ranges   # the 0.003 m/s2 left is taken off with the line


def test_block_means_and_single_samples_give_the_same_speed(est_lib):
    lib = est_lib
    one, ten = estimator(lib), estimator(lib)
    lib.rf_est_start(one)
    lib.rf_est_start(ten)
    a = 0.3 * np.sin(np.arange(2000) * 2 * np.pi / 1000)
    for k in range(0, 2000, 10):
        for x in a[k:k + 10]:
            lib.rf_est_update(one, float(x), 0.0, 0.0, 1)
        lib.rf_est_update(ten, float(np.mean(a[k:k + 10])), 0.0, 0.0, 10)
    u1, u10 = F(), F()
    lib.rf_est_velocity(one, ctypes.byref(u1), None)
    lib.rf_est_velocity(ten, ctypes.byref(u10), None)
    assert abs(u1.value - u10.value) < 1e-5


def test_bad_input_is_refused_and_changes_nothing(est_lib):
    lib = est_lib
    assert lib.rf_est_init(None, 1e-3, 0.0, 0.0, 0.0) == 1
    e = ctypes.create_string_buffer(lib.rf_est_size())
    for args in ((0.0, 0.0, 0.0, 0.0), (1e-3, 2.0, 0.0, 0.0), (float("nan"), 0.0, 0.0, 0.0), (1e-3, 0.0, 0.0, 0.5)):
        assert lib.rf_est_init(e, *args) == 1
    e = estimator(lib)
    assert lib.rf_est_update(e, 0.1, 0.0, 0.0, 1) == 2   # not started
    lib.rf_est_start(e)
    before = e.raw
    for bad in ((float("nan"), 0.0, 0.0, 1), (0.0, 1e4, 0.0, 1), (0.0, 0.0, 100.0, 1), (0.0, 0.0, 0.0, 0)):
        assert lib.rf_est_update(e, *bad) == 1
    assert e.raw == before
    assert period(lib, e)[0] == 1   # fewer than 2 blocks


def test_hostile_calls_under_asan_and_ubsan(tmp_path):
    """tests/c/estimator_fuzz.c: 50 000 random calls with NaN, inf, huge and edge values and
    bad block sizes: no sanitizer report, statuses as the header says, refused calls change
    nothing."""
    import os
    from fmu_harness import ENV, SANITIZERS
    exe = tmp_path / "estimator_fuzz"
    r = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-g", "-O1", *SANITIZERS,
                        f"-I{ROOT / 'firmware'}", str(ROOT / "tests" / "c" / "estimator_fuzz.c"),
                        str(ROOT / "firmware" / "rf_estimator.c"), "-o", str(exe), "-lm"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([str(exe), "20261222", "50000"], capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, **ENV))
    assert r.returncode == 0 and "runtime error" not in r.stderr and "ERROR" not in r.stderr, r.stderr[-3000:]
    accepted = int(r.stdout.split()[-2])
    assert "estimator fuzz OK" in r.stdout and 10000 < accepted < 50000, r.stdout


# ---------------------------------------------------------------- Controller.fmu, signals = 1

@pytest.fixture(scope="module")
def controller_fmu(tmp_path_factory) -> Path:
    """Controller.fmu of the shipped agent as `export-firmware --fmu` builds it, without the
    example's vectors (tests/test_firmware_fmu.py tests the verb)."""
    from robofish_cosim.experiments.export.firmware import start_parameters
    from robofish_cosim.experiments.export.fmu import build_fmu
    from robofish_cosim.experiments.export.host_library import build_library
    out = tmp_path_factory.mktemp("fw_imu")
    build_library(AGENT, out, True, 0)
    amps, lags = start_parameters(AGENT, "optimised")
    return build_fmu(out, out / "Controller.fmu", AGENT.name, 0, [float(v) for v in (*amps, *lags)])


def imu_system(tmp: Path, fmu: Path, duration: float, calibration: float = 5.0) -> Path:
    """Pike + Imu + Controller (signals = 1), a head-on current from 30 s."""
    shutil.copy(fmu, tmp / "Controller.fmu")
    conn = [("pike.u", "imu.u"), ("pike.v", "imu.v"), ("pike.r", "imu.r"), ("imu.acc_mean[1]", "controller.acc_x"),
            ("imu.acc_mean[2]", "controller.acc_y"), ("imu.gyro_mean[3]", "controller.gyro_z")] + \
        [(f"controller.{s}[{i}]", f"pike.{s}[{i}]") for s in ("theta", "dtheta", "ddtheta") for i in range(1, 5)]
    text = (f'name = "sil_imu"\nconfiguration = "paper"\nduration = {duration}\n'
            '\n[[disturbance]]\ntype = "current"\nvelocity = [-0.1, 0.0]\nstart = 30.0\n'
            '\n[system]\norder = ["controller", "ncpg", "pike", "imu"]\n'
            '\n[[system.fmu]]\nname = "controller"\npath = "Controller.fmu"\nmodel = "Controller"\n'
            f'\n[[system.fmu]]\nname = "imu"\npath = "{fmu_path("Imu")}"\nmodel = "Imu"\n'
            + "".join(f'\n[[system.connection]]\nfrom = "{a}"\nto = "{b}"\n' for a, b in conn)
            + f'\n[parameters.controller]\nsignals = 1\ncalibration_time = {calibration}\n\n[parameters.imu]\nseed = 0\n')
    (tmp / "sil_imu.toml").write_text(text)
    return tmp / "sil_imu.toml"


def test_controller_fmu_rests_calibrates_and_decides_on_estimates(controller_fmu, tmp_path):
    from robofish_cosim.io.trace_reader import read_trace
    sc = imu_system(tmp_path, controller_fmu, 42.01)
    assert cli_main(["run", str(sc), "--out", str(tmp_path / "out"), "--no-plots", "--quiet"]) == 0
    trace = read_trace(tmp_path / "out" / "trace.mcap")
    tab, sig = trace.table("/fmu/values"), trace.table("/signals")
    t, u, v = (np.asarray(sig[k]) for k in ("t", "u", "v"))
    assert np.allclose(np.asarray(tab["t"]), t)
    assert np.abs(u[t <= 5.0]).max() < 1e-9   # at rest while it calibrates
    n = np.asarray(tab["controller.decisions"])
    at = np.nonzero(np.diff(n))[0] + 1
    # 5 s of calibration, then the first decision after 10 swimming periods, then every 3
    assert np.allclose(t[at][:3] - 0.01, [15.0, 18.0, 21.0]) and len(at) == 10
    est_u, est_vr = np.asarray(tab["controller.mean_u"])[at], np.asarray(tab["controller.v_range"])[at]
    true_u = np.array([u[i - 100:i].mean() for i in at])   # the period that ended at the decision's step start
    true_vr = np.array([np.ptp(v[i - 100:i]) for i in at])
    print("mean u errors", np.round(est_u - true_u, 4), "v range errors", np.round(est_vr - true_vr, 4))
    assert np.abs(est_u - true_u).max() < 0.03 and np.abs(est_vr - true_vr).max() < 0.06   # measured: 0.014, 0.035
    assert np.asarray(tab["controller.online_updates"])[-1] > 0


@pytest.mark.parametrize("input_timing", [0, 1])
def test_controller_fmu_imu_state_replays_and_bad_imu_settings_are_refused(controller_fmu, tmp_path, input_timing):
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(str(controller_fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(controller_fmu), str(tmp_path / "x")),
                  modelIdentifier="Controller", instanceName="c")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.setInteger([vr["signals"], vr["online_learning"], vr["input_timing"]], [1, 1, input_timing])
    for name, bad in (("calibration_time", -1.0), ("imu_dt", 0.0), ("imu_mount_x", 5.0)):
        with pytest.raises(FMICallException):
            s.setReal([vr[name]], [bad])
    with pytest.raises(FMICallException):
        s.setInteger([vr["signals"]], [2])
    s.setReal([vr["calibration_time"]], [1.0])
    s.enterInitializationMode()
    s.exitInitializationMode()
    rng = np.random.default_rng(0)
    ins = [vr["acc_x"], vr["acc_y"], vr["gyro_z"]]
    outs = [vr[k] for k in ("theta[4]", "u_estimate", "v_estimate", "mean_u", "v_range")]

    def steps(k0, k1, rows=None):
        got = []
        for k in range(k0, k1):
            x = rows[k - k0] if rows is not None else [0.01 * rng.standard_normal() + (0.2 if k > 100 else 0.0),
                                                       0.3 * np.sin(0.06 * k), 0.2 * np.cos(0.06 * k)]
            s.setReal(ins, list(x))
            s.doStep(k * 0.01, 0.01)
            got.append(list(x) + s.getReal(outs))
        return np.array(got)
    first = steps(0, 300)
    assert np.all(first[:99, 3] == 0.0) and first[150, 3] != 0.0   # the tail still during the 1 s of calibration
    state = s.getFMUstate()
    blob = s.serializeFMUstate(state)
    a = steps(300, 1250)   # the first decision at 11 s: 1 s at rest, then 10 periods
    s.setFMUstate(s.deSerializeFMUstate(blob))
    b = steps(300, 1250, a[:, :3])
    assert np.array_equal(a, b) and s.getInteger([vr["decisions"]])[0] > 0
    with pytest.raises(FMICallException):
        s.setReal([vr["acc_x"]], [1e6])
    s.freeFMUstate(state)
    s.freeInstance()
