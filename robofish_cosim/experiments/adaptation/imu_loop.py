"""The exported firmware deciding on IMU estimates: the co-simulated pike, Imu.fmu on its head
and the firmware's estimator (firmware/rf_estimator.c) feeding rf_decide (docs/adaptation.md,
"On estimated signals"; docs/firmware.md, "Speeds from the IMU").

The firmware (robofish_fw.c, the agent's generated rf_agent.c, frozen or learning, and
rf_estimator.c), compiled for the host by experiments/export/host_library.py, is driven
through ctypes in the rhythm of
`robofish adapt` (first decision after 10 periods, then every 3), commanding the
co-simulation's N-CPG, so that a scenario's disturbances (an actuator fault scales the
N-CPG's amplitudes) act as in `robofish compare`.  Imu.fmu is stepped with the pike's u, v,
r at every communication step of the period just swum: it is downstream of the pike and
feeds nothing back but through the controller, so this is the same as an instance stepped
after the pike in the system.  Before the swim the IMU lies still for `calibration` seconds
(the operator holding the robot): the estimator's bias calibration.  Every period is scored
on the true signals (PeriodLog); with `signals = "imu"` the decisions see the estimates.
"""
from __future__ import annotations

import ctypes
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...errors import InputError

F, I32 = ctypes.c_float, ctypes.c_int32
FIRST_DECISION, EVERY = 10, 3   # AgentController's rhythm (RF_FIRST_DECISION, RF_EVERY)
CALIBRATION_S = 5.0              # the IMU at rest before the swim
SIGNALS = ("true", "imu")


class Decision(ctypes.Structure):
    """RfDecision of robofish_fw.h (every field 4 bytes: no padding), as rf_decide fills it."""
    _fields_ = [("reward", F), ("terminated", I32), ("observation", F * 8), ("q", F * 15),
                ("greedy_action", I32), ("reverted", I32), ("constraint_violated", I32),
                ("amplitudes_deg", F * 4), ("lags_deg", F * 3), ("loss", F), ("learned", I32), ("updates", I32)]


class Firmware:
    """An RfController and an RfEstimator in ctypes buffers of one host library."""

    def __init__(self, lib_path: Path, dt: float, mount: tuple[float, float], gyro_lag: float = 0.0):
        self.lib = lib = ctypes.CDLL(str(lib_path))
        lib.rf_controller_size.restype = lib.rf_est_size.restype = ctypes.c_size_t
        lib.rf_decide.argtypes = [ctypes.c_void_p, F, F, ctypes.c_void_p]
        lib.rf_est_init.argtypes = [ctypes.c_void_p, F, F, F, F]
        for name in ("rf_est_calibrate", "rf_est_update"):
            getattr(lib, name).argtypes = [ctypes.c_void_p, F, F, F, I32]
        self.c = ctypes.create_string_buffer(lib.rf_controller_size())
        self.e = ctypes.create_string_buffer(lib.rf_est_size())
        if lib.rf_init(self.c, None, None) != 0 or lib.rf_est_init(self.e, dt, *mount, gyro_lag) != 0:
            raise InputError("rf_init or rf_est_init refused the exported settings")

    def parameters(self) -> tuple[list[float], list[float]]:
        a, p = (F * 4)(), (F * 3)()
        self.lib.rf_agent_parameters(self.c, a, p)
        return [float(x) for x in a], [float(x) for x in p]

    def decide(self, mean_u: float, v_range: float) -> Decision:
        d = Decision()
        status = self.lib.rf_decide(self.c, float(mean_u), float(v_range), ctypes.byref(d))
        if status not in (0, 3):  # RF_OK, RF_NOT_FINITE (parameters kept)
            raise InputError(f"rf_decide refused mean u {mean_u}, v range {v_range} (status {status})")
        return d

    def calibrate(self, fx: float, fy: float, r: float, n: int) -> None:
        assert self.lib.rf_est_calibrate(self.e, fx, fy, r, n) == 0

    def start_estimator(self) -> None:
        assert self.lib.rf_est_start(self.e) == 0

    def update(self, fx: float, fy: float, r: float, n: int) -> None:
        status = self.lib.rf_est_update(self.e, fx, fy, r, n)
        if status != 0:
            raise InputError(f"rf_est_update refused f = ({fx}, {fy}) m/s2, r = {r} rad/s (status {status})")

    def period(self) -> tuple[float, float]:
        u, vr = F(), F()
        status = self.lib.rf_est_period(self.e, ctypes.byref(u), ctypes.byref(vr))
        if status not in (0, 3):
            raise InputError(f"rf_est_period failed (status {status})")
        return float(u.value), float(vr.value)


class ImuSensor:
    """Imu.fmu (the project's `cosim.fmu.FMU`), stepped at the co-simulation's communication step."""

    def __init__(self, fmu: Path, seed: int, parameters: dict[str, float] | None = None):
        from ...cosim.fmu import FMU
        self.f = FMU(fmu, "imu")
        self.f.initialize(parameters={"seed": int(seed), **{k: float(v) for k, v in (parameters or {}).items()}})
        got = self.f.get(["dt", "mount_x", "mount_y", "acc_bandwidth", "gyro_bandwidth"])
        self.dt, self.mount = float(got["dt"]), (float(got["mount_x"]), float(got["mount_y"]))
        # the group delay at low frequency of a second-order Butterworth at fc: sqrt(2) / (2 pi fc)
        self.gyro_lag = float(np.sqrt(2.0) / (2 * np.pi) * (1.0 / got["gyro_bandwidth"] - 1.0 / got["acc_bandwidth"]))
        self._in = self.f.buffer(["u", "v", "r"])
        self._out = self.f.buffer(["acc_mean[1]", "acc_mean[2]", "gyro_mean[3]"])

    def step(self, u: float, v: float, r: float, h: float) -> tuple[float, float, float]:
        self._in.values[:] = (u, v, r)
        self.f.set_real(self._in)
        self.f.do_step(h)
        fx, fy, gz = self.f.get_real(self._out)
        return float(fx), float(fy), float(gz)

    def close(self) -> None:
        self.f.close()


@dataclass
class ImuLoopController:
    """The firmware as the run's controller: `signals` "true" (rf_decide gets the pike's
    mean u and v range) or "imu" (the estimator's); the estimates are logged either way."""

    fw: Firmware
    imu: ImuSensor
    signals: str = "imu"
    calibration: float = CALIBRATION_S
    type: str = "firmware"
    periods: int = 0
    decisions: list = field(default_factory=list)
    true: list = field(default_factory=list)        # (mean u, v range) per period, the pike's
    estimated: list = field(default_factory=list)   # the estimator's

    def start(self, system) -> None:
        h = system.comm_step
        n = max(1, int(round(h / self.imu.dt)))
        for _ in range(int(round(self.calibration / h))):  # held still: the pike's start, at rest
            self.fw.calibrate(*self.imu.step(0.0, 0.0, 0.0, h), n)
        self.fw.start_estimator()
        amps, lags = self.fw.parameters()
        system.set_cpg(amplitudes_deg=amps, phase_lags_deg=lags)

    def act(self, system, period):
        h = system.comm_step
        n = max(1, int(round(h / self.imu.dt)))
        for u, v, r in zip(period.u, period.v, period.r):
            self.fw.update(*self.imu.step(float(u), float(v), float(r), h), n)
        est = self.fw.period()
        true = (float(np.mean(period.u)), float(np.ptp(period.v)))
        self.true.append(true)
        self.estimated.append(est)
        self.periods += 1
        if self.periods < FIRST_DECISION or (self.periods - FIRST_DECISION) % EVERY:
            return None
        mean_u, v_range = est if self.signals == "imu" else true
        d = self.fw.decide(float(np.clip(mean_u, -10.0, 10.0)), float(np.clip(v_range, 0.0, 10.0)))
        amps, lags = [float(x) for x in d.amplitudes_deg], [float(x) for x in d.lags_deg]
        if (amps, lags) != (list(system.command.amplitudes_deg), list(system.command.phase_lags_deg)):
            system.set_cpg(amplitudes_deg=amps, phase_lags_deg=lags)
        self.decisions.append(d)
        return None


@dataclass
class LoopResult:
    reward: np.ndarray      # true eq. 14 reward per period (PeriodLog)
    true: np.ndarray        # per period: mean u, v range (the pike's)
    estimated: np.ndarray   # per period: the estimator's
    t: np.ndarray           # end of each period (s)
    decisions: int


def run_loop(scenario: Path, lib: Path, signals: str, imu_seed: int = 0, work: Path | None = None,
             duration: float | None = None, imu_parameters: dict[str, float] | None = None) -> LoopResult:
    """One swim of `scenario` with the firmware `lib` (export/host_library.build_library: an
    agent, online or frozen, a minibatch seed) deciding on `signals`; Imu.fmu's noise seeded
    by imu_seed, its parameters `imu_parameters` (default: the BMI088's)."""
    if signals not in SIGNALS:
        raise InputError(f"signals = {signals!r}: expected one of {SIGNALS}")
    from ...paths import fmu_path
    from ...scenario import load_scenario
    from ..single_run.run import run_scenario
    from .compare import PeriodLog
    with tempfile.TemporaryDirectory(prefix="rf_imu_") as tmp_name:
        tmp = Path(work or tmp_name)
        imu = ImuSensor(fmu_path("Imu"), imu_seed, imu_parameters)
        try:
            ctl = ImuLoopController(Firmware(lib, imu.dt, imu.mount, imu.gyro_lag), imu, signals)
            log = PeriodLog(ctl)
            run_scenario(load_scenario(scenario), tmp / "run", duration=duration, controller=log, trace=False,
                         plots=False)
        finally:
            imu.close()
    return LoopResult(np.asarray(log.reward), np.asarray(ctl.true), np.asarray(ctl.estimated), np.asarray(log.t),
                      len(ctl.decisions))
