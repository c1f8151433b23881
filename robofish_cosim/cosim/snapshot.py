"""A snapshot of a master's whole system at one communication point (`Snapshot`): every
FMU's state (fmi2GetFMUstate), the step counter and the signal values, for
`Master.restore`; the FMU states are freed once, by `free()`, at collection, or when the
master closes.
"""
from __future__ import annotations

import weakref

from .fmu import FMU
from .plan import MasterError


def _free_states(fmus: list[FMU], states: list) -> None:
    for f, s in zip(fmus, states):
        f.free_state(s)  # a no-op for an FMU closed since (closing freed its states)


class Snapshot:
    """The whole system at one communication point: FMU states, step counter, signals.

    `free()` releases the FMU states; a snapshot nobody frees releases them when it is
    collected, and closing the master releases the states of every snapshot still held.
    """

    def __init__(self, master: "Master"):
        stateless = [f"{n} ({f.path.name})" for n, f in zip(master.names, master.fmus)
                     if not f.capabilities["canGetAndSetFMUstate"]]
        if stateless:
            raise MasterError(f"a snapshot needs every FMU's state, but {', '.join(stateless)} "
                              f"declare{'s' if len(stateless) == 1 else ''} canGetAndSetFMUstate = false")
        self._master = master
        self.step_index = master.step_index
        self.time = master.time
        self.step_size, self.origin, self.stepped_with = master.step_size, master._origin, master._stepped_with
        self.signals = master.signals.copy()
        self.ders = [p.der.values.copy() if p.der is not None else None for p in master.plans]
        self.input_buffers = [p.gather_buf.copy() for p in master.plans]
        self.states = []
        try:
            for f in master.fmus:
                self.states.append(f.get_state())
        except BaseException:
            _free_states(master.fmus, self.states)
            raise
        self._finalizer = weakref.finalize(self, _free_states, list(master.fmus), list(self.states))
        master._live_snapshots.add(self)

    @property
    def freed(self) -> bool:
        return not self._finalizer.alive

    def free(self) -> None:
        """Release the FMU states (also done when the master closes, or when the
        snapshot is collected).  Twice is harmless."""
        self._finalizer()
        self._master._live_snapshots.discard(self)

    def put_back(self) -> None:
        """Every FMU's state, the step counter, the step size's origin, the signals and
        the input buffers back as they were (`Master.restore` checks first and then
        reschedules its hooks)."""
        m = self._master
        for f, s in zip(m.fmus, self.states):
            f.set_state(s, self.time)
        m.step_index = self.step_index
        m._step_size, m._origin, m._stepped_with = self.step_size, self.origin, self.stepped_with
        m.signals[:] = self.signals
        for p, sd, sb in zip(m.plans, self.ders, self.input_buffers):
            if p.der is not None:
                p.der.values[:] = sd
            p.gather_buf[:] = sb
        m._dirty[:] = [True] * len(m.fmus)
        m._der_active[:] = [p.der is not None and bool(p.der.values.any()) for p in m.plans]
