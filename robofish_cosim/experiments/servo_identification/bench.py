"""A servo on the bench, simulated: Servo.fmu driving a known load, logged as a lab would
log it (docs/servo_identification.md has the protocol and the log format).

    from robofish_cosim.experiments.servo_identification.bench import BenchRig, bench_protocol, simulate_bench
    rig = BenchRig(load_inertia=0.03, spring=2.0, torque_constant=1.72)
    t, command = bench_protocol(servo_parameters("standard"), rig)
    log = simulate_bench(t, command, rig, preset="standard", seed=0)

The servo runs in its `explicit_torque` mode: it evaluates its law at the measured angle
and speed of the load at the start of each step (a digital servo's loop, sampled at the
log's rate) and outputs the torque on the shaft (friction and back EMF included, the
armature not), held over the step.  The load is a rigid arm of inertia J_load on the
output shaft with an optional torsion spring to the frame; this module integrates it
exactly for the held torque:

    (J_load + armature) ddtheta = torque_ff - spring theta

The winding's thermal load comes from the FMU (thermal_load); the motor torque at the
output, tau_m = u - b_e omega (current times the torque constant), is the shaft torque
plus the gear's friction.  What the sensors add: an encoder of `encoder_counts` per
revolution, a current sense of `current_lsb` with white noise, a temperature reading in
whole `temperature_lsb` steps.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from ...cosim.servo_system import SERVO_PRESETS, servo_parameters
from ...errors import InputError

#: Columns of a bench log, `name [unit]` (the units the simulation writes).
TIME, COMMAND, ANGLE, CURRENT, TORQUE, TEMPERATURE = "time", "command", "angle", "current", "torque", "temperature"
SIM_UNITS = {TIME: "s", COMMAND: "rad", ANGLE: "rad", CURRENT: "A", TORQUE: "N.m", TEMPERATURE: "degC"}

#: Servo.fmu's travel (its command input's range, rad).
TRAVEL = 0.5 * math.pi


@dataclass(frozen=True)
class BenchRig:
    """What the lab knows about its rig (docs/servo_identification.md, "The bench file")."""
    load_inertia: float                     # kg m2: the arm about the shaft
    spring: float = 0.0                     # N m/rad: a torsion spring from the arm to the frame
    torque_constant: float | None = None    # N m/A at the output: current [A] -> motor torque
    ambient: float = 25.0                   # degC
    allowed_rise: float = 60.0              # K: the winding's temperature rise at thermal load 1
    torque_hold: float = 0.0                # s: the drive holds each logged torque this long (0: continuous)


@dataclass(frozen=True)
class SensorNoise:
    """The sensors of the simulated bench (defaults: a Dynamixel-class servo's own)."""
    encoder_counts: int = 4096              # per revolution (12 bit magnetic encoder)
    current_lsb: float = 0.001              # A
    current_noise: float = 0.005            # A rms, white
    temperature_lsb: float = 1.0            # K: whole degrees


def _ramp_to(t: np.ndarray, cmd: np.ndarray, start: float, target: float, ramp: float) -> None:
    """From time `start` on, the command moves linearly over `ramp` seconds to `target`."""
    after = t >= start
    begin = cmd[np.argmax(after) - 1] if after.any() and np.argmax(after) > 0 else 0.0
    x = np.clip((t[after] - start) / ramp, 0.0, 1.0)
    cmd[after] = begin + (target - begin) * x


def bench_protocol(servo: Mapping[str, float], rig: BenchRig, rate: float = 1000.0,
                   thermal: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The command of the documented protocol (time s, command rad): rest; steps of 0.15,
    0.3 and 0.6 rad (the largest saturates the drive) with 20 ms ramps; a logarithmic
    sine sweep of 0.25 rad from 0.3 to 4 Hz (faded in and out over 0.5 s); then, with
    `thermal` and a spring, a hold that asks the spring for 0.8x the stall torque for one
    thermal time constant (the winding heats, the drive derates to its continuous torque)
    and a rest of three (it cools).
    `servo`: Servo.fmu parameters of one servo (the datasheet's figures are enough:
    stall_torque, saturation_error, continuous_torque, thermal_time_constant)."""
    h = 1.0 / rate
    segments: list[tuple[float, float]] = [(0.5, 0.0)]   # (duration, target)
    for a in (0.15, -0.15, 0.3, -0.3, 0.6, -0.6):
        segments += [(1.2, a), (1.2, 0.0)]
    sweep_start = sum(d for d, _ in segments)
    sweep = 10.0
    hold_time = cool_time = 0.0
    if thermal and rig.spring > 0:
        kp = servo["stall_torque"] / servo["saturation_error"]
        hold = 0.8 * servo["stall_torque"]
        hold_command = hold / rig.spring + hold / kp
        if hold_command > TRAVEL:
            raise InputError(f"the protocol's hold needs a command of {hold_command:.3g} rad, beyond the servo's "
                             f"travel ({TRAVEL:.3g} rad): use a stiffer spring than {rig.spring:g} N m/rad")
        hold_time = 1.0 * servo["thermal_time_constant"]
        cool_time = 3.0 * servo["thermal_time_constant"]
    total = sweep_start + sweep + 1.0 + hold_time + cool_time
    t = np.arange(0.0, total, h)
    cmd = np.zeros_like(t)
    clock = 0.0
    for duration, target in segments:
        _ramp_to(t, cmd, clock, target, 0.02)
        clock += duration
    in_sweep = (t >= sweep_start) & (t < sweep_start + sweep)
    f0, f1 = 0.3, 4.0
    tau = t[in_sweep] - sweep_start
    k = math.log(f1 / f0) / sweep
    taper = np.clip(np.minimum(tau, sweep - tau) / 0.5, 0.0, 1.0)   # 0.5 s fades: no jump at either end
    cmd[in_sweep] = 0.25 * taper * np.sin(2 * math.pi * f0 * (np.exp(k * tau) - 1.0) / k)
    cmd[t >= sweep_start + sweep] = 0.0
    if hold_time:
        hold_start = sweep_start + sweep + 1.0
        _ramp_to(t, cmd, hold_start, hold_command, 0.2)
        _ramp_to(t, cmd, hold_start + hold_time, 0.0, 0.2)
    return t, cmd


def command_rate(t: np.ndarray, command: np.ndarray) -> np.ndarray:
    """The command's rate as the servo's D term sees it (and the fit assumes)."""
    return np.gradient(command, t)


def simulate_bench(t: np.ndarray, command: np.ndarray, rig: BenchRig, preset: str = "standard",
                   noise: SensorNoise | None = SensorNoise(), seed: int = 0,
                   **overrides: float) -> dict[str, np.ndarray]:
    """Servo 1 of Servo.fmu (the preset with `overrides`, as servo_parameters takes them)
    driving the rig through the command sampled at `t` (uniform): the log's columns
    (SIM_UNITS), measured with `noise` (None: exact; the current with the rig's torque
    constant, else an exact torque column), and the true `motor_torque`, `thermal_load`,
    `angle_true` and `speed_true` for the tests."""
    from ...cosim.fmu import FMU
    from ...paths import fmu_path
    h = float(t[1] - t[0])
    params = servo_parameters(preset, **overrides, explicit_torque=True)
    true = {k: params[f"{k}[1]"] for k in SERVO_PRESETS[preset]}
    servo = FMU(fmu_path("Servo"))
    try:
        servo.initialize(parameters=params)
        v_f = float(servo.get(["friction_velocity"])["friction_velocity"])
        inputs = servo.buffer(["command[1]", "dcommand[1]", "joint_angle[1]", "joint_speed[1]"])
        outputs = servo.buffer(["torque_ff[1]", "thermal_load[1]", "joint_armature[1]"])
        rate = command_rate(t, command)
        n = len(t)
        angle, speed = np.zeros(n), np.zeros(n)
        shaft, load = np.zeros(n), np.zeros(n)
        th, om = 0.0, 0.0
        out = servo.get_real(outputs)
        inertia = rig.load_inertia + out[2]
        for i in range(n):
            angle[i], speed[i], load[i] = th, om, out[1]   # the state at step i's start
            inputs.values[:] = (command[i], rate[i], th, om)
            servo.set_real(inputs)
            # as the explicit coupling (servo_system.EXPLICIT_ORDER): the servo steps first, its
            # torque_ff (the law at this step's inputs) is held over the step
            servo.do_step(h)
            out = servo.get_real(outputs)
            shaft[i] = out[0]
            acc = (out[0] - rig.spring * th) / inertia
            # exact for the held torque, the spring's torque taken at the step's start
            th, om = th + om * h + 0.5 * acc * h * h, om + acc * h
    finally:
        servo.close()
    motor = shaft + true["viscous_friction"] * speed + true["coulomb_friction"] * np.tanh(speed / v_f)
    log = {TIME: t.copy(), COMMAND: command.copy(), "angle_true": angle, "speed_true": speed,
           "motor_torque": motor, "thermal_load": load}
    rng = np.random.default_rng(seed)
    if noise is None:
        log[ANGLE] = angle.copy()
        current = motor / rig.torque_constant if rig.torque_constant else None
        log[TEMPERATURE] = rig.ambient + rig.allowed_rise * load
    else:
        count = 2 * math.pi / noise.encoder_counts
        log[ANGLE] = np.round(angle / count) * count
        current = None
        if rig.torque_constant:
            current = motor / rig.torque_constant + rng.normal(0.0, noise.current_noise, len(t))
            current = np.round(current / noise.current_lsb) * noise.current_lsb
        temperature = rig.ambient + rig.allowed_rise * load
        log[TEMPERATURE] = np.round(temperature / noise.temperature_lsb) * noise.temperature_lsb
    if current is not None:
        log[CURRENT] = current
    else:
        log[TORQUE] = motor.copy()
    return log


def write_log(path, log: Mapping[str, np.ndarray]) -> Path:
    """The log's columns (those of SIM_UNITS it has) as a bench log CSV, written atomically."""
    from ...outputs import write_csv
    cols = [c for c in SIM_UNITS if c in log]
    return write_csv(path, [f"{c} [{SIM_UNITS[c]}]" for c in cols], zip(*[[f"{x:.9g}" for x in log[c]] for c in cols]))
