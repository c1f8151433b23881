"""Which constraints of the search space (task/objective.py `feasible`: every value in
[0, 60] deg, amplitudes non-decreasing) an optimum sits on, and why each one binds."""
from __future__ import annotations

from typing import Sequence

from ...task.paper import MAX_DEG

#: An amplitude at least this close to the 60 deg bound counts as on the bound.
BOUND_TOLERANCE_DEG = 0.5


def on_bound(amplitudes_deg: Sequence[float]) -> int:
    """How many amplitudes are on the 60 deg bound (within `BOUND_TOLERANCE_DEG`)."""
    return int(sum(a >= MAX_DEG - BOUND_TOLERANCE_DEG for a in amplitudes_deg))



def active_constraints(amplitudes_deg: Sequence[float], phase_lags_deg: Sequence[float]) -> list[str]:
    """The constraints of the search space (task/objective.py `feasible`: every value in
    [0, 60] deg, amplitudes non-decreasing) that a parameter set sits on, within
    `BOUND_TOLERANCE_DEG`: "A4 = 60", "lag 1 = 0", "A2 = A3", ..."""
    tol, out = BOUND_TOLERANCE_DEG, []
    for label, values in (("A", amplitudes_deg), ("lag ", phase_lags_deg)):
        for i, v in enumerate(values, 1):
            if v >= MAX_DEG - tol:
                out.append(f"{label}{i} = {MAX_DEG:g}")
            elif v <= tol:
                out.append(f"{label}{i} = 0")
    for i in range(1, len(amplitudes_deg)):
        a, b = amplitudes_deg[i - 1], amplitudes_deg[i]
        if abs(b - a) <= tol and tol < a < MAX_DEG - tol:
            out.append(f"A{i} = A{i + 1}")
    return out


def bound_reasons(amplitudes_deg: Sequence[float], phase_lags_deg: Sequence[float]) -> list[str]:
    """`active_constraints` of a parameter set, each with its reason: the 60 deg bound is the
    paper's prior knowledge on the joints' travel (a mechanical bound), 0 the lower end of
    the search space, A_i = A_i+1 the non-decreasing amplitudes."""
    out = []
    for c in active_constraints(amplitudes_deg, phase_lags_deg):
        left, _, right = c.partition(" = ")
        if right.startswith("A"):
            out.append(f"{c}: amplitudes {left[1:]} and {right[1:]} equal, on the prior knowledge's non-decreasing "
                       "amplitudes (head to tail)")
            continue
        kind = "upper (mechanical, the prior knowledge's [0, 60] deg)" if right == f"{MAX_DEG:g}" else "lower"
        if left.startswith("lag "):
            out.append(f"{c}: phase lag {left[4:]} on its {right} deg {kind} bound")
        else:
            i = int(left[1:])
            joint = ("head", "second", "third", "tail")[i - 1] if i <= 4 else str(i)
            out.append(f"{c}: {joint} joint's amplitude on its {right} deg {kind} bound")
    return out
