"""A master's values by name, "instance.variable" (`SignalAccess`, a base of `Master`): their
positions in `signals`, each FMI type decoded and encoded as held there (plan.py), and
external inputs written between steps (`set_inputs`, `InputPort`).
"""
from __future__ import annotations

from typing import Iterable, Mapping, Sequence

import numpy as np

from .plan import MasterError, article, split_ref
from .variables import coerce


class InputPort:
    """External inputs of one FMU, written between steps by the user, hooks or disturbances.

    `values` is a read-only numpy view of the current values (where they are contiguous
    in `signals`); write them with `set`, so the master knows they changed.
    """

    def __init__(self, master: "Master", fmu_index: int, names: list[str], idx: np.ndarray,
                 der_idx: np.ndarray | None):
        self.names = names
        self._master = master
        self._fmu = fmu_index
        self._idx = idx
        contiguous = len(idx) > 0 and np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx)))
        self.values = master.signals[idx[0]:idx[0] + len(idx)] if contiguous else None
        if self.values is not None:
            self.values.flags.writeable = False
        self._der_idx = der_idx

    def set(self, values, der1=None, der2=None) -> None:
        """Input values (and their first and second time derivatives, for FMUs that
        interpolate inputs; None leaves them as they are; without input derivatives
        they are ignored and the inputs held constant over a step)."""
        m = self._master
        m.signals[self._idx] = values
        der = m.plans[self._fmu].der
        if der is not None:
            if der1 is not None:
                der.values[self._der_idx] = der1
            if der2 is not None:
                der.values[self._der_idx + len(der.names)] = der2
        m._dirty[self._fmu] = True


class SignalAccess:
    """Reading and writing the values of a `Master` by name (from its `layout`, `signals`,
    `strings`, `plans` and `_var`)."""

    def index(self, ref: str) -> int:
        """Position of "instance.variable" (an output read each step or an external input) in `signals`."""
        try:
            return self.layout.signal_index[ref]
        except KeyError:
            inst, var = split_ref(ref)
            if inst in self._pos:
                self._var(inst, var, self.fmus[self._pos[inst]].variable(var).causality)
            raise MasterError(f"'{ref}' is neither an output read by the master nor an external input") from None

    def indices(self, refs: Iterable[str]) -> np.ndarray:
        return np.array([self.index(r) for r in refs], dtype=np.intp)

    @property
    def types(self) -> Mapping[str, str]:
        """The FMI type of each "instance.variable" in `signals` (Real, Integer, Enumeration, Boolean, String,
        Binary; an FMI 3.0 Float64 is a Real, an Int32 an Integer)."""
        return self.layout.types

    def value(self, ref: str):
        """The value of "instance.variable" now, as the Python value of its type."""
        return self.decode(ref, self.signals[self.index(ref)])

    def decode(self, ref: str, values):
        """Values of `ref` as held in `signals` (a number, or a column of recorded rows) as
        its type: float, int, bool, str or bytes (a column: a numpy array of float64, int64,
        bool, or str or bytes objects)."""
        t = self.types.get(ref) or self.fmus[self._pos[split_ref(ref)[0]]].variable(split_ref(ref)[1]).type
        a = np.asarray(values)
        if t == "Real":
            out = a.astype(float)
        elif t == "Boolean":
            out = a != 0
        elif t == "String":
            out = np.array([self.strings.text(x) for x in a.ravel()], dtype=object).reshape(a.shape)
        elif t == "Binary":
            out = np.array([self.strings.encoded[int(x)] for x in a.ravel()], dtype=object).reshape(a.shape)
        else:
            out = a.astype(np.int64)
        return out.item() if out.ndim == 0 else out

    def _encode(self, ref: str, value) -> float:
        """`value` checked against the type of `ref` (ValueError naming it) as held in `signals`."""
        inst, var = split_ref(ref)
        v = self.fmus[self._pos[inst]].variable(var)
        x = coerce(v, value, f"'{inst}.")
        return float(self.strings.code(x)) if v.type in ("String", "Binary") else float(x)

    def set_inputs(self, values: Mapping[str, object]) -> None:
        """Set external inputs of any type by "instance.variable" (between steps; each value
        checked against its variable's type, MasterError naming it)."""
        for ref, value in values.items():
            inst, var = split_ref(ref)
            i = self._pos.get(inst)
            lo = self.layout
            if i is None or (var not in lo.external_names[i] and var not in lo.typed_external[i]):
                self._var(inst, var, "input")
                raise MasterError(f"'{ref}' is connected: only external inputs can be set")
            try:
                self.signals[lo.signal_index[ref]] = self._encode(ref, value)
            except ValueError as e:
                raise MasterError(str(e)) from None
            self._dirty[i] = True

    def input_port(self, fmu: str, names: Sequence[str]) -> InputPort:
        """Handle on external inputs of `fmu` for fast writes between steps."""
        i = self._pos[fmu] if fmu in self._pos else self._var(fmu, names[0], "input")
        ext = self.layout.external_names[i]
        for n in names:
            if n in self.layout.typed_external[i]:
                raise MasterError(f"'{fmu}.{n}' is {article(self.fmus[i].variables[n].type)}: an InputPort "
                                  f"writes Real inputs; set it with Master.set_inputs")
            if n not in ext:
                self._var(fmu, n, "input")
                raise MasterError(f"'{fmu}.{n}' is connected: only external inputs can be set")
        idx = np.array([self.layout.signal_index[f"{fmu}.{n}"] for n in names], dtype=np.intp)
        der_idx = np.array([ext.index(n) for n in names], dtype=np.intp) if self.plans[i].der is not None else None
        return InputPort(self, i, list(names), idx, der_idx)
