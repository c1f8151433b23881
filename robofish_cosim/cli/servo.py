"""The verb that identifies a servo from a bench log: identify servo."""
from __future__ import annotations

from pathlib import Path

from .lazy import lazy_verb


def add_parsers(sub) -> None:
    """identify, in `robofish --help`'s order."""
    from ..cosim.servo_system import PRESET_NAMES

    p = sub.add_parser("identify", help="identify a servo: fit Servo.fmu's parameters to a bench log of one servo "
                                        "(docs/servo_identification.md): servo_table.toml, identification.json")
    p.add_argument("action", choices=["servo"])
    p.add_argument("log", nargs="?", default=None, help="the bench log (CSV: time [s], command [rad], angle [rad], "
                                                        "current [A] or torque [N.m], optional temperature [degC])")
    p.add_argument("--bench", type=Path, default=None, help="the bench file (TOML): load inertia, spring, datasheet "
                                                            "figures, torque constant, thermal reference")
    p.add_argument("--out", default="out/identify_servo", help="output folder (default: %(default)s)")
    p.add_argument("--simulate", action="store_true", help="simulate the bench protocol with Servo.fmu first "
                                                           "(bench_log.csv, bench.toml) and fit that: plan a protocol")
    p.add_argument("--preset", default="standard", choices=list(PRESET_NAMES),
                   help="--simulate: the servo to simulate (default: %(default)s)")
    p.add_argument("--thermal-time-constant", type=float, default=None, metavar="S",
                   help="--simulate: the simulated servo's thermal time constant (s; default the preset's), short "
                        "to keep the hot phase short")
    p.add_argument("--seed", type=int, default=0, help="--simulate: seeds the sensor noise")
    p.set_defaults(func=lazy_verb("experiments.servo_identification.identify", "main"))
