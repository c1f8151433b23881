"""Calibrate the pike's two free coefficients against the paper (`robofish calibrate`).

No identified parameter set of the robot is public (fmu_src/pike/doc.md).  At the
paper's initial CPG parameters (A = [10, 15, 20, 25] deg, lags [30, 15, 15] deg, 1 Hz)
the coupled system should swim at the paper's 0.30 m/s mean forward speed u with a
0.24 m/s range of the head's lateral velocity v over one steady period.  Two
coefficients are fitted, because they are the two that move these two figures:

- `ct`, the body's tangential drag coefficient, balances the thrust and so sets u;
- `fin_cd90`, the fin's post-stall normal-force coefficient, sets the lateral force the
  tail swings the head with, so the range of v (at the paper's gait the last link swings
  about 69 deg: the fin is past stall and its lift slope has almost no leverage).

Bounded least squares (scipy) on the residuals scaled by the issue's tolerances
(0.01 m/s on u, 0.02 m/s on the range), for a named configuration
(cosim/configurations.py):

- `paper` (default): kinematic joints, quasi-steady fin, the first wave's wide bounds
  `BOUNDS`; `--write` makes the fitted values the FMU's defaults (model.toml).
- `bounded`: the standard servo in the loop, the unsteady fin, and `PHYSICAL_BOUNDS`,
  each with its literature source.  The targets may not be reachable inside them: the
  command then says by how much it misses and keeps the bounds.  The result goes into
  cosim/configurations.py (BOUNDED_COEFFICIENTS) by hand; studies/calibration.py writes
  docs/calibration.md with the fit, its residuals and the identifiability study.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...errors import InputError
from ...outputs import write_text
from ...paths import ROOT
from ...task.command import CPGCommand
from ...cosim.configurations import BOUNDED, CONFIGURATIONS, NAMES, PAPER, configuration
from ...cosim.fish import PikeSystem

TARGET_U = 0.30          # m/s, paper section 5
TARGET_V_RANGE = 0.24    # m/s
TOLERANCE = {"u": 0.01, "v_range": 0.02}
COEFFICIENTS = ("ct", "fin_cd90")
# ct on wetted area: from a streamlined hull (0.005) to a segmented robot with gaps,
# seams and pectoral fins; fin_cd90: static flat plate of AR 2.5 (1.2) up to a flapping
# plate with an attached leading-edge vortex (3.5).
BOUNDS = {"ct": (0.005, 0.2), "fin_cd90": (0.5, 3.5)}
#: The bounded configuration's bounds: (low, high, source).
PHYSICAL_BOUNDS = {
    "ct": (0.0075, 0.04,
           "on wetted area.  Floor: the friction coefficient of a streamlined pike or tuna body, 0.0075-0.009 "
           "(Sagong et al. 2013, as quoted in issue 12); ceiling: about 4.5 times that, an allowance for the form "
           "drag, seams, gaps and roughness of a segmented robot (issue 12: 'ct at most ~0.04')"),
    "fin_cd90": (1.17, 1.98,
                 "normal-force coefficient of a flat plate broadside: 1.17 for a square plate, 1.98 for a long "
                 "one (Aeronautical Engineer Data Book, table of drag coefficients, p. 95); the fin's aspect ratio "
                 "2.5 lies between (issue 12: 'fin_cd90 at most ~2')"),
}
#: Coefficients the bounded fit keeps at their literature values, with the bounds their
#: sensitivity is reported over (studies/calibration.py): (low, high, source).
FIXED_RANGES = {
    "cn": (0.74, 1.2, "cross-flow drag of a cylinder at right angles to the flow: 1.20 infinitely long, 0.74 at "
                      "length/diameter 5 (Aeronautical Engineer Data Book, p. 95); the model's default 1.2"),
    "fin_lift_factor": (0.86, 1.12, "lift slope of a wing of AR 2.5 relative to 2 pi AR / (AR + 2): Helmbold 3.0 "
                                    "/rad and slender-wing 3.9 /rad against 3.49 (fmu_src/pike/doc.md)"),
}
SETTLE_PERIODS = 20
MODEL_TOML = ROOT / "fmu_src" / "pike" / "model.toml"


def bounds_of(config: str) -> dict[str, tuple[float, float]]:
    """The search bounds of a configuration's fit."""
    if config == BOUNDED:
        return {k: (lo, hi) for k, (lo, hi, _) in PHYSICAL_BOUNDS.items()}
    return dict(BOUNDS)


def steady_swim(pike_parameters: dict[str, float] | None = None, cpg: CPGCommand | None = None,
                settle_periods: int = SETTLE_PERIODS, config: str = PAPER) -> tuple[float, float]:
    """Mean u and range of v over one steady period of the coupled system of configuration
    `config`, with `pike_parameters` over that configuration's."""
    cpg = cpg or CPGCommand()
    kwargs = configuration(config).system_arguments()
    kwargs["parameters"]["pike"].update(pike_parameters or {})
    with PikeSystem(cpg=cpg, **kwargs) as fish:
        fish.run_periods(settle_periods, record=False)
        swim = fish.run_periods(1)
    return float(swim.u.mean()), float(np.ptp(swim.v))


@dataclass
class Calibration:
    values: dict[str, float]
    u: float
    v_range: float
    config: str = PAPER

    @property
    def at_bound(self) -> list[str]:
        b = bounds_of(self.config)
        return [k for k, v in self.values.items() if np.isclose(v, b[k][0]) or np.isclose(v, b[k][1])]

    @property
    def residuals(self) -> dict[str, float]:
        return {"u": self.u - TARGET_U, "v_range": self.v_range - TARGET_V_RANGE}

    @property
    def within_tolerance(self) -> bool:
        return all(abs(r) <= TOLERANCE[k] for k, r in self.residuals.items())


def scaled_residuals(u: float, v_range: float) -> list[float]:
    return [(u - TARGET_U) / TOLERANCE["u"], (v_range - TARGET_V_RANGE) / TOLERANCE["v_range"]]


def start_values(config: str) -> dict[str, float]:
    if config == BOUNDED:
        return {k: float(CONFIGURATIONS[BOUNDED].pike[k]) for k in COEFFICIENTS}
    return current_defaults()


def calibrate(start: dict[str, float] | None = None, config: str = PAPER) -> Calibration:
    from scipy.optimize import least_squares

    b = bounds_of(config)
    x0 = np.array([(start or start_values(config))[k] for k in COEFFICIENTS])
    lo = np.array([b[k][0] for k in COEFFICIENTS])
    hi = np.array([b[k][1] for k in COEFFICIENTS])

    def residuals(x):
        return scaled_residuals(*steady_swim(dict(zip(COEFFICIENTS, x)), config=config))

    fit = least_squares(residuals, np.clip(x0, lo, hi), bounds=(lo, hi), x_scale=hi - lo,
                        diff_step=1e-3, xtol=1e-6, ftol=1e-6)
    values = {k: float(v) for k, v in zip(COEFFICIENTS, fit.x)}
    u, vr = steady_swim(values, config=config)
    return Calibration(values, u, vr, config)


def _variable_block(text: str, name: str) -> re.Match:
    m = re.search(r'(\[\[variable\]\]\nname = "%s"\n(?:(?!\[\[variable\]\]).)*?start = )([^\n]+)' % re.escape(name),
                  text, flags=re.S)
    if not m:
        raise KeyError(f"{MODEL_TOML}: no variable '{name}' with a start value")
    return m


def current_defaults(path: Path = MODEL_TOML) -> dict[str, float]:
    text = path.read_text()
    return {k: float(_variable_block(text, k).group(2)) for k in COEFFICIENTS}


def write_defaults(values: dict[str, float], path: Path = MODEL_TOML) -> None:
    text = path.read_text()
    for k, v in values.items():
        m = _variable_block(text, k)
        text = text[:m.start(2)] + f"{v:.4g}" + text[m.end(2):]
    write_text(path, text)


def main(args) -> int:
    config = getattr(args, "configuration", PAPER) or PAPER
    if config not in NAMES:
        raise InputError(f"--configuration {config!r}: expected one of {', '.join(NAMES)}")
    if args.write and config != PAPER:
        raise InputError(f"--write writes the FMU's defaults, which are the '{PAPER}' configuration's; "
                         f"copy the '{config}' result into cosim/configurations.py instead")
    before = start_values(config)
    u0, vr0 = steady_swim(before, config=config)
    print(f"configuration {config}: start {before}: u = {u0:.4f} m/s, range(v) = {vr0:.4f} m/s")
    cal = calibrate(before, config)
    res = cal.residuals
    print(f"fitted   {{{', '.join(f'{k!r}: {v:.4g}' for k, v in cal.values.items())}}}: "
          f"u = {cal.u:.4f} m/s, range(v) = {cal.v_range:.4f} m/s")
    print(f"residuals: u {res['u']:+.4f} m/s (tolerance {TOLERANCE['u']}), "
          f"range(v) {res['v_range']:+.4f} m/s (tolerance {TOLERANCE['v_range']})")
    at_bound = cal.at_bound
    if not cal.within_tolerance:
        print("the two targets cannot be met together inside the bounds"
              + (f" ({', '.join(at_bound)} at its bound)" if at_bound else "") + ": these are the closest residuals")
    if args.write:
        write_defaults(cal.values)
        import fmu_build
        from ...paths import fmu_dir
        fmu_build.build_all(fmu_dir(), models=["Pike"])
        fmu_build.build_all(fmu_dir() / "sanitize", sanitize=True, models=["Pike"])
        print(f"wrote the fitted values into {MODEL_TOML} and rebuilt Pike.fmu")
    return 0 if cal.within_tolerance else 1
