"""The bench file of `robofish identify servo` (TOML: the rig's load, what is known of the
servo, the torque sensor, the thermal reference; docs/servo_identification.md): read and
checked, written (beside a simulated log), and the simulated bench's default."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ...cosim.servo_system import PRESET_NAMES, SERVO_PRESETS
from .bench import BenchRig

#: The simulated bench's sampling interval and servo loop period (s).
BENCH_STEP = 0.001


BENCH_KEYS = {"load": {"inertia": "", "spring": ""},
              "servo": {"preset": "", "stall_torque": "", "no_load_speed": "", "backlash": ""},
              "sensors": {"torque_constant": "", "torque_hold": ""},
              "thermal": {"ambient": "", "allowed_rise": ""}}


@dataclass
class Bench:
    """The bench file: the rig, what is known of the servo, the base preset."""
    rig: BenchRig
    preset: str = "standard"
    known: dict[str, float] = field(default_factory=dict)   # stall_torque, no_load_speed, backlash
    has_thermal: bool = False


def read_bench(path: str | Path) -> Bench:
    from ...scenario.checks import Checker
    from ...scenario.loader import read_toml
    doc, _ = read_toml(path, "bench file")
    ctx = Checker(str(path))
    ctx.table("", doc, BENCH_KEYS)
    tables = {k: ctx.table(k, doc.get(k, {}), keys) for k, keys in BENCH_KEYS.items()}
    load = tables["load"]
    if "inertia" not in load:
        ctx.fail("load.inertia", "(missing)", "the inertia of the arm about the shaft (kg m2)")
    inertia = ctx.number("load.inertia", load["inertia"], 0.0, 10.0, lo_open=True, what=" (kg m2)")
    spring = ctx.number("load.spring", load.get("spring", 0.0), 0.0, 1e4, what=" (N m/rad)")
    servo = tables["servo"]
    preset = ctx.string("servo.preset", servo.get("preset", "standard"), PRESET_NAMES)
    base = SERVO_PRESETS[preset]
    known = {"stall_torque": ctx.number("servo.stall_torque", servo.get("stall_torque", base["stall_torque"]),
                                        0.001, 1e4, what=" (N m)"),
             "no_load_speed": ctx.number("servo.no_load_speed", servo.get("no_load_speed", base["no_load_speed"]),
                                         0.1, 1e4, what=" (rad/s)"),
             "backlash": ctx.number("servo.backlash", servo.get("backlash", base["backlash"]), 0.0, 0.2,
                                    what=" (rad)")}
    kt = tables["sensors"].get("torque_constant")
    kt = None if kt is None else ctx.number("sensors.torque_constant", kt, 0.0, 1e3, lo_open=True,
                                            what=" (N m/A at the output)")
    hold = ctx.number("sensors.torque_hold", tables["sensors"].get("torque_hold", 0.0), 0.0, 0.1,
                      what=" (s: how long the drive holds each logged torque; 0 for a measured current)")
    th = tables["thermal"]
    ambient = ctx.number("thermal.ambient", th.get("ambient", 25.0), -50.0, 100.0, what=" (degC)")
    rise = ctx.number("thermal.allowed_rise", th.get("allowed_rise", 60.0), 1.0, 300.0, lo_open=True,
                      what=" (K: the winding's temperature rise at thermal load 1)")
    rig = BenchRig(load_inertia=inertia, spring=spring, torque_constant=kt, ambient=ambient, allowed_rise=rise,
                   torque_hold=hold)
    return Bench(rig, preset, known, has_thermal=bool(th))


def bench_text(bench: Bench) -> str:
    """The bench file of `bench` (what --simulate writes beside its log)."""
    r = bench.rig
    lines = ["# the bench rig and what is known of the servo (docs/servo_identification.md)",
             "[load]", f"inertia = {r.load_inertia!r}        # kg m2, the arm about the shaft",
             f"spring = {r.spring!r}         # N m/rad, torsion spring to the frame", "",
             "[servo]", f'preset = "{bench.preset}"     # parameters the bench does not identify'] \
        + [f"{k} = {v!r}" for k, v in bench.known.items()]
    lines += ["", "[sensors]"]
    if r.torque_constant:
        lines.append(f"torque_constant = {r.torque_constant!r}   # N m/A at the output")
    lines.append(f"torque_hold = {r.torque_hold!r}   # s: how long the drive holds each logged torque")
    lines += ["", "[thermal]", f"ambient = {r.ambient!r}        # degC",
              f"allowed_rise = {r.allowed_rise!r}   # K at thermal load 1"]
    return "\n".join(lines) + "\n"


def default_bench(preset: str) -> Bench:
    """The simulated bench's rig for a preset: an arm of the servo's own reflected inertia,
    a spring that takes the protocol's hold (0.8x stall) at 0.6 rad, current sensed
    at a 12 V supply's torque constant (V / no-load speed), winding limit 60 K above 25 degC."""
    p = SERVO_PRESETS[preset]
    rig = BenchRig(load_inertia=round(max(p["armature"], 0.005), 4), spring=round(0.8 * p["stall_torque"] / 0.6, 3),
                   torque_constant=12.0 / p["no_load_speed"], ambient=25.0, allowed_rise=60.0,
                   torque_hold=BENCH_STEP)
    known = {k: p[k] for k in ("stall_torque", "no_load_speed", "backlash")}
    return Bench(rig, preset, known, has_thermal=True)
