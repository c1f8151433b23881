"""What a failed FMI call is: the fmi2Status names, and the errors an FMU raises (`FMUError`,
and `StepDiscarded` for an fmi2Discard from doStep, with what the FMU says about it:
fmi2Terminated, fmi2LastSuccessfulTime, so that a caller can end the run cleanly, as
fmpy's simulate_fmu does).
"""
from __future__ import annotations

FMI2_STATUS = ("fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending")
FMI2_DISCARD = 2


class FMUError(RuntimeError):
    """An FMU file is broken or an FMI call failed; the message names the file (and the
    instance) and holds what went wrong or what the FMU logged."""


class StepDiscarded(FMUError):
    """fmi2DoStep returned fmi2Discard: the FMU could not compute the step (a clean end of
    the run for a fixed-step master).  `time` is the step's start, `terminated` the FMU's
    fmi2Terminated status and `last_successful_time` its fmi2LastSuccessfulTime (None
    where the FMU does not say)."""

    def __init__(self, message: str, time: float, terminated: bool | None, last_successful_time: float | None):
        super().__init__(message)
        self.time, self.terminated, self.last_successful_time = time, terminated, last_successful_time

