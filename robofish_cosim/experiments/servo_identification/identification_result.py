"""What `robofish identify servo` found (`Estimate` per parameter, `Identification`) and how
it is written: the scenario's servo table within Servo.fmu's ranges (servo_table.toml), the
report (identification.json) and the console table."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from .bench_file import Bench


@dataclass
class Estimate:
    value: float
    sigma: float | None
    unit: str
    how: str            # "fitted", "known" (bench file) or "preset" (not identified)

    def as_dict(self) -> dict[str, Any]:
        return {"value": self.value, "sigma": self.sigma, "unit": self.unit, "how": self.how}



@dataclass
class Identification:
    parameters: dict[str, Estimate]
    residuals: dict[str, float]
    notes: list[str]
    samples: dict[str, int]



def _servo_ranges() -> dict[str, tuple[float, float]]:
    """Servo.fmu's declared range of each per-joint parameter (of servo 1) and derate_start."""
    from ...cosim.model_description import read_fmu
    from ...paths import fmu_path
    md = read_fmu(fmu_path("Servo"), test_members=False)
    out = {}
    for v in md.modelVariables:
        name = v.name.replace("[1]", "")
        if v.causality == "parameter" and v.min is not None and ("[" not in v.name or v.name.endswith("[1]")):
            out[name] = (float(v.min), float(v.max))
    return out


def servo_start(name: str) -> float:
    """Servo.fmu's start value of a parameter (its default)."""
    from ...cosim.model_description import read_fmu
    from ...paths import fmu_path
    md = read_fmu(fmu_path("Servo"), test_members=False)
    return float(next(v.start for v in md.modelVariables if v.name == name))


TABLE_ORDER = ("stall_torque", "no_load_speed", "saturation_error", "derivative_time", "viscous_friction",
               "coulomb_friction", "armature", "backlash", "continuous_torque", "thermal_time_constant", "derate_start")


def servo_table(result: Identification, preset: str, source: str) -> tuple[str, list[str]]:
    """The scenario's `servo` table (docs/scenarios.md, "servo") as TOML text, each value
    inside Servo.fmu's declared range (a value the fit put outside is clipped and said so)."""
    ranges = _servo_ranges()
    lines = [f"# Servo.fmu parameters identified from {source} by `robofish identify servo`;",
             "# paste into a scenario (it is its top-level `servo` table) or append this file to one.",
             "# identification.json beside it has each value's standard deviation and how it was obtained.",
             "[servo]", f'preset = "{preset}"   # every parameter not listed']
    clipped = []
    for name in TABLE_ORDER:
        e = result.parameters.get(name)
        if e is None:
            continue
        value = e.value
        lo, hi = ranges[name]
        if name == "continuous_torque":
            hi = min(hi, result.parameters["stall_torque"].value)
        if not lo <= value <= hi and abs(min(max(value, lo), hi) - value) > 2.0 * (e.sigma or 0.0):
            clipped.append(f"{name}: the fit gave {value:.6g} {e.unit}, outside Servo.fmu's range [{lo:g}, {hi:g}]: "
                           f"written as {min(max(value, lo), hi):.6g}")
        value = min(max(value, lo), hi)
        sigma = f" +- {e.sigma:.2g}" if e.sigma is not None else ""
        lines.append(f"{name} = {value!r}   # {e.unit}, {e.how}{sigma}")
    return "\n".join(lines) + "\n", clipped


def report(result: Identification, source: str, bench: Bench, truth: Mapping[str, float] | None = None) -> dict:
    p = result.parameters
    b_e = p["stall_torque"].value / p["no_load_speed"].value
    p_cont = p["continuous_torque"].value ** 2 / b_e
    derived = {"kp [N.m/rad]": p["stall_torque"].value / p["saturation_error"].value,
               "back_emf_damping [N.m.s/rad]": b_e,
               "continuous_copper_loss [W]": p_cont,   # P_cont: the copper loss at thermal load 1
               "thermal_resistance [K/W]": bench.rig.allowed_rise / p_cont if bench.has_thermal else None}
    out = {"log": source, "preset": bench.preset, "rig": bench.rig.__dict__,
           "parameters": {k: e.as_dict() for k, e in result.parameters.items()}, "derived": derived,
           "residuals": result.residuals, "samples": result.samples, "notes": result.notes}
    if truth is not None:
        out["truth"] = dict(truth)
        out["relative_error"] = {k: (e.value - truth[k]) / truth[k] for k, e in result.parameters.items()
                                 if e.how == "fitted" and truth.get(k)}
    return out


def format_result(result: Identification, truth: Mapping[str, float] | None = None) -> str:
    rows = [f"{'parameter':<24}{'value':>12}{'sigma':>11}  {'unit':<10}how" + ("       true   error" if truth else "")]
    for name in TABLE_ORDER:
        e = result.parameters.get(name)
        if e is None:
            continue
        sigma = f"{e.sigma:11.3g}" if e.sigma is not None else " " * 11
        row = f"{name:<24}{e.value:12.5g}{sigma}  {e.unit:<10}{e.how:<7}"
        if truth and name in truth:
            row += f"{truth[name]:10.4g}" + (f" {100 * (e.value - truth[name]) / truth[name]:+6.1f} %"
                                             if e.how == "fitted" and truth[name] else "")
        rows.append(row)
    rows += [f"residual {k}: {v:.3g}" for k, v in result.residuals.items()]
    return "\n".join(rows)
