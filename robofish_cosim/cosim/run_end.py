"""How a run ends when an FMU discards a step (fmi2Discard from its doStep): the record of
it (`RunEnd`), and the rest of a step that the FMU says it computed whole (`finish_step`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .plan import JACOBI, FMUPlan


@dataclass(frozen=True)
class RunEnd:
    """A run that an FMU ended: fmi2Discard from its doStep (FMI 2.0.5 section 4.2.2: the
    slave could not compute the step; with fmi2Terminated = true it wants the simulation
    to end).  `time` and `step_index`: the last communication point every FMU reached
    (the rows up to it are complete); `last_successful_time`: how far the FMU itself got
    (fmi2LastSuccessfulTime, None where it does not say)."""

    fmu: str
    status: str
    time: float
    step_index: int
    terminated: bool | None
    last_successful_time: float | None
    message: str

    def as_dict(self) -> dict:
        return {"fmu": self.fmu, "status": self.status, "time": self.time, "step": self.step_index,
                "terminated": self.terminated, "last_successful_time": self.last_successful_time,
                "message": self.message}


def finish_step(plans: Sequence[FMUPlan], scheme: str, sig: np.ndarray, der_active: list[bool], j: int, t: float,
                h: float, nsp: int) -> bool:
    """The rest of the step from t after FMU j computed it whole but returned fmi2Discard:
    read j's outputs, then set (Gauss-Seidel; Jacobi set them all already), step and
    read every FMU after j.  False if any call fails (the run then ends at t).  `sig` is
    the master's `signals`, `nsp` the noSetFMUStatePriorToCurrentPoint of the step."""
    p = plans[j]
    c = p.calls
    if c.getReal(c.component, p.out_vr, p.n_out, p.out_ptr) > 1 or \
            any(tc.get(c.component, sig) > 1 for tc in p.typed_out):
        return False
    for q in plans[j + 1:]:
        c = q.calls
        if scheme != JACOBI:
            if q.connected:
                if q.gather is not None:
                    np.take(sig, q.gather, out=q.gather_buf)
                if c.setReal(c.component, q.in_vr, q.n_in, q.in_ptr) > 1:
                    return False
            if q.typed_in_connected and any(tc.set(c.component, sig) > 1 for tc in q.typed_in):
                return False
            d = q.der
            if d is not None and der_active[q.index] and \
                    c.setRealInputDerivatives(c.component, d.vr, d.n, d.order, d.ptr) > 1:
                return False
        if c.doStep(c.component, t, h, nsp) > 1 or c.getReal(c.component, q.out_vr, q.n_out, q.out_ptr) > 1 or \
                any(tc.get(c.component, sig) > 1 for tc in q.typed_out):
            return False
    return True
