"""What the master prepares once and runs every step: the layout of all values in one
array (`Layout`), each FMU's calls with their value references and pointers (`FMUPlan`,
`DerivativePlan`, `TypedCalls`), and the stepping loop over the plans (`stepping_loop`).
The master builds them from the FMUs and connections (wiring.py) and owns time, hooks and
snapshots (master.py).

Every value lives in the float64 array `signals`, whatever its FMI type: Integer,
Enumeration and Boolean values exactly (int32 and 0/1 are exact doubles), a String as its
position in the master's `StringTable` (so that connecting, recording and snapshots treat
all types alike), a Binary (FMI 3.0) likewise as the position of its bytes there.  Real values go through the batched fmi2GetReal / fmi2SetReal of the
plans; the other types through one `TypedCalls` per fmi2Get/fmi2Set family and FMU.
"""
from __future__ import annotations

import ctypes
from dataclasses import dataclass, field
from typing import Callable, Mapping, Sequence

import numpy as np

from .fmu import FMU
from .raw_calls import RawCalls

#: which output type can feed which input type: the same type (an Enumeration only from
#: one with the same items), or an exact widening into a Real or an Integer input
COMPATIBLE = {("Real", "Real"), ("Integer", "Integer"), ("Enumeration", "Enumeration"), ("Boolean", "Boolean"),
              ("String", "String"), ("Binary", "Binary"), ("Integer", "Real"), ("Enumeration", "Real"), ("Boolean", "Real"),
              ("Enumeration", "Integer")}

GAUSS_SEIDEL = "gauss-seidel"
JACOBI = "jacobi"
SCHEMES = (GAUSS_SEIDEL, JACOBI)


class MasterError(ValueError):
    """The system is set up wrongly (unknown variable, bad step, bad connection)."""


class StepFailed(Exception):
    """Raised inside the kernel: which step and which call failed."""

    def __init__(self, k: int, fmu_index: int, what: str, status: int):
        super().__init__(k, fmu_index, what, status)
        self.k, self.fmu_index, self.what, self.status = k, fmu_index, what, status


@dataclass(frozen=True)
class Connection:
    """`source` output feeds `target` input; both written "instance.variable"."""

    source: str
    target: str

    def split(self) -> tuple[tuple[str, str], tuple[str, str]]:
        return split_ref(self.source), split_ref(self.target)


def split_ref(ref: str) -> tuple[str, str]:
    if not isinstance(ref, str) or "." not in ref:
        raise MasterError(f"'{ref}': expected 'instance.variable'")
    inst, var = ref.split(".", 1)
    return inst, var


# ---------------------------------------------------------------------- layout and plans

@dataclass(frozen=True, eq=False)
class Layout:
    """Where every value lives in `Master.signals` (per-FMU tuples are in stepping order)."""

    names: tuple[str, ...]  # the FMU instances, in stepping order
    size: int  # len(signals)
    signal_index: Mapping[str, int]  # "instance.variable" -> position in signals (read-only)
    output_names: tuple[tuple[str, ...], ...]  # per FMU: outputs read after each step, in block order
    output_offsets: tuple[int, ...]  # per FMU: position of its output block
    external_names: tuple[tuple[str, ...], ...]  # per FMU: inputs no connection feeds
    external_offsets: tuple[int, ...]  # per FMU: position of its external inputs
    connected_inputs: tuple[tuple[tuple[int, str, str], ...], ...]  # per FMU: (source FMU, output, input)
    alias_of: Mapping[int, int]  # FMU -> the FMU at the end of whose output block its inputs are read in place
    types: Mapping[str, str] = field(default_factory=dict)  # "instance.variable" -> its FMI type
    typed_outputs: tuple[tuple[str, ...], ...] = ()  # per FMU: non-Real outputs read after each step
    typed_external: tuple[tuple[str, ...], ...] = ()  # per FMU: non-Real inputs no connection feeds
    typed_inputs: tuple[tuple[tuple[str, int], ...], ...] = ()  # per FMU: (non-Real input, position it is set from)

    def describe(self) -> str:
        """One line per position in `signals`: what is stored there and who reads it."""
        feeds: dict[int, list[str]] = {}
        for i, conns in enumerate(self.connected_inputs):
            for s, sv, tv in conns:
                feeds.setdefault(self.signal_index[f"{self.names[s]}.{sv}"], []).append(f"{self.names[i]}.{tv}")
        rows = []
        for ref, pos in sorted(self.signal_index.items(), key=lambda kv: kv[1]):
            inst = ref.split(".", 1)[0]
            i = self.names.index(inst)
            o = self.output_offsets[i]
            var = ref.split(".", 1)[1]
            kind = "output" if o <= pos < o + len(self.output_names[i]) or \
                (self.typed_outputs and var in self.typed_outputs[i]) else "external input"
            if self.types.get(ref, "Real") != "Real":
                kind += f", {self.types[ref]}"
            to = f" -> {', '.join(feeds[pos])}" if pos in feeds else ""
            rows.append(f"{pos:4d}  {ref}  ({kind}){to}")
        return "\n".join(rows)


@dataclass(frozen=True, eq=False)
class DerivativePlan:
    """One fmi2SetRealInputDerivatives for an FMU's external inputs, orders 1 and 2 in one call."""

    names: tuple[str, ...]  # the external inputs; `vr` holds each twice (order 1, then order 2)
    vr: ctypes.Array = field(repr=False)  # c_uint * n
    n: int  # 2 * len(names)
    order: ctypes.Array = field(repr=False)  # c_int * n: 1, ..., 1, 2, ..., 2
    values: np.ndarray  # n doubles, the first derivatives then the second (InputPort.set writes them)
    ptr: ctypes._Pointer = field(repr=False)  # double * to `values`


@dataclass(frozen=True, eq=False)
class FMUPlan:
    """An FMU's calls in one communication step, prepared once: value references, counts
    and pointers into `signals` (or into its gather buffer)."""

    index: int  # position in the stepping order
    name: str
    fmu: FMU = field(repr=False)
    calls: RawCalls = field(repr=False)  # the FMU's raw entry points (`fmu.fmi2`)
    out_names: tuple[str, ...]  # fmi2GetReal after each step: these outputs ...
    out_vr: ctypes.Array = field(repr=False)  # ... their value references (c_uint * n_out) ...
    n_out: int
    out_ptr: ctypes._Pointer = field(repr=False)  # ... into signals[out_offset:out_offset + n_out]
    out_offset: int
    in_names: tuple[str, ...]  # fmi2SetReal: the connected inputs first, then the external ones
    in_vr: ctypes.Array = field(repr=False)  # c_uint * n_in
    n_in: int
    in_ptr: ctypes._Pointer = field(repr=False)  # to signals[in_offset:in_offset + n_in] or to gather_buf
    in_offset: int | None  # None: the inputs are gathered
    connected: bool  # any connected input: set every step (otherwise only when an external input changed)
    gather: np.ndarray | None  # positions in signals copied into gather_buf before each set (None: in place)
    gather_buf: np.ndarray  # len(gather) doubles (empty without a gather)
    der: DerivativePlan | None  # input derivatives (None: the FMU does not interpolate, or they are off)
    typed_out: tuple["TypedCalls", ...] = ()  # after fmi2GetReal: the non-Real outputs
    typed_in: tuple["TypedCalls", ...] = ()  # the non-Real inputs (connected and external)
    typed_in_connected: bool = False  # some are connected: set every step (otherwise when an input changed)


class StringTable:
    """Every String value the master has met, each once: in `signals` a String is its
    position here (code 0 is the empty string)."""

    def __init__(self):
        self.texts: list[str] = [""]
        self.encoded: list[bytes] = [b""]
        self._codes: dict[bytes, int] = {b"": 0}

    def code(self, raw: bytes | str) -> int:
        """The code of a value (UTF-8 bytes as an FMU gives them, or text), added if new."""
        if isinstance(raw, str):
            raw = raw.encode()
        c = self._codes.get(raw)
        if c is None:
            c = self._codes[raw] = len(self.encoded)
            self.encoded.append(raw)
            self.texts.append(raw.decode(errors="replace"))
        return c

    def text(self, code: float) -> str:
        return self.texts[int(code)]


@dataclass(frozen=True, eq=False)
class TypedCalls:
    """One batched fmi2Get<access> or fmi2Set<access> of an FMU's non-Real variables,
    between their values in `signals` (at `positions`) and a ctypes buffer."""

    access: str  # Integer (also Enumeration), Boolean, String or Binary: the fmi2Get/fmi2Set family
    names: tuple[str, ...]
    vr: ctypes.Array = field(repr=False)
    n: int
    values: ctypes.Array = field(repr=False)  # c_int * n, c_char_p * n for Strings, a list of bytes for Binaries
    positions: np.ndarray  # where in signals each value is read from (set) or written to (get)
    fn: Callable[..., int] = field(repr=False)  # the raw fmi2Get<access> / fmi2Set<access>
    strings: StringTable | None = field(default=None, repr=False)  # Strings and Binaries only
    view: np.ndarray | None = field(default=None, repr=False)  # numpy view of `values` (not for Strings, Binaries)

    @classmethod
    def make(cls, fmu: FMU, access: str, names: Sequence[str], positions: Sequence[int], setting: bool,
             strings: StringTable) -> "TypedCalls":
        n = len(names)
        texts = access in ("String", "Binary")
        values = [b""] * n if access == "Binary" else ((ctypes.c_char_p if texts else ctypes.c_int) * n)()
        typed_call = getattr(fmu, "typed_call", None)  # an FMI 3.0 FMU's (fmu3.py), with fmi2's signature
        fn = typed_call(access, setting) if typed_call is not None else \
            getattr(fmu._slave.dll, f"fmi2{'Set' if setting else 'Get'}{access}")
        return cls(access, tuple(names), c_array([fmu.variable(v).vr for v in names]), n, values,
                   np.array(positions, dtype=np.intp), fn, strings if texts else None,
                   None if texts else np.ctypeslib.as_array(values))

    def get(self, component, signals: np.ndarray) -> int:
        """fmi2Get<access> into the buffer, then into signals; returns the fmi2Status."""
        st = self.fn(component, self.vr, self.n, self.values)
        if st <= 1:
            if self.strings is None:
                signals[self.positions] = self.view
            else:
                code = self.strings.code
                signals[self.positions] = [code(x or b"") for x in self.values]
        return st

    def set(self, component, signals: np.ndarray) -> int:
        """The values from signals into the buffer, then fmi2Set<access>; returns the fmi2Status."""
        if self.strings is None:
            self.view[:] = signals[self.positions]
        else:
            enc = self.strings.encoded
            for k, pos in enumerate(self.positions):
                self.values[k] = enc[int(signals[pos])]
        return self.fn(component, self.vr, self.n, self.values)


def c_array(values: Sequence[int], ctype=ctypes.c_uint) -> ctypes.Array:
    return (ctype * len(values))(*values)


def article(word: str) -> str:
    """'an input', 'an output', 'a parameter'."""
    return f"{'an' if word[:1] in 'aeiou' else 'a'} {word}"


# ---------------------------------------------------------------------- the kernel

def stepping_loop(plans: Sequence[FMUPlan], scheme: str, signals: np.ndarray, der_active: list[bool],
                   progress: list[int]) -> Callable:
    """The stepping loop over the plans: kernel(k0, n, t0, h, rec, no_set_prior) -> n.

    Step k (0 <= k < n) goes from t = t0 + (k0 + k) * h; `rec`, if not None, receives
    `signals` after each step; a failed call raises StepFailed; any exception leaves in
    progress[0] how many steps were complete (the try costs nothing while nothing is
    raised).  der_active[i]: FMU i's input derivatives are passed before each step.
    """
    take = np.take
    # one entry per FMU and phase, read from its plan once: Gauss-Seidel sets, steps and
    # reads each FMU in turn; Jacobi sets them all first, then steps and reads each (an
    # FMU's step sees only the inputs set before it, so that is "step all, read all")
    entries = []
    for phase in (("set", "step"),) if scheme != JACOBI else (("set",), ("step",)):
        for p in plans:
            setting, stepping = "set" in phase, "step" in phase
            entries.append((p.index, p.calls.component, p.calls.setReal, p.calls.setRealInputDerivatives,
                            setting and p.connected, p.gather, p.gather_buf, p.in_vr, p.n_in, p.in_ptr,
                            p.der if setting else None, stepping, p.calls.doStep, p.calls.getReal,
                            p.out_vr, p.n_out, p.out_ptr,
                            p.typed_in if setting and p.typed_in_connected else (),
                            p.typed_out if stepping else ()))

    def kernel(k0, n, t0, h, rec, no_set_prior):
        k = 0
        try:
            for k in range(n):
                t = t0 + (k0 + k) * h
                for i, c, set_real, set_der, set_inputs, gather, gbuf, in_vr, n_in, in_ptr, der, stepping, \
                        do_step, get_real, out_vr, n_out, out_ptr, typed_in, typed_out in entries:
                    if set_inputs:
                        if gather is not None:
                            take(signals, gather, out=gbuf)
                        st = set_real(c, in_vr, n_in, in_ptr)
                        if st > 1:
                            raise StepFailed(k, i, "fmi2SetReal", st)
                    if typed_in:  # (a test, not an empty loop: cheaper for FMUs with Real variables only)
                        for tc in typed_in:
                            st = tc.set(c, signals)
                            if st > 1:
                                raise StepFailed(k, i, f"fmi2Set{tc.access}", st)
                    if der is not None and der_active[i]:
                        st = set_der(c, der.vr, der.n, der.order, der.ptr)
                        if st > 1:
                            raise StepFailed(k, i, "fmi2SetRealInputDerivatives", st)
                    if stepping:
                        st = do_step(c, t, h, no_set_prior)
                        if st > 1:
                            raise StepFailed(k, i, "fmi2DoStep", st)
                        st = get_real(c, out_vr, n_out, out_ptr)
                        if st > 1:
                            raise StepFailed(k, i, "fmi2GetReal", st)
                        if typed_out:
                            for tc in typed_out:
                                st = tc.get(c, signals)
                                if st > 1:
                                    raise StepFailed(k, i, f"fmi2Get{tc.access}", st)
                if rec is not None:
                    rec[k] = signals
        except BaseException:
            progress[0] = k
            raise
        return n

    return kernel
