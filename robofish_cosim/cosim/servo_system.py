"""The pike swimming under its N-CPG through four servos: NCPG.fmu, Servo.fmu and the
torque-driven Pike.fmu, as data (connections, stepping order, presets).

    from robofish_cosim.cosim.servo_system import SERVO_SYSTEM, servo_parameters, pike_torque_driven
    master = SERVO_SYSTEM.build(0.01, parameters={"servo": servo_parameters("standard"),
                                                   "pike": pike_torque_driven("standard")})

Coupling scheme (docs/accuracy.md, "Servo coupling", has the study).  A position servo is
a stiff loop: a torque computed by one FMU from the joint state at the start of a 10 ms
step and held over it (the plain explicit coupling, `EXPLICIT_CONNECTIONS`) is unstable
for a stiff servo and first-order inaccurate for a soft one.  Here the servo hands the
pike its torque *law* instead of a torque value: the position loop's stiffness kp and rate
gain kv, its torque limit, the joint damping (back EMF, gear), Coulomb friction, the
rotor inertia reflected through the gear and the gear play.  Those are the servo's
interface Jacobian (-d torque/d theta, -d torque/d dtheta, d torque/d ddtheta) and its
saturation; the servo's law is piecewise linear in the joint state, so the pike, which
evaluates it at every RK4 stage of its internal step (RK4 steps of at most 2.5 ms for
the standard and hobby presets, 5 ms for the high_torque one, 1 ms for the ideal one:
`TORQUE_STEP_MAX`), integrates the closed loop as a monolithic model would.  What stays
in Servo.fmu changes slowly (the torque limit falls as the winding heats) or is
bookkeeping: the electrical power and winding heat follow from the means over each step
of u omega, u^2 and omega^2 that the pike integrates at its internal step (u: the loop
torque).  The loop's target is the N-CPG's joint command,
which the pike takes with its two derivatives and expands over the step exactly as in
the kinematic system: that is where the command is smooth.

`SERVO_CONNECTIONS` (stepping order `SERVO_ORDER` = pike, servo, ncpg):

* ncpg.theta, dtheta, ddtheta [k] -> pike.theta, dtheta, ddtheta [k]: the position
  target, as in the kinematic system (the pike steps first, so it sees the command at the
  step's start);
* servo.kp, kv, torque_limit, joint_damping, joint_friction, joint_armature, deadband [k]
  -> the pike's inputs of the same names: the servo's law over the next step;
* pike.drive_power, drive_torque_rms, speed_rms, saturation [k] -> the servo's inputs of
  the same names: what the pike integrated over the step just taken (the servo steps after
  the pike, so these are the means over the very step it accounts for; its electrical
  energy and winding temperature have no lag).

`EXPLICIT_CONNECTIONS` (order `EXPLICIT_ORDER` = servo, pike, ncpg) is the plain explicit
coupling, for the comparison only: ncpg.theta, dtheta -> servo.command, dcommand;
pike.joint_angle, joint_speed -> servo.joint_angle, joint_speed; servo.torque_ff ->
pike.torque_ff (held over the step); servo.joint_armature -> pike.joint_armature (an
inertia cannot be coupled explicitly at all: the armature is several times the tail's
effective inertia, the textbook added-mass instability).  Set the servo's
`explicit_torque = true`.

Presets (`SERVO_PRESETS`, parameters of Servo.fmu, the same for the four joints; every
number's source is in fmu_src/servo/doc.md, "Presets"): "standard" (the Robotis Dynamixel
MX-64 at 12 V: 6.0 N m stall, 63 rev/min, 1.2 N m continuous), "high_torque" (the MX-106
at 12 V: 8.4 N m, 45 rev/min, 1.68 N m continuous), "hobby" (a 1.5 N m standard-size hobby
servo, 0.15 s per 60 deg, 0.3 N m continuous: too small to hold the paper's gait) and
"ideal" (a stiff loop without limits that reproduces the kinematic joints within 0.2 %).
"""
from __future__ import annotations

import math
from types import MappingProxyType
from typing import Mapping

from ..task.paper import JOINTS
from .system import (CPG_INPUTS, CURRENT_INPUTS, JOINT_SIGNALS, NCPG_OUTPUTS, PIKE_ENERGY_OUTPUTS, PIKE_OUTPUTS, FMUSpec,
                     SystemDescription)

#: The servo's torque law, handed to the pike every step (same names on both sides).
LAW_SIGNALS = tuple(f"{v}[{i}]" for v in ("kp", "kv", "torque_limit", "joint_damping", "joint_friction",
                                          "joint_armature", "deadband") for i in range(1, JOINTS + 1))
#: What the pike integrated over a step, for the servo's electrical power and winding heat.
DRIVE_SIGNALS = tuple(f"{v}[{i}]" for v in ("drive_power", "drive_torque_rms", "speed_rms", "saturation")
                      for i in range(1, JOINTS + 1))

SERVO_ORDER = ("pike", "servo", "ncpg")
SERVO_CONNECTIONS = (tuple((f"ncpg.{s}", f"pike.{s}") for s in JOINT_SIGNALS)
                     + tuple((f"servo.{s}", f"pike.{s}") for s in LAW_SIGNALS)
                     + tuple((f"pike.{s}", f"servo.{s}") for s in DRIVE_SIGNALS))

EXPLICIT_ORDER = ("servo", "pike", "ncpg")
EXPLICIT_CONNECTIONS = (tuple((f"ncpg.theta[{i}]", f"servo.command[{i}]") for i in range(1, JOINTS + 1))
                        + tuple((f"ncpg.dtheta[{i}]", f"servo.dcommand[{i}]") for i in range(1, JOINTS + 1))
                        + tuple((f"pike.joint_angle[{i}]", f"servo.joint_angle[{i}]") for i in range(1, JOINTS + 1))
                        + tuple((f"pike.joint_speed[{i}]", f"servo.joint_speed[{i}]") for i in range(1, JOINTS + 1))
                        + tuple((f"servo.torque_ff[{i}]", f"pike.torque_ff[{i}]") for i in range(1, JOINTS + 1))
                        + tuple((f"servo.joint_armature[{i}]", f"pike.joint_armature[{i}]")
                                for i in range(1, JOINTS + 1)))

#: Pike parameters of the servo system for a servo that is no preset (a table, or a preset
#: with changed parameters or faults): the pike's default RK4 step of at most 1 ms, which
#: the stiffest preset needs.  A preset's own: `pike_torque_driven(preset)`.
PIKE_TORQUE_DRIVEN: Mapping[str, bool] = MappingProxyType({"torque_driven": True})

_DEG = math.pi / 180.0


def _seconds_per_60deg(t: float) -> float:
    """No-load speed (rad/s) of a servo that turns 60 deg in t seconds."""
    return 60.0 * _DEG / t


def _rpm(n: float) -> float:
    """No-load speed (rad/s) of a servo datasheet's n rev/min."""
    return n * 2.0 * math.pi / 60.0


#: The presets, in the columns of `_PRESET_TABLE`.
PRESET_NAMES = ("standard", "high_torque", "ideal", "hobby")

#: Dynamixel MX position loop as BAM measured it (github.com/Rhoban/bam, bam/dynamixel/actuator.py,
#: MXActuator): duty = error_gain x firmware P gain x error, clipped to max_pwm; the factory P gain
#: (Protocol 1.0 firmware) is 32, D = I = 0.  Full duty at max_pwm / (error_gain x 32) rad.
_MX_ERROR_GAIN, _MX_MAX_PWM, _MX_FACTORY_P = 0.158, 0.9625, 32.0
_MX_SATURATION_ERROR = _MX_MAX_PWM / (_MX_ERROR_GAIN * _MX_FACTORY_P)
#: Robotis e-manual (every Dynamixel page): "Stable motions are possible with robots designed
#: for loads with 1/5 or less of the stall torque" -- the continuous torque.
_CONTINUOUS_FRACTION = 1.0 / 5.0
_BACKLASH_MX = 20.0 / 60.0 * _DEG      # e-manual MX-28 and MX-106: "Backlash 20 [arcmin] (0.33 [deg])"
_STANDBY_MX = 1.2                      # e-manual MX-64 and MX-106: standby current 100 mA, at 12 V
#: Stall torque (N m) per preset: e-manual MX-64 "6.0 N.m (at 12V, 4.1A)", MX-106 "8.4 [N.m] (at 12[V], 5.2 [A])",
#: AX-12A "1.5 N.m (at 12 V, 1.5 A)" for the hobby class.
_STALL = (6.0, 8.4, 1000.0, 1.5)

# Parameters of Servo.fmu (one value for the four joints) per preset: a row per parameter,
# a column per preset, as in fmu_src/servo/doc.md's table, which gives every source.
# "standard": the Robotis Dynamixel MX-64 at 12 V (datasheet envelope, BAM's identified
# armature and friction, the factory position loop); "high_torque": the MX-106 at 12 V, the
# same way; "hobby": a 1.5 N m standard-size hobby servo (the AX-12A's envelope with the
# Feetech STS3215's identified dynamics): too small for the paper's gait (doc.md).
# "ideal" is a stiff loop without limits: kp = 1e4 N m/rad, kv = 4 N m s/rad, back-EMF
# damping 0.1 N m s/rad, a torque limit of 1000 N m (never reached), no friction, play,
# thermal limit or standby power; its 0.005 kg m2 of armature keeps the stiff loop inside
# RK4's stability region at dt = 1 ms (the free-headed tail has joint modes of only ~3e-4
# kg m2) and does not change the fish's motion or power (the pike's torques and work are
# those on the links), only the loop torque u.
_PRESET_TABLE: Mapping[str, tuple[float, float, float, float]] = MappingProxyType({
    "stall_torque": _STALL,
    "no_load_speed": (_rpm(63.0), _rpm(45.0), 10000.0, _seconds_per_60deg(0.15)),
    "saturation_error": (_MX_SATURATION_ERROR, _MX_SATURATION_ERROR, 0.1, 0.97 / (0.166 * 32)),
    "derivative_time": (0.0, 0.0, 4e-4, 0.0),
    "viscous_friction": (0.011691602145974832, 0.03520238029013507, 0.0, 0.05908515565091076),
    "coulomb_friction": (0.09038677246291783, 0.10352026623606064, 0.0, 0.05239296084748866),
    "armature": (0.011951238325312509, 0.026609234235148084, 0.005, 0.02840336348682085),
    "backlash": (_BACKLASH_MX, _BACKLASH_MX, 0.0, _BACKLASH_MX),
    "continuous_torque": tuple(round(_CONTINUOUS_FRACTION * s, 12) if s < 1000.0 else s for s in _STALL),
    "thermal_time_constant": (390.0, 390.0, 390.0, 390.0),
    "standby_power": (_STANDBY_MX, _STANDBY_MX, 0.0, _STANDBY_MX),
})

SERVO_PRESETS: Mapping[str, Mapping[str, float]] = MappingProxyType({
    name: MappingProxyType({key: row[i] for key, row in _PRESET_TABLE.items()})
    for i, name in enumerate(PRESET_NAMES)})

#: The preset that reproduces the paper's (kinematic) joints.
IDEAL = "ideal"

#: The torque-driven pike's largest RK4 step (its parameter torque_step_max, s) per preset,
#: from the accuracy study (docs/accuracy.md, "The pike's internal step"; tolerance 0.05 %
#: on mean u, v range and mean power against a 0.1 ms step; `python -m studies.pike_step
#: --torque-step-max`): the standard servo (Dynamixel MX-64) at 2.5 ms (0.004 %; at 5 ms the
#: gaits are within 0.008 %, but a joint at rest chatters: the Coulomb friction smoothed over
#: friction_velocity is a damping of 0.09 / 0.01 N m s/rad on 0.012 kg m2 of armature, and
#: 5 ms x 750 /s is beyond RK4's stability limit of 2.79 on the real axis), the high_torque
#: servo (MX-106: 0.10 / 0.01 on 0.027 kg m2, 1.9 at 5 ms) at 5 ms, the pike's own dt, so no
#: split step (0.009 %); the hobby servo at 2.5 ms (0.044 %; 5 ms leaves it, 0.107 %); the
#: ideal servo's stiff loop (kp = 1e4 N m/rad) diverges from 2.5 ms and is within 0.005 %
#: at 1 ms, the pike's default.
TORQUE_STEP_MAX: Mapping[str, float] = MappingProxyType({"standard": 0.0025, "high_torque": 0.005, "ideal": 0.001,
                                                          "hobby": 0.0025})


def pike_torque_driven(preset: str | None = None) -> dict[str, bool | float]:
    """Pike parameters of the servo system driven by the named preset's servos unchanged
    (the torque-driven mode and the preset's torque_step_max); None: a servo that is no
    preset, or a preset with other parameters or faults, at the pike's default 1 ms step."""
    if preset is None:
        return dict(PIKE_TORQUE_DRIVEN)
    if preset not in TORQUE_STEP_MAX:
        raise KeyError(f"servo preset '{preset}': expected one of {sorted(TORQUE_STEP_MAX)}")
    return {**PIKE_TORQUE_DRIVEN, "torque_step_max": TORQUE_STEP_MAX[preset]}


#: Servo.fmu's parameters that are one value for the four servos (fmu_src/servo/model.toml,
#: no `size`); every other parameter is per joint, name[1]..name[4] (tests/test_servo.py
#: checks this against the FMU).
SERVO_SCALAR_PARAMETERS = ("derate_start", "friction_velocity", "dt", "explicit_torque")


def servo_parameters(preset: str | Mapping[str, float] = "standard", **overrides: float | bool) -> dict[str, float | bool]:
    """Servo.fmu parameters for all four joints from a preset name (or a table of the same
    keys), with `overrides` (a per-joint key for all four joints, "key[i]" for one joint,
    or one of SERVO_SCALAR_PARAMETERS, passed unchanged)."""
    if isinstance(preset, str):
        if preset not in SERVO_PRESETS:
            raise KeyError(f"servo preset '{preset}': expected one of {sorted(SERVO_PRESETS)}")
        table = SERVO_PRESETS[preset]
    else:
        table = preset
    out: dict[str, float | bool] = {}
    for key, value in (*table.items(), *overrides.items()):
        if key in SERVO_SCALAR_PARAMETERS:
            out[key] = value
        elif "[" in key:
            out[key] = float(value)
        else:
            for i in range(1, JOINTS + 1):
                out[f"{key}[{i}]"] = float(value)
    return out


def _per_joint(*names: str) -> tuple[str, ...]:
    return tuple(f"{v}[{i}]" for v in names for i in range(1, JOINTS + 1))


#: What the servo system records besides the connected outputs (always read): the paper
#: system's pike outputs, the energy integrals, the joints' state and saturation; the
#: servos' temperature, electrical power and energy and time at the limit.
SERVO_RECORD: Mapping[str, tuple[str, ...]] = MappingProxyType({
    "pike": PIKE_OUTPUTS + PIKE_ENERGY_OUTPUTS
    + _per_joint("joint_angle", "joint_speed", "load_torque", "drive_torque"),
    "servo": _per_joint("thermal_load", "electrical_power", "electrical_energy", "saturated_time")
    + ("total_electrical_power", "total_electrical_energy"),
    "ncpg": NCPG_OUTPUTS})

SERVO_SYSTEM = SystemDescription(
    fmus=(FMUSpec("pike", "Pike"), FMUSpec("servo", "Servo"), FMUSpec("ncpg", "NCPG")),
    connections=SERVO_CONNECTIONS,
    inputs=tuple(f"ncpg.{v}" for v in CPG_INPUTS) + tuple(f"pike.{v}" for v in CURRENT_INPUTS),
    record=SERVO_RECORD)
