"""Scenario files (TOML): what to simulate.  Loading validates everything; a bad file
gets a `ScenarioError` naming the file, the key, the value and what was expected.

What the FMUs accept is read from their model descriptions (whatever FMU files the
scenario names): each parameter's min/max, the N-CPG inputs' ranges for the [cpg]
values (degrees converted as the system converts them, `task.command.cpg_inputs`), the pike's
current inputs for the worst case of all currents together (every envelope at full
strength at once, per component) and the amplitude inputs for the actuator faults'
lowest efficiency products.  Each [fmus] file must be a loadable FMU of the model its
key names.  So nothing the validator accepts is refused by an FMU range check mid-run;
validation only refuses, it never changes a value.

    name = "calm"                       # required
    description = "..."
    duration = 20.0                     # s, required
    comm_step = 0.01                    # s (default: robofish_cosim.cosim.fish.DEFAULT_COMM_STEP;
                                        #    at most MAX_COMM_STEP = 0.05, see docs/accuracy.md)
    scheme = "gauss-seidel"             # or "jacobi"
    input_derivatives = true
    configuration = "paper"             # optional, default DEFAULT_CONFIGURATION: the named
                                        #   model configuration (cosim/configurations.py): its
                                        #   pike parameters under [parameters.pike], its servo
                                        #   unless the servo key says otherwise
    servo = "standard"                  # optional: "ideal" | "standard" | "high_torque" | "hobby" |
                                        #   { preset = "standard", "stall_torque[4]" = 1.0 }
                                        #   (a per-joint name alone: all four joints;
                                        #   dt, derate_start, friction_velocity,
                                        #   explicit_torque: one value, as written):
                                        #   the N-CPG drives the torque-driven pike through
                                        #   Servo.fmu (cosim/servo_system.py); absent: the
                                        #   configuration's (paper: none, PIKE_NCPG)

    [fmus]                              # optional; paths relative to this file
    pike = "../fmus/Pike.fmu"           # default: the built FMUs
    ncpg = "../fmus/NCPG.fmu"

    [parameters.pike]                   # FMU parameter overrides, checked against the FMU
    rho = 1000.0
    [parameters.ncpg]
    alpha = 20.0

    [cpg]                               # start command (default: the paper's initial one)
    amplitudes_deg = [10, 15, 20, 25]
    phase_lags_deg = [30, 15, 15]
    frequency = 1.0                     # Hz
    offsets_deg = [0, 0, 0, 0]
    [[cpg.schedule]]                    # optional changes, any subset of the four keys
    time = 4.0
    frequency = 0.8

    [controller]
    type = "fixed"                      # or "agent": a trained DQN agent (experiments/single_run/controllers.py)
    # agent = "../agents/trained/seed0/agent.pt"   # required for "agent", relative to this file
    # online_learning = false           # keep learning while swimming
    # every = 3                         # periods per decision (settle 2 + measure 1, as the env)
    # first_decision = 10               # periods swum before the first decision
    # start = "optimised"               # best_params.json next to the agent, or "scenario" ([cpg])
    # [controller.online]               # agents.online.OnlineConfig: learning_rate, buffer_size, ...
    # [controller.revert]               # agents.online.RevertSettings: enabled, margin, memory

    [[disturbance]]                     # any number; kinds and keys: DISTURBANCE_KEYS
    type = "current"
    velocity = [-0.1, 0.0]              # m/s, world frame
    start = 10.0                        # s
    ramp = 0.0                          # s (0: a step)
    end = 30.0                          # s, optional
    # type = "servo_fault": joint, stall_torque_factor / speed_factor (0..1), stuck = true
    # (only with a servo; applied to Servo.fmu's tunable parameters)

    [trace]
    decimation = 1                      # write every n-th communication step
    [summary]
    settle_periods = 2.0                # periods skipped after each phase boundary
    imu_distance = 0.0                  # m: the IMU's point ahead of the head's centre of mass
"""
from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

from ..cosim.configurations import BOUNDED, CONFIGURATIONS, NAMES as CONFIGURATION_NAMES, PAPER
from ..cosim.fish import DEFAULT_COMM_STEP, comm_step_problem
from ..cosim.servo_system import PIKE_TORQUE_DRIVEN, PRESET_NAMES, pike_torque_driven, servo_parameters
from ..task.command import CPGCommand
from ..task.metrics import DEFAULT_IMU_DISTANCE
from ..task.paper import PAPER_AMPLITUDES_DEG, PAPER_FREQUENCY_HZ, PAPER_PHASE_LAGS_DEG
from .checks import Checker, ScenarioError, duration_steps_problem
from .controller import parse_controller
from .disturbances import (ActuatorFault, CrossCurrent, Disturbances, Envelope, Gust, ServoFault, Turbulence,
                           UniformCurrent)
from .fmu_checks import (check_constraints, check_cpg, check_currents, check_faults, check_parameter, cpg_values,
                         fmu_parameters)
from .scenario import Scenario, ScheduledChange
from .schema import (CPG_KEYS, DISTURBANCE_KEYS, FMU_NAMES, MAX_CURRENT, MAX_DURATION, SERVO_PRESET_KEY, TOP_KEYS,
                     run_budget_problem)
from .system_table import parse_system


#: The model configuration of a scenario without a `configuration` key.
DEFAULT_CONFIGURATION = BOUNDED


def _disturbance(ctx: Checker, i: int, tbl: Any, heading: float, servo: bool = False) -> tuple[Any, dict]:
    key = f"disturbance[{i}]"
    if not isinstance(tbl, dict):
        ctx.fail(key, tbl, "a table ([[disturbance]])")
    kind = ctx.string(f"{key}.type", tbl.get("type"), tuple(DISTURBANCE_KEYS))
    if kind == "servo_fault" and not servo:
        ctx.fail(f"{key}.type", kind, "a disturbance this scenario can apply: a servo_fault needs a servo "
                 "(a top-level servo = 'standard', 'high_torque', 'ideal' or a table)")
    ctx.table(key, tbl, DISTURBANCE_KEYS[kind])
    start = ctx.number(f"{key}.start", tbl.get("start", 0.0), 0.0, what=" (s)")
    ramp = ctx.number(f"{key}.ramp", tbl.get("ramp", 0.0), 0.0, what=" (s)")
    end = None
    if "end" in tbl:
        end = ctx.number(f"{key}.end", tbl["end"], start + ramp, what=f" (s, after start + ramp = {start + ramp:g})")
    if "label" in tbl:
        ctx.string(f"{key}.label", tbl["label"])
    env = Envelope(start, ramp, end)

    def req(name: str):
        if name not in tbl:
            ctx.fail(f"{key}.{name}", "(missing)", f"a value for '{name}' ({DISTURBANCE_KEYS[kind][name]})")
        return tbl[name]

    if kind == "current":
        d = UniformCurrent(env, velocity=ctx.vector(f"{key}.velocity", req("velocity"), 2, -MAX_CURRENT, MAX_CURRENT, " (m/s)"))
    elif kind == "cross_current":
        d = CrossCurrent(env, speed=ctx.number(f"{key}.speed", req("speed"), -MAX_CURRENT, MAX_CURRENT, what=" (m/s)"),
                         heading=heading)
    elif kind == "gust":
        d = Gust(env, amplitude=ctx.vector(f"{key}.amplitude", req("amplitude"), 2, -MAX_CURRENT, MAX_CURRENT, " (m/s)"),
                 frequency=ctx.number(f"{key}.frequency", req("frequency"), 0.0, 20.0, lo_open=True, what=" (Hz)"),
                 phase=math.radians(ctx.number(f"{key}.phase_deg", tbl.get("phase_deg", 0.0), -360.0, 360.0, what=" (deg)")))
    elif kind == "turbulence":
        d = Turbulence(env, sigma=ctx.number(f"{key}.sigma", req("sigma"), 0.0, 1.0, what=" (m/s)"),
                       correlation_time=ctx.number(f"{key}.correlation_time", req("correlation_time"), 0.0, 1000.0,
                                                   lo_open=True, what=" (s)"),
                       seed=ctx.integer(f"{key}.seed", req("seed"), 0, 2**63 - 1),
                       resolution=ctx.number(f"{key}.resolution", tbl.get("resolution", 0.01), 1e-4, 1.0, what=" (s)"),
                       mean=ctx.vector(f"{key}.mean", tbl.get("mean", [0.0, 0.0]), 2, -MAX_CURRENT, MAX_CURRENT, " (m/s)"))
    elif kind == "servo_fault":
        if not any(k in tbl for k in ("stall_torque_factor", "speed_factor", "stuck")):
            ctx.fail(key, tbl, "at least one of stall_torque_factor, speed_factor, stuck")
        d = ServoFault(env, joint=ctx.integer(f"{key}.joint", req("joint"), 1, 4),
                       stall_torque_factor=ctx.number(f"{key}.stall_torque_factor", tbl.get("stall_torque_factor", 1.0),
                                                      0.0, 1.0),
                       speed_factor=ctx.number(f"{key}.speed_factor", tbl.get("speed_factor", 1.0), 0.0, 1.0),
                       stuck=ctx.boolean(f"{key}.stuck", tbl.get("stuck", False)))
    else:
        d = ActuatorFault(env, joint=ctx.integer(f"{key}.joint", req("joint"), 1, 4),
                          efficiency=ctx.number(f"{key}.efficiency", req("efficiency"), 0.0, 1.0))
    return d, dict(tbl)


def _servo_spec(ctx: Checker, value: Any) -> tuple[str, dict[str, Any]]:
    """The top-level `servo`: (preset, overrides by Servo.fmu parameter name, unchecked)."""
    if isinstance(value, str):
        return ctx.string("servo", value, PRESET_NAMES), {}
    if not isinstance(value, dict):
        ctx.fail("servo", value, f"one of {', '.join(repr(p) for p in PRESET_NAMES)} or a table "
                 f"({SERVO_PRESET_KEY} = ... and Servo.fmu parameters)")
    if SERVO_PRESET_KEY not in value:
        ctx.fail(f"servo.{SERVO_PRESET_KEY}", "(missing)", f"one of {', '.join(repr(p) for p in PRESET_NAMES)}")
    preset = ctx.string(f"servo.{SERVO_PRESET_KEY}", value[SERVO_PRESET_KEY], PRESET_NAMES)
    return preset, {k: v for k, v in value.items() if k != SERVO_PRESET_KEY}


def _check_explicit_torque_connected(ctx: Checker, params: dict, system: Any, overrides: dict, written: dict) -> None:
    """With explicit_torque = true Servo.fmu hands the pike a zero torque law (kp, kv, torque
    limit 0) and outputs torque_ff instead: refuse it unless the system feeds torque_ff to
    the pike, else the joints would swing free without a word."""
    if params.get("explicit_torque") is not True:
        return
    connected = {(src, dst) for src, dst in system.connections}
    if all((f"servo.torque_ff[{k}]", f"pike.torque_ff[{k}]") in connected for k in range(1, 5)):
        return
    key, value = (("servo.explicit_torque", overrides["explicit_torque"]) if "explicit_torque" in overrides
                  else ("parameters.servo.explicit_torque", written.get("explicit_torque", True)))
    ctx.fail(key, value, "false, or a system that connects servo.torque_ff[1..4] to pike.torque_ff[1..4] (with "
             "explicit_torque the servo hands the pike no torque law and outputs torque_ff: unconnected, the joints "
             "would swing free)")


def parse_scenario(doc: Any, source: str = "<memory>", base_dir: Path | None = None, text: str = "") -> Scenario:
    """Validate a scenario given as a dict (as TOML parses it)."""
    ctx = Checker(source)
    ctx.table("", doc, TOP_KEYS)
    if "name" not in doc:
        ctx.fail("name", "(missing)", "a scenario name (string)")
    if "duration" not in doc:
        ctx.fail("duration", "(missing)", "the simulated time in s (a number > 0)")
    sc = Scenario(name=ctx.string("name", doc["name"]),
                  duration=ctx.number("duration", doc["duration"], 0.0, MAX_DURATION, lo_open=True, what=" (s)"),
                  source=source, text=text)
    sc.description = ctx.string("description", doc.get("description", ""))
    sc.comm_step = ctx.number("comm_step", doc.get("comm_step", DEFAULT_COMM_STEP), 0.0, lo_open=True, what=" (s)")
    if comm_step_problem(sc.comm_step):
        ctx.fail("comm_step", doc["comm_step"], comm_step_problem(sc.comm_step))
    sc.scheme = ctx.string("scheme", doc.get("scheme", "gauss-seidel"), ("gauss-seidel", "jacobi"))
    sc.input_derivatives = ctx.boolean("input_derivatives", doc.get("input_derivatives", True))
    if sc.duration < sc.comm_step:
        ctx.fail("duration", doc["duration"], f"at least one communication step ({sc.comm_step:g} s)")
    if run_budget_problem(sc.duration, sc.comm_step):
        ctx.fail("duration", doc["duration"], run_budget_problem(sc.duration, sc.comm_step))
    if duration_steps_problem(sc.duration, sc.comm_step):
        ctx.fail("duration", doc["duration"], duration_steps_problem(sc.duration, sc.comm_step))

    fm = ctx.table("fmus", doc.get("fmus", {}), {n: "" for n in FMU_NAMES})
    for which in FMU_NAMES:
        if which in fm:
            sc.fmus[which] = ctx.existing_file(f"fmus.{which}", fm[which], base_dir, "an existing .fmu file")
    sc.configuration = ctx.string("configuration", doc.get("configuration", DEFAULT_CONFIGURATION), CONFIGURATION_NAMES)
    config = CONFIGURATIONS[sc.configuration]
    servo_value = doc["servo"] if "servo" in doc else config.servo
    if "servo" not in doc and servo_value is not None and isinstance(doc.get("system"), dict) \
            and "base" in doc["system"]:
        ctx.fail("system.base", doc["system"]["base"],
                 f"no base with the '{sc.configuration}' configuration, whose joints are the {servo_value} servo "
                 f"(its system is the servo system): write configuration = '{PAPER}' for the kinematic paper system")
    servo = _servo_spec(ctx, servo_value) if servo_value is not None else None
    sc.system, models = parse_system(ctx, doc.get("system", {}), sc.fmus, fm, base_dir, servo=servo is not None)
    sc.parameters = fmu_parameters(ctx, doc.get("parameters", {}), models)
    own = {name: check_parameter(ctx, f"configuration ({sc.configuration}): pike parameter {name}", name, value, models["pike"]) for name, value in config.pike.items()}
    sc.parameters["pike"] = {**own, **sc.parameters["pike"]}
    if servo is not None:
        sc.servo = servo_value if isinstance(servo_value, str) else dict(servo_value)
        preset, overrides = servo
        checked = {name: check_parameter(ctx, f"servo.{name}", name, value, models["servo"], per_joint=True)
                   for name, value in overrides.items()}
        sc.parameters["pike"] = {**PIKE_TORQUE_DRIVEN, **sc.parameters["pike"]}
        sc.parameters["servo"] = {**servo_parameters(preset, **checked), **sc.parameters["servo"]}
        _check_explicit_torque_connected(ctx, sc.parameters["servo"], sc.system, overrides,
                                         doc.get("parameters", {}).get("servo", {}))
    written = doc.get("parameters", {})
    for which, model in models.items():   # what initialization would refuse, said here
        tables = {f"parameters.{which}": written.get(which, {})}
        if which == "servo" and servo is not None:
            tables["servo"] = servo[1]
        check_constraints(ctx, which, sc.parameters.get(which, {}), model, tables)
    cpg = ctx.table("cpg", doc.get("cpg", {}), CPG_KEYS)
    start = cpg_values(ctx, "cpg", cpg, models["ncpg"])
    sc.cpg = CPGCommand(start.get("amplitudes_deg", PAPER_AMPLITUDES_DEG), start.get("phase_lags_deg", PAPER_PHASE_LAGS_DEG),
                        start.get("frequency", PAPER_FREQUENCY_HZ), start.get("offsets_deg", (0.0,) * 4))
    for name in ("amplitudes_deg", "phase_lags_deg", "frequency", "offsets_deg"):
        if name not in start:  # the defaults must suit this N-CPG too
            value = getattr(sc.cpg, name)
            check_cpg(ctx, f"cpg.{name}", name, list(value) if name != "frequency" else value, value,
                      models["ncpg"], default=True)
    sched = cpg.get("schedule", [])
    if not isinstance(sched, list):
        ctx.fail("cpg.schedule", sched, "an array of tables ([[cpg.schedule]])")
    last = -1.0
    for i, ev in enumerate(sched):
        key = f"cpg.schedule[{i}]"
        ctx.table(key, ev, {"time": "", "amplitudes_deg": "", "phase_lags_deg": "", "frequency": "", "offsets_deg": ""})
        if "time" not in ev:
            ctx.fail(f"{key}.time", "(missing)", "the time of the change in s")
        t = ctx.number(f"{key}.time", ev["time"], 0.0, sc.duration, what=f" (s, within the duration {sc.duration:g})")
        if t < last:
            ctx.fail(f"{key}.time", ev["time"], f"a time >= the previous change's ({last:g} s)")
        last = t
        changes = cpg_values(ctx, key, ev, models["ncpg"])
        if not changes:
            ctx.fail(key, ev, "at least one of amplitudes_deg, phase_lags_deg, frequency, offsets_deg")
        sc.schedule.append(ScheduledChange(t, changes))

    sc.controller = parse_controller(doc.get("controller", {"type": "fixed"}), source, base_dir)

    heading = float(sc.parameters["pike"].get("psi0", 0.0))
    dist = doc.get("disturbance", [])
    if not isinstance(dist, list):
        ctx.fail("disturbance", dist, "an array of tables ([[disturbance]])")
    items, specs = [], []
    for i, d in enumerate(dist):
        obj, spec = _disturbance(ctx, i, d, heading, servo=sc.servo is not None)
        if obj.envelope.start >= sc.duration:
            ctx.fail(f"disturbance[{i}].start", obj.envelope.start, f"a time before the end of the run ({sc.duration:g} s)")
        items.append(obj)
        specs.append(spec)
    sc.disturbances = Disturbances(items)
    sc.disturbance_specs = specs
    if servo is not None:
        # The preset's RK4 step (servo_system.TORQUE_STEP_MAX) only for its servos unchanged:
        # other parameters or a fault (a stuck joint's stiff friction) get the pike's 1 ms.
        preset = servo[0]
        unchanged = (sc.parameters["servo"] == servo_parameters(preset)
                     and not any(isinstance(d, ServoFault) for d in items))
        sc.parameters["pike"] = {**pike_torque_driven(preset if unchanged else None), **sc.parameters["pike"]}
    check_currents(ctx, sc, models["pike"])
    check_faults(ctx, sc, cpg, models["ncpg"])

    tr = ctx.table("trace", doc.get("trace", {}), {"decimation": ""})
    sc.decimation = ctx.integer("trace.decimation", tr.get("decimation", 1), 1, 10**6)
    sm = ctx.table("summary", doc.get("summary", {}), {"settle_periods": "", "imu_distance": ""})
    sc.settle_periods = ctx.number("summary.settle_periods", sm.get("settle_periods", 2.0), 0.0, 100.0)
    pike = models["pike"]
    head = float(sc.parameters.get("pike", {}).get("head_length", pike.var("head_length").start))
    sc.imu_distance = ctx.number("summary.imu_distance", sm.get("imu_distance", DEFAULT_IMU_DISTANCE),
                                 -0.5 * head, 0.5 * head, what=" (m ahead of the head's centre of mass: inside the "
                                                                f"head, whose length is {head:g} m)")
    return sc


def read_toml(path: str | Path, what: str = "scenario file") -> tuple[dict, str]:
    """The document and text of a TOML file (a scenario, sweep or tune file); ScenarioError
    naming the file where it is missing, not UTF-8 or not TOML."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"{path}: no such {what}")
    try:
        text = path.read_bytes().decode("utf-8")
        return tomllib.loads(text), text
    except UnicodeDecodeError as e:
        raise ScenarioError(f"{path}: not UTF-8 text ({e})") from None
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{path}: not valid TOML: {e}") from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file."""
    doc, text = read_toml(path)
    return parse_scenario(doc, str(path), Path(path).parent, text)
