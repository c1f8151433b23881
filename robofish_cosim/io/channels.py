"""The trace's channels: every topic, its schema and its fields (what `TraceWriter` declares
and `read_trace` decodes by).

Channels (topics) and what they carry:

    /signals            every numeric signal of one communication step, one message per step
                        (robofish/msg/Signals), in groups that `read_trace` also serves as
                        topics of their own (the topics of earlier traces):
        /cpg/command        inputs the NCPG receives (amplitudes x actuator efficiency, lags, f, offsets), deg and Hz
        /joints             the N-CPG's joint command: theta, dtheta, ddtheta of the four joints, rad
        /pike/joints        the pike's own joints: joint_angle, joint_speed (with servos the
                            integrated joint state, which the command only drives), rad
        /head/state         u, v, r: head velocity in the head frame
        /world/pose         x, y, psi, world velocity vx, vy, centre of mass com_x, com_y
        /forces             joint torques, motor power, fin thrust
        /current            water current (world frame)
        /energy             the pike's energy integrals: work and positive work per joint,
                            work on the water, kinetic energy, J
        /servo              (with servos) saturation per joint (fraction of the step at the
                            torque limit, 1), winding temperature (thermal_load, fraction of
                            the allowed rise, 1), electrical power (W) and energy (J) per servo
        /record/<instance>  every other Real signal of pike, ncpg or servo that the system's
                            record table names (the base's, and `[system.record]`'s):
                            `<instance>_<variable>` fields, unit from the FMU (`record_groups`)
    /metrics/point      20 Hz: lateral velocity at the IMU's point, the tail tip's position
                        (io/metric_channels.py)
    /metrics/period     after each whole swimming period: that period's swimming metrics
                        (net speed, yaw, Strouhal number, powers, cost of transport, ...)
    /disturbance        (when the scenario has disturbances) what they do: joint efficiencies,
                        each one's strength 0..1 (io/disturbance_trace.py)
    /fmu/values         (when the run has any) the signals of FMUs other than the fish's own
                        and every Integer, Enumeration, Boolean or String signal, each field
                        a JSON value of its FMI type (`TypedField`; the channel's JSON schema
                        gives each field's JSON type and "FMI <type>")
    /controller         events: scheduled changes and controller decisions (JSON)
    (controller's own)  a controller may declare one more event channel (an `EventChannel`,
                        JSON, e.g. /agent/decision: observation, reward, Q values, loss)
    /log                foxglove.Log: the same events, the disturbances starting and ending,
                        the end of the run, as lines a person reads
    /tf, /joint_states, /joint_command, /scene/body, /scene/trail, /scene/current
                        the 3D scene for Foxglove (io/scene.py), 20 Hz: the body at the
                        pike's own joint angles, the N-CPG's command beside them

One message per step and not one per group: the writer's cost is per message (about
1 us each, BENCHMARKS.md "Trace"), so six groups at 100 Hz would cost a quarter of the
run by themselves.  The signal channels are `cdr` messages with a `ros2msg` schema of
float64 fields only (`t`, the simulation time in s, first; fixed-size arrays for the
per-joint fields), so each message is 4 header bytes and the numbers: encoded for a
chunk's rows at once with numpy, and readable by Foxglove (message paths such
as /signals.u, /signals.theta[0]), by mcap-ros2-support and by `read_trace` (which
decodes a whole topic in one numpy call).  Each field's unit is in the schema's comment
and in the channel's metadata (`units`, JSON; `groups` lists the groups' fields), so
`to_csv` names it.  Every channel numbers its messages (`sequence`: 1, 2, ...).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

DEG = 180.0 / math.pi
J4 = range(1, 5)


@dataclass(frozen=True)
class Field:
    name: str
    refs: tuple[str, ...]  # master signal names; one: a number, several: an array
    unit: str
    description: str
    scale: float = 1.0


@dataclass(frozen=True)
class Column:
    """One field of a signal channel: `size` float64 values (1: a number, more: a fixed array)."""

    name: str
    size: int
    unit: str
    description: str


def ros2msg(schema: str, description: str, columns: Sequence[Column],
            headings: Mapping[int, str] | None = None) -> str:
    """The ros2msg definition of a signal channel: `float64 t` and the columns (with a
    comment line `headings[i]` before column i)."""
    lines = [f"# {schema}: {description}", "float64 t  # simulation time (s)"]
    for i, c in enumerate(columns):
        if headings and i in headings:
            lines.append(f"# {headings[i]}")
        lines.append(f"float64{f'[{c.size}]' if c.size > 1 else ''} {c.name}  # {c.description} ({c.unit})")
    return "\n".join(lines) + "\n"


def is_signal_schema(text: str) -> bool:
    """Whether a ros2msg definition is a signal channel's (float64 fields only, as `ros2msg`
    writes them), which `read_trace` decodes into a table; the scene's are not."""
    try:
        parse_ros2msg(text)
        return True
    except ValueError:
        return False


def parse_ros2msg(text: str) -> list[tuple[str, int]]:
    """(name, size) of each field of a float64-only ros2msg definition (as `ros2msg` writes)."""
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        typ, name = line.split()[:2]
        if not typ.startswith("float64"):
            raise ValueError(f"field '{name}' of type {typ}: only float64 fields are decoded")
        out.append((name, int(typ[8:-1]) if "[" in typ else 1))
    return out


@dataclass(frozen=True)
class TypedField:
    """A master signal written on /fmu/values as a JSON value of its FMI type."""

    ref: str  # the master's "instance.variable"
    type: str  # Real, Integer, Enumeration, Boolean or String
    unit: str = ""


VALUES_TOPIC, VALUES_SCHEMA = "/fmu/values", "robofish.FMUValues"
JSON_TYPES = {"Real": "number", "Integer": "integer", "Enumeration": "integer", "Boolean": "boolean",
              "String": "string"}


@dataclass(frozen=True)
class SignalGroup:
    """A group of fields of /signals, served by `read_trace` as a topic of its own."""

    topic: str
    description: str
    fields: tuple[Field, ...] = ()


@dataclass(frozen=True)
class ChannelSpec:
    topic: str
    schema: str
    description: str


def _f(name, refs, unit, desc, scale=1.0) -> Field:
    return Field(name, tuple(refs), unit, desc, scale)


SIGNALS_TOPIC, SIGNALS_SCHEMA = "/signals", "robofish/msg/Signals"
SIGNAL_GROUPS: tuple[SignalGroup, ...] = (
    SignalGroup("/cpg/command",
                "N-CPG inputs as the NCPG receives them (commanded amplitude times actuator efficiency)", (
                    _f("amplitude_deg", [f"ncpg.amplitude[{i}]" for i in J4], "deg", "joint amplitudes A_i", DEG),
                    _f("phase_lag_deg", [f"ncpg.phase_lag[{i}]" for i in range(1, 4)], "deg",
                       "phase lag of joint i+1 behind joint i", DEG),
                    _f("frequency", ["ncpg.frequency"], "Hz", "oscillation frequency"),
                    _f("offset_deg", [f"ncpg.offset[{i}]" for i in J4], "deg", "joint offsets b_i", DEG))),
    SignalGroup("/joints", "The N-CPG's joint command, as the pike receives it (with servos: the servo loop's target)", (
        _f("theta", [f"ncpg.theta[{i}]" for i in J4], "rad", "commanded joint angles"),
        _f("dtheta", [f"ncpg.dtheta[{i}]" for i in J4], "rad/s", "commanded joint angular velocities"),
        _f("ddtheta", [f"ncpg.ddtheta[{i}]" for i in J4], "rad/s2", "commanded joint angular accelerations"))),
    SignalGroup("/pike/joints", "The pike's own joints at the end of each step (with servos: the integrated joint "
                "state; kinematic joints: the prescribed motion)", (
        _f("joint_angle", [f"pike.joint_angle[{i}]" for i in J4], "rad", "joint angles of the body"),
        _f("joint_speed", [f"pike.joint_speed[{i}]" for i in J4], "rad/s", "joint angular velocities of the body"))),
    SignalGroup("/head/state", "Head velocity in the head frame", (
        _f("u", ["pike.u"], "m/s", "forward velocity"),
        _f("v", ["pike.v"], "m/s", "lateral velocity (to port)"),
        _f("r", ["pike.r"], "rad/s", "yaw rate"))),
    SignalGroup("/world/pose", "Head pose and velocity in the world frame, centre of mass", (
        _f("x", ["pike.x"], "m", "head position x"),
        _f("y", ["pike.y"], "m", "head position y"),
        _f("psi", ["pike.psi"], "rad", "heading"),
        _f("vx", ["pike.vx"], "m/s", "head velocity x"),
        _f("vy", ["pike.vy"], "m/s", "head velocity y"),
        _f("com_x", ["pike.com_x"], "m", "centre of mass of the fish, x"),
        _f("com_y", ["pike.com_y"], "m", "centre of mass of the fish, y"))),
    SignalGroup("/forces", "Joint torques, motor power, fin thrust", (
        _f("torque", [f"pike.torque[{i}]" for i in J4], "N m", "joint torques"),
        _f("power", ["pike.power"], "W", "total motor power"),
        _f("thrust", ["pike.thrust"], "N", "caudal fin force along the head axis"))),
    SignalGroup("/current", "Water current, world frame", (
        _f("current_x", ["pike.current_x"], "m/s", "current x"),
        _f("current_y", ["pike.current_y"], "m/s", "current y"))),
    SignalGroup("/energy", "The pike's running energy integrals since the start (integrated at its internal step)", (
        _f("work", [f"pike.work[{i}]" for i in J4], "J", "mechanical work of each joint on its link"),
        _f("positive_work", [f"pike.positive_work[{i}]" for i in J4], "J", "positive part of each joint's work"),
        _f("hydro_work", ["pike.hydro_work"], "J", "work done on the water"),
        _f("kinetic_energy", ["pike.kinetic_energy"], "J", "kinetic energy with the added mass, water frame"))),
    SignalGroup("/servo", "The servos (a scenario's servo key): torque limit, winding temperature, electrical power", (
        _f("saturation", [f"pike.saturation[{i}]" for i in J4], "1",
           "fraction of the step each joint's actuator was at its torque limit"),
        _f("thermal_load", [f"servo.thermal_load[{i}]" for i in J4], "1",
           "winding temperature rise of each servo as a fraction of the allowed rise"),
        _f("electrical_power", [f"servo.electrical_power[{i}]" for i in J4], "W",
           "electrical power each servo drew, mean over the step"),
        _f("electrical_energy", [f"servo.electrical_energy[{i}]" for i in J4], "J",
           "electrical energy each servo drew since the start"))),
)
RECORD_TOPIC = "/record"  # /record/<instance>: what a system records beyond the groups above
_INDEXED = re.compile(r"(.+)\[([0-9]+)\]$")


def record_groups(recorded: Sequence[TypedField], carried: set[str] = frozenset()) -> list[SignalGroup]:
    """The groups of /signals for the Real signals a system records (its record table,
    `[system.record]`) that no group of SIGNAL_GROUPS carries (`carried`): one group
    `/record/<instance>` per instance, each variable a field `<instance>_<variable>`
    (`pike_fin_aoa`), an indexed variable recorded at every index 1..n one array field
    (`pike_load_torque`, float64[4]) and otherwise one field per index (`pike_load_torque_2`);
    as ROS 2 has field names: lower case, any run of other characters than letters and
    digits one _ (`lp.der(X)`: `lp_der_x`), a second field of the same name numbered
    (`lp_der_x_2`)."""
    by_instance: dict[str, list[TypedField]] = {}
    for f in recorded:
        if f.ref not in carried and f.type == "Real" and "." in f.ref:
            by_instance.setdefault(f.ref.split(".", 1)[0], []).append(f)
    groups, names = [], {f.name for g in SIGNAL_GROUPS for f in g.fields}  # field names are /signals-wide

    def name(text: str) -> str:  # a ROS 2 field name: [a-z][a-z0-9_]*, no "__", no trailing "_"
        base = re.sub(r"[^a-z0-9]+", "_", text.lower()).strip("_")
        out = base = base if base[:1].isalpha() else f"v_{base}"
        k = 1
        while out in names:  # e.g. 'a.b' and 'a_b'
            k += 1
            out = f"{base}_{k}"
        names.add(out)
        return out
    for inst, fields in by_instance.items():
        indices: dict[str, dict[int, TypedField]] = {}
        for f in fields:
            m = _INDEXED.match(f.ref.split(".", 1)[1])
            if m:
                indices.setdefault(m.group(1), {})[int(m.group(2))] = f
        out, done = [], set()
        for f in fields:
            var = f.ref.split(".", 1)[1]
            m = _INDEXED.match(var)
            if m and m.group(1) in done:
                continue
            at = indices.get(m.group(1), {}) if m else {}
            if m and len(at) > 1 and sorted(at) == list(range(1, len(at) + 1)):
                done.add(m.group(1))
                out.append(Field(name(f"{inst}_{m.group(1)}"), tuple(at[i].ref for i in sorted(at)), f.unit or "1",
                                 f"{inst}.{m.group(1)}[1..{len(at)}]"))
            else:
                out.append(Field(name(f"{inst}_{m.group(1)}_{m.group(2)}" if m else f"{inst}_{var}"), (f.ref,),
                                 f.unit or "1", f.ref))
        groups.append(SignalGroup(f"{RECORD_TOPIC}/{inst}", f"what the system records of '{inst}' ([system.record])",
                                  tuple(out)))
    return groups


CONTROLLER_CHANNEL = ChannelSpec("/controller", "robofish.ControllerEvent",
                                 "Scheduled parameter changes and controller decisions")
CONTROLLER_SCHEMA = {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": CONTROLLER_CHANNEL.schema,
                     "description": CONTROLLER_CHANNEL.description, "type": "object",
                     "properties": {"t": {"type": "number", "description": "simulation time (s)"},
                                    "source": {"type": "string", "description": "schedule | controller type"},
                                    "action": {"type": "string", "description": "what was decided"},
                                    "command": {"type": "object", "description": "CPG command after the decision"}},
                     "required": ["t", "source", "action"]}
LOG_TOPIC = "/log"


def command_text(command: Mapping[str, Any]) -> str:
    """A CPG command as a short line: 'A = [10, 15, 20, 25] deg, lags = [30, 15, 15] deg, f = 1 Hz'."""
    def nums(v):
        return "[" + ", ".join(format(float(x), ".4g") for x in v) + "]" if isinstance(v, (list, tuple)) \
            else format(float(v), ".4g")
    names = {"amplitudes_deg": ("A", " deg"), "phase_lags_deg": ("lags", " deg"), "frequency": ("f", " Hz"),
             "offsets_deg": ("offsets", " deg")}
    parts = []
    for k, v in command.items():
        if k == "offsets_deg" and isinstance(v, (list, tuple)) and not any(v):
            continue
        label, unit = names.get(k, (k, ""))
        try:
            parts.append(f"{label} = {nums(v)}{unit}")
        except (TypeError, ValueError):
            parts.append(f"{label} = {v}")
    return ", ".join(parts)


@dataclass(frozen=True)
class EventChannel:
    """A channel of JSON event messages with a declared schema (`properties` as in JSON Schema)."""

    topic: str
    schema: str
    description: str
    properties: Mapping[str, Any]

    def json_schema(self) -> dict:
        return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": self.schema,
                "description": self.description, "type": "object", "properties": dict(self.properties),
                "required": ["t"]}



def channel_fields(topic: str) -> Sequence[Field]:
    for g in SIGNAL_GROUPS:
        if g.topic == topic:
            return g.fields
    if topic == SIGNALS_TOPIC:
        return tuple(f for g in SIGNAL_GROUPS for f in g.fields)
    return ()


__all__ = ["Column", "EventChannel", "TypedField", "VALUES_TOPIC", "SIGNAL_GROUPS", "SIGNALS_TOPIC"]
