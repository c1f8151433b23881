"""The servo's equations of fmu_src/servo/doc.md replayed in numpy for the identification:
the winding's thermal load from the motor torque, the derated torque limit, and the closed
loop simulated from the command on the bench rig (the identification's final check)."""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from .bench import BenchRig, command_rate


def thermal_load_of(motor: np.ndarray, h: float, continuous_torque: float, time_constant: float,
                    initial: float) -> np.ndarray:
    """The winding's thermal load at each sample's start, heated by the motor torque held
    over each sample (Servo.fmu's exact update for the step's mean copper loss)."""
    from scipy.signal import lfilter
    decay = math.exp(-h / time_constant)
    heat = (motor / continuous_torque) ** 2
    # L[i+1] = decay L[i] + (1 - decay) heat[i], L[0] = initial (the filter's state is L[0])
    out, _ = lfilter([0.0, 1.0 - decay], [1.0, -decay], heat, zi=[initial])
    return np.asarray(out)


def torque_limit_of(load: np.ndarray, stall: float, continuous: float, derate_start: float) -> np.ndarray:
    x = np.clip((load - derate_start) / (1.0 - derate_start), 0.0, 1.0)
    return stall - (stall - continuous) * x


def simulate_loop(t: np.ndarray, command: np.ndarray, rig: BenchRig, p: Mapping[str, float], b_e: float,
                  load: np.ndarray | None, friction_velocity: float = 0.01, loop_period: float = 0.001) -> np.ndarray:
    """The angle at the log's samples of the servo with parameters `p` on the rig, from the
    command (Servo.fmu's law sampled every `loop_period`, at most the log's interval, and
    held; the command and its rate interpolated between samples; the load integrated as
    bench.py does); the torque limit follows `load` (the thermal load per sample)."""
    h_log = float(t[1] - t[0])
    sub = max(1, int(round(h_log / loop_period)))
    h = h_log / sub
    kp = p["stall_torque"] / p["saturation_error"]
    kv = kp * max(0.0, p["derivative_time"])
    half = 0.5 * p["backlash"]
    damping, coulomb = b_e + p["viscous_friction"], p["coulomb_friction"]
    inertia = rig.load_inertia + p["armature"]
    if load is None:
        limit = np.full(len(t), p["stall_torque"])
    else:
        limit = torque_limit_of(load, p["stall_torque"], p["continuous_torque"], p.get("derate_start", 0.9))
    rate = command_rate(t, command)
    fine = np.arange(len(t) * sub) / sub   # in samples
    cmd_fine = np.interp(fine, np.arange(len(t)), command)
    rate_fine = np.interp(fine, np.arange(len(t)), rate)
    out = np.empty(len(t))
    th = om = 0.0
    for j in range(len(fine)):
        i = j // sub
        if j % sub == 0:
            out[i] = th
        e = cmd_fine[j] - th
        e = e - half if e > half else (e + half if e < -half else 0.0)
        a = kp * e + kv * (rate_fine[j] - om)
        lim = limit[i]
        a = lim if a > lim else (-lim if a < -lim else a)
        acc = (a - damping * om - coulomb * math.tanh(om / friction_velocity) - rig.spring * th) / inertia
        th, om = th + om * h + 0.5 * acc * h * h, om + acc * h
    return out
