"""An FMU's raw ctypes entry points for hot loops (`RawCalls`, the master's stepping loop):
a step costs one batched set, one doStep and one batched get, with no per-variable Python
work."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable


@dataclass(frozen=True)
class RawCalls:
    """An FMU's raw ctypes entry points, for hot loops (the master's): fmpy's DLL functions
    with their argtypes set, called with `component` first, each returning an fmi2Status
    (an int; pass it to `FMU.check`).  For example
    `calls.doStep(calls.component, t, h, no_set_prior)`."""

    component: int  # the fmi2Component (fmi2Instantiate's result)
    setReal: Callable[..., int]  # (component, vr[], nvr, const value[])
    getReal: Callable[..., int]  # (component, vr[], nvr, value[] out)
    doStep: Callable[..., int]  # (component, t, h, noSetFMUStatePriorToCurrentPoint)
    setRealInputDerivatives: Callable[..., int]  # (component, vr[], nvr, order[], value[])
