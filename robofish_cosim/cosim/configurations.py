"""Named model configurations: which pike coefficients, which fin model, which joints.

- `paper`: the first wave's reproduction.  The pike FMU's defaults (ct = 0.1426,
  fin_cd90 = 3.5, calibrated with ideal joints to the paper's 0.30 m/s and 0.24 m/s),
  the quasi-steady fin and the kinematic joints (system PIKE_NCPG).  Gymnasium id
  RoboFish/PikeNCPG-v0.
- `bounded`: every calibrated coefficient inside a literature bound
  (experiments/optimisation/calibration.py, PHYSICAL_BOUNDS; docs/calibration.md), the unsteady fin
  (Wagner lift lag and dynamic stall, fmu_src/pike/doc.md) and the standard servo of
  cosim/servo_system.py (the Dynamixel MX-64 class) in the loop.  Gymnasium id RoboFish/PikeNCPG-v1.

The bounded coefficients are the output of `robofish calibrate --configuration bounded`
(studies/calibration.py regenerates docs/calibration.md with the same fit); they are copied
here by hand, and tests/test_calibration.py checks that they are a stationary point of
that fit inside the bounds.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Mapping

from .servo_system import SERVO_SYSTEM, pike_torque_driven, servo_parameters

PAPER = "paper"
BOUNDED = "bounded"


@dataclass(frozen=True)
class Configuration:
    name: str
    description: str
    pike: Mapping[str, Any] = field(default_factory=dict)
    """Pike parameters over the FMU's defaults."""
    servo: str | None = None
    """Servo preset (cosim/servo_system.py), None: the kinematic joints."""

    def system_arguments(self) -> dict[str, Any]:
        """`PikeSystem` keyword arguments (description, parameters) of this configuration."""
        if self.servo is None:
            return {"parameters": {"pike": dict(self.pike)}}
        return {"description": SERVO_SYSTEM,
                "parameters": {"pike": {**pike_torque_driven(self.servo), **self.pike}, "servo": servo_parameters(self.servo)}}


#: The unsteady fin of the bounded configuration.
UNSTEADY_FIN = MappingProxyType({"fin_unsteady": True, "fin_dynamic_stall": True})
#: Fitted by `robofish calibrate --configuration bounded` (docs/calibration.md).
BOUNDED_COEFFICIENTS = MappingProxyType({"ct": 0.04, "fin_cd90": 1.17})

CONFIGURATIONS: Mapping[str, Configuration] = MappingProxyType({
    PAPER: Configuration(PAPER, "the paper reproduction: the pike's calibrated defaults, quasi-steady fin, "
                                "kinematic (ideal) joints"),
    BOUNDED: Configuration(BOUNDED, "coefficients inside literature bounds, unsteady fin, standard servo",
                           pike={**UNSTEADY_FIN, **BOUNDED_COEFFICIENTS}, servo="standard"),
})
NAMES = tuple(CONFIGURATIONS)


def configuration(name: str) -> Configuration:
    if name not in CONFIGURATIONS:
        raise KeyError(f"configuration '{name}': expected one of {', '.join(NAMES)}")
    return CONFIGURATIONS[name]
