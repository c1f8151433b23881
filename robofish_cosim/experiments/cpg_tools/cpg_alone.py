"""Run the N-CPG FMU on its own: a schedule of input changes in, joint signals out.

Used by the CPG figures, the CF(omega) fit and the tests.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from ...cosim.fmu import FMU
from ...paths import fmu_path
from ...task.paper import JOINTS

OUTPUTS = ([f"theta[{i}]" for i in range(1, 5)] + [f"dtheta[{i}]" for i in range(1, 5)]
           + [f"ddtheta[{i}]" for i in range(1, 5)] + [f"x[{i}]" for i in range(1, 5)]
           + [f"y[{i}]" for i in range(1, 5)])


@dataclass
class CPGRun:
    t: np.ndarray
    theta: np.ndarray    # (n, 4)
    dtheta: np.ndarray
    ddtheta: np.ndarray
    x: np.ndarray
    y: np.ndarray
    error: str | None = None  # what the FMU reported if the run stopped early


def run_ncpg(duration: float, start: Mapping[str, float] | None = None,
             schedule: Sequence[tuple[float, Mapping[str, float]]] = (),
             parameters: Mapping[str, float | bool] | None = None, step: float = 1e-3,
             fmu: FMU | None = None, sanitize: bool = False, stop_on_error: bool = False) -> CPGRun:
    """Simulate the N-CPG for `duration` s with communication step `step`.

    `start` holds input values at t = 0, `schedule` (time, inputs) changes later on,
    `parameters` the FMU parameters.  With `stop_on_error` a failing step (divergence)
    ends the run and the result holds what was computed up to it.
    """
    own = fmu is None
    if own:
        fmu = FMU(fmu_path("NCPG", sanitize=sanitize))
    try:
        init = dict(parameters or {})
        init.update(start or {})
        fmu.initialize(0.0, init)
        buf = fmu.buffer(OUTPUTS)
        n = int(round(duration / step))
        rows = np.full((n + 1, len(OUTPUTS)), np.nan)
        rows[0] = fmu.get_real(buf)
        events = sorted(schedule, key=lambda e: e[0])
        k_event = 0
        error = None
        for k in range(n):
            t = k * step
            while k_event < len(events) and events[k_event][0] <= t + 1e-12:
                fmu.set(events[k_event][1])
                k_event += 1
            try:
                fmu.do_step(step)
            except Exception as e:  # divergence in original mode
                if not stop_on_error:
                    raise
                error = str(e)
                rows = rows[:k + 1]
                break
            rows[k + 1] = fmu.get_real(buf)
        t = np.arange(len(rows)) * step
        c = rows.reshape(len(rows), 5, JOINTS)
        return CPGRun(t, c[:, 0], c[:, 1], c[:, 2], c[:, 3], c[:, 4], error)
    finally:
        if own:
            fmu.close()


def phase_of(signal: np.ndarray, t: np.ndarray, frequency: float) -> float:
    """Phase (rad) of the fundamental of `signal` at `frequency` over whole periods."""
    c = np.sum(signal * np.exp(-2j * np.pi * frequency * t))
    return float(np.angle(c))


def steady_lags_deg(run: CPGRun, frequency: float, periods: int = 4) -> np.ndarray:
    """Phase lag of joint i+1 behind joint i over the last `periods` periods, in degrees."""
    n = int(round(periods / frequency / (run.t[1] - run.t[0])))
    t, th = run.t[-n:], run.theta[-n:]
    ph = [phase_of(th[:, i], t, frequency) for i in range(JOINTS)]
    lags = [(ph[i] - ph[i + 1] + np.pi) % (2 * np.pi) - np.pi for i in range(JOINTS - 1)]
    return np.rad2deg(lags)


def steady_frequency(run: CPGRun, joint: int = 0, periods: int = 4, nominal: float = 1.0) -> float:
    """Frequency from the zero up-crossings of theta over the last periods (interpolated)."""
    n = int(round(periods / nominal / (run.t[1] - run.t[0])))
    t, s = run.t[-n - 1:], run.theta[-n - 1:, joint] - np.mean(run.theta[-n - 1:, joint])
    up = np.where((s[:-1] < 0) & (s[1:] >= 0))[0]
    tc = t[up] - s[up] * (t[up + 1] - t[up]) / (s[up + 1] - s[up])
    return float((len(tc) - 1) / (tc[-1] - tc[0]))
