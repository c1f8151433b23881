"""A fixed-step co-simulation master over FMI 2.0 co-simulation FMUs and connections.

The master owns time.  A communication step from t to t + h

* Gauss-Seidel (default): for each FMU in `order`: set its inputs from the latest values
  (FMUs earlier in the order are already at t + h), pass input derivatives, doStep, read
  its outputs;
* Jacobi: set every FMU's inputs from the values at t, then step all, then read all.

All values live in one numpy array, `signals`, laid out by a `Layout`: every FMU's
outputs (one contiguous block per FMU, the target of one batched fmi2GetReal) and every
external input (inputs fed by the user, hooks and disturbances rather than by a
connection).  An FMU's inputs are set with one batched fmi2SetReal.  Where an FMU takes
all its connected inputs from one other FMU, the layout puts them at the end of that
FMU's output block, followed by the FMU's external inputs, so that its fmi2SetReal reads
straight from `signals` with no copy; otherwise they are gathered into a preallocated
buffer with one `np.take`.  FMUs whose inputs are all external are set only when an
input changed.  Each FMU's calls, their value references and pointers, are prepared
once in an `FMUPlan`.

The stepping loop (the "kernel", a plain Python loop over the plans) runs uninterrupted
up to the next step at which a hook is due.  Hooks (`add_hook(fn, every=n)`) run between
steps; with none, the kernel runs all the steps in one call.  (A loop generated as
Python source for the given FMUs, with every call spelled out, was 1-3 % faster: not
worth the generation, see BENCHMARKS.md; bench/cosim.py keeps it for the comparison.)

Snapshots hold every FMU's state (fmi2GetFMUstate), the master's step counter and the
signal values; `restore` rolls the whole system back to one.  While a snapshot is alive
(not freed), doStep passes noSetFMUStatePriorToCurrentPoint = fmi2False, since the
master may still set an FMU back to it; with none, fmi2True.  A snapshot of a system
with an FMU that declares canGetAndSetFMUstate = false is refused (MasterError naming it).

Variables of every FMI type can be connected (where the types are compatible, `plan.COMPATIBLE`),
set (`set_inputs`), recorded and read (`value`, `decode`); plan.py says how they are held.

An fmi2Discard from an FMU's doStep ends the run cleanly, as fmpy's simulate_fmu stops:
`step` returns after the last complete communication step (the discarded one too, where
the FMU's fmi2LastSuccessfulTime says it computed it whole) with `end` (a `RunEnd`: which
FMU, the time, its fmi2Terminated and fmi2LastSuccessfulTime) and the rows recorded so
far; stepping on needs a `restore` or `reset`.  Any other failure raises FMUError.
"""
from __future__ import annotations

import ctypes
import weakref
from dataclasses import dataclass
from types import MappingProxyType
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np

from .fmu import FMU
from .fmu_errors import FMI2_DISCARD, FMI2_STATUS, FMUError
from .fmu_log import claim_logger
from .variables import coerce
from .plan import (COMPATIBLE, GAUSS_SEIDEL, JACOBI, SCHEMES, Connection, DerivativePlan, FMUPlan,  # noqa: F401
                   Layout, MasterError, StringTable, TypedCalls, article, c_array, split_ref, StepFailed,
                   stepping_loop)

_DOUBLE_P = ctypes.POINTER(ctypes.c_double)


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


def _items_text(v) -> str:
    return f" with items {list(v.items)}" if v.type == "Enumeration" and v.items else ""


def _free_states(fmus: list[FMU], states: list) -> None:
    for f, s in zip(fmus, states):
        f.free_state(s)  # a no-op for an FMU closed since (closing freed its states)


class Snapshot:
    """The whole system at one communication point: FMU states, step counter, signals.

    `free()` releases the FMU states; a snapshot nobody frees releases them when it is
    collected, and closing the master releases the states of every snapshot still held.
    """

    def __init__(self, master: "Master"):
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


@dataclass
class _Hook:
    """Called after step `first` and then every `every` steps (every = 0: only once)."""
    fn: Callable[["Master"], None]
    every: int
    first: int
    next_step: int = 0

    def schedule(self, step_index: int) -> None:
        """Next firing strictly after `step_index` (also after a restore to an earlier step)."""
        if step_index < self.first:
            self.next_step = self.first
        elif self.every == 0:
            self.next_step = 1 << 62
        else:
            self.next_step = self.first + ((step_index - self.first) // self.every + 1) * self.every


class Master:
    """Fixed-step master over `fmus` (instance name -> FMU, in stepping order).

    Args:
        fmus: the FMU instances by name; the order is the Gauss-Seidel order unless
            `order` says otherwise.
        connections: `Connection`s or (source, target) pairs, "instance.variable".
        step: the communication step h (s); each FMU's `dt` parameter (its internal
            step), where it has one, must divide it.
        scheme: "gauss-seidel" or "jacobi".
        order: stepping order for Gauss-Seidel (instance names).
        input_derivatives: pass the derivatives of external inputs with
            fmi2SetRealInputDerivatives to FMUs that declare canInterpolateInputs
            (False holds inputs constant over a step).
        outputs: per FMU, the outputs read after each step (default: every output, of any type).
        parameters: per FMU, parameter (and start) values set before initialization;
            used for the step check and by `initialize`.

    Attributes: `layout` (a `Layout`: where each value lives in `signals`), `plans` (one
    `FMUPlan` per FMU, in stepping order), `signal_index` ("instance.variable" -> position
    in `signals`, read-only).
    """

    def __init__(self, fmus: Mapping[str, FMU], connections: Iterable[Connection | tuple[str, str]],
                 step: float, scheme: str = GAUSS_SEIDEL, order: Sequence[str] | None = None,
                 input_derivatives: bool = True, outputs: Mapping[str, Sequence[str]] | None = None,
                 parameters: Mapping[str, Mapping[str, float]] | None = None, start_time: float = 0.0):
        if scheme not in SCHEMES:
            raise MasterError(f"scheme = '{scheme}': expected one of {list(SCHEMES)}")
        names = list(order) if order is not None else list(fmus)
        if sorted(names) != sorted(fmus):
            raise MasterError(f"order {names} must name each FMU once: {sorted(fmus)}")
        self.names = names
        self.fmus = [fmus[n] for n in names]
        self._pos = {n: i for i, n in enumerate(names)}
        self.scheme = scheme
        self.start_time = float(start_time)
        #: the communication point the current step size counts from: (time, step index)
        self._origin = (self.start_time, 0)
        #: the step the FMUs were last stepped with since initialization (None: not yet)
        self._stepped_with: float | None = None
        self.step_size = step
        self.input_derivatives = bool(input_derivatives)
        self.parameters = {n: dict((parameters or {}).get(n, {})) for n in names}
        unknown = set(parameters or {}) - set(names)
        if unknown:
            raise MasterError(f"parameters for unknown FMU(s) {sorted(unknown)}: expected {names}")
        self.step_index = 0
        self.closed = False
        self._hooks: list[_Hook] = []
        self._check_step()
        conns = self._connections(list(connections))
        self.layout = self._layout(conns, outputs)
        self.signals = np.zeros(self.layout.size)
        #: String values seen, each held in `signals` as its code here
        self.strings = StringTable()
        #: why the last run of steps ended early (an FMU's fmi2Discard), None if it did not
        self.end: RunEnd | None = None
        self.plans: tuple[FMUPlan, ...] = tuple(self._plan(i) for i in range(len(self.fmus)))
        self._dirty = [True] * len(self.fmus)
        self._der_active = [False] * len(self.fmus)
        self._live_snapshots: weakref.WeakSet[Snapshot] = weakref.WeakSet()
        self._progress = [0]
        self._kernel: Callable = stepping_loop(self.plans, self.scheme, self.signals, self._der_active, self._progress)
        self._inconsistent = ""
        self.initialized = False

    @property
    def step_size(self) -> float:
        """The communication step (s).  It may change between steps where every FMU
        declares canHandleVariableCommunicationStepSize; after the FMUs have been stepped
        with one step, another is refused (MasterError naming each FMU that does not and
        both steps) until `reset`.  Steps count on from the point of the change."""
        return self._step_size

    @step_size.setter
    def step_size(self, step: float) -> None:
        if isinstance(step, bool) or not (isinstance(step, (int, float)) and np.isfinite(step) and step > 0):
            raise MasterError(f"communication step = {step!r}: expected a number > 0 (s)")
        step = float(step)
        last = self._stepped_with
        if last is not None and step != last:
            fixed = [f"{n} ({f.path.name})" for n, f in zip(self.names, self.fmus)
                     if not f.capabilities["canHandleVariableCommunicationStepSize"]]
            if fixed:
                raise MasterError(f"communication step {step:.9g} s after {last:.9g} s, but {', '.join(fixed)} "
                                  f"declare{'s' if len(fixed) == 1 else ''} canHandleVariableCommunicationStepSize"
                                  f" = false (every step must be {last:.9g} s until reset)")
        if hasattr(self, "_step_size"):
            self._origin = (self.time, self.step_index)
        self._step_size = step

    @property
    def signal_index(self) -> Mapping[str, int]:
        """Position in `signals` of each "instance.variable" (read-only); see also `index`."""
        return self.layout.signal_index

    # ------------------------------------------------------------------ set-up

    def _check_step(self) -> None:
        """An FMU's internal step `dt` must be positive; the communication step need not be a
        multiple of it (the project's FMUs end a step that is not in a shorter internal step,
        FMI's canHandleVariableCommunicationStepSize; tests/test_variable_step.py)."""
        for name, f in zip(self.names, self.fmus):
            if "dt" not in f.variables:
                continue
            dt = float(self.parameters[name].get("dt", f.variables["dt"].start or 0.0))
            if not dt > 0:
                raise MasterError(f"{name}: internal step dt = {dt!r}: expected > 0 s")

    def _var(self, inst: str, var: str, causality: str):
        if inst not in self._pos:
            raise MasterError(f"'{inst}.{var}': no FMU named '{inst}' (have {self.names})")
        f = self.fmus[self._pos[inst]]
        try:
            v = f.variable(var)
        except KeyError as e:
            raise MasterError(f"'{inst}.{var}': {e.args[0]}") from None
        if v.causality != causality:
            raise MasterError(f"'{inst}.{var}' is {article(v.causality)}, expected {article(causality)}")
        return v

    def _connections(self, connections: list) -> list[tuple[int, str, int, str]]:
        """Check the connections; (source FMU, output, target FMU, input) each."""
        conns: list[tuple[int, str, int, str]] = []
        seen_targets: dict[tuple[int, str], str] = {}
        for c in connections:
            c = c if isinstance(c, Connection) else Connection(*c)
            (si, sv), (ti, tv) = c.split()
            src, tgt = self._var(si, sv, "output"), self._var(ti, tv, "input")
            if (src.type, tgt.type) not in COMPATIBLE or (src.type == tgt.type == "Enumeration"
                                                          and src.items != tgt.items):
                fits = sorted(a for a, b in COMPATIBLE if b == tgt.type)
                raise MasterError(f"'{c.source}' ({src.type}{_items_text(src)}) cannot feed '{c.target}' "
                                  f"({tgt.type}{_items_text(tgt)}): expected an output of type "
                                  f"{' or '.join(fits)}"
                                  + (" with the same items" if tgt.type == "Enumeration" else ""))
            key = (self._pos[ti], tv)
            if key in seen_targets:
                raise MasterError(f"'{c.target}' is fed twice ({seen_targets[key]} and {c.source})")
            seen_targets[key] = c.source
            conns.append((self._pos[si], sv, self._pos[ti], tv))
        self.connections = [Connection(f"{self.names[a]}.{b}", f"{self.names[c]}.{d}") for a, b, c, d in conns]
        return conns

    def _layout(self, conns: list[tuple[int, str, int, str]],
                outputs: Mapping[str, Sequence[str]] | None) -> Layout:
        n_fmu = len(self.fmus)
        typ = lambda i, v: self.fmus[i].variables[v].type  # noqa: E731
        # outputs read after each step: Real ones by fmi2GetReal (out_names), the others typed
        out_names: list[list[str]] = []
        typed_out: list[list[str]] = []
        for i, (name, f) in enumerate(zip(self.names, self.fmus)):
            wanted = list((outputs or {}).get(name, [n for n, v in f.variables.items() if v.causality == "output"]))
            for v in wanted:
                self._var(name, v, "output")
            for si, sv, _, _ in conns:
                if si == i and sv not in wanted:
                    wanted.append(sv)
            out_names.append([v for v in wanted if typ(i, v) == "Real"])
            typed_out.append([v for v in wanted if typ(i, v) != "Real"])
        # connected and external inputs; Real inputs are set by fmi2SetReal (conn_in, ext_in)
        conn_in: list[list[tuple[int, str, str]]] = [[] for _ in range(n_fmu)]  # (src fmu, src var, tgt var)
        typed_conn: list[list[tuple[int, str, str]]] = [[] for _ in range(n_fmu)]
        for si, sv, ti, tv in conns:
            (conn_in if typ(ti, tv) == "Real" else typed_conn)[ti].append((si, sv, tv))
        ext_in: list[list[str]] = []
        typed_ext: list[list[str]] = []
        for i, f in enumerate(self.fmus):
            connected = {tv for _, _, tv in conn_in[i] + typed_conn[i]}
            free = [n for n, v in f.variables.items() if v.causality == "input" and n not in connected]
            ext_in.append([n for n in free if typ(i, n) == "Real"])
            typed_ext.append([n for n in free if typ(i, n) != "Real"])

        # alias: FMU i reads its connected inputs straight from the end of source s's (Real) block
        alias_of: dict[int, int] = {}
        for i in range(n_fmu):
            srcs = {s for s, _, _ in conn_in[i]}
            vars_ = [sv for _, sv, _ in conn_in[i]]
            real_sources = all(typ(s, sv) == "Real" for s, sv, _ in conn_in[i])
            if len(srcs) == 1 and len(set(vars_)) == len(vars_) and real_sources:
                s = srcs.pop()
                if s != i and s not in alias_of.values():
                    alias_of[i] = s
        for i, s in alias_of.items():  # consumed outputs at the end of s's block, in i's order
            tail = [sv for _, sv, _ in conn_in[i]]
            out_names[s] = [v for v in out_names[s] if v not in tail] + tail

        # positions in `signals`: the Real blocks as before, then the typed values
        offset = 0
        out_off, ext_off = [0] * n_fmu, [-1] * n_fmu
        consumer_of = {s: i for i, s in alias_of.items()}
        for i in range(n_fmu):
            out_off[i] = offset
            offset += len(out_names[i])
            if i in consumer_of:
                c = consumer_of[i]
                ext_off[c] = offset
                offset += len(ext_in[c])
        for i in range(n_fmu):
            if ext_off[i] < 0:
                ext_off[i] = offset
                offset += len(ext_in[i])
        index: dict[str, int] = {}
        for i, name in enumerate(self.names):
            for k, v in enumerate(out_names[i]):
                index[f"{name}.{v}"] = out_off[i] + k
            for k, v in enumerate(ext_in[i]):
                index[f"{name}.{v}"] = ext_off[i] + k
        for i, name in enumerate(self.names):
            for v in typed_out[i] + typed_ext[i]:
                index[f"{name}.{v}"] = offset
                offset += 1
        typed_in = tuple(tuple((tv, index[f"{self.names[s]}.{sv}"]) for s, sv, tv in typed_conn[i])
                         + tuple((v, index[f"{self.names[i]}.{v}"]) for v in typed_ext[i]) for i in range(n_fmu))
        types = {ref: self.fmus[self._pos[ref.split(".", 1)[0]]].variables[ref.split(".", 1)[1]].type for ref in index}
        return Layout(tuple(self.names), offset, MappingProxyType(index), tuple(map(tuple, out_names)),
                      tuple(out_off), tuple(map(tuple, ext_in)), tuple(ext_off),
                      tuple(map(tuple, conn_in)), MappingProxyType(alias_of), MappingProxyType(types),
                      tuple(map(tuple, typed_out)), tuple(map(tuple, typed_ext)), typed_in)

    def _plan(self, i: int) -> FMUPlan:
        """FMU i's calls: value references and pointers into `signals` (which must not move)."""
        lo, f = self.layout, self.fmus[i]
        base = self.signals.ctypes.data
        ptr = lambda off: ctypes.cast(base + 8 * off, _DOUBLE_P)  # noqa: E731
        conn_in, ext_in = lo.connected_inputs[i], lo.external_names[i]
        out_names = lo.output_names[i]
        in_names = tuple(tv for _, _, tv in conn_in) + ext_in
        gather, buf, in_offset = None, np.zeros(0), None
        if i in lo.alias_of:  # the connected inputs are the last len(conn) outputs of the source, then ext
            s = lo.alias_of[i]
            in_offset = lo.output_offsets[s] + len(lo.output_names[s]) - len(conn_in)
        elif conn_in:
            src_idx = [lo.signal_index[f"{self.names[s]}.{sv}"] for s, sv, _ in conn_in]
            ext_off = lo.external_offsets[i]
            gather = np.array(src_idx + list(range(ext_off, ext_off + len(ext_in))), dtype=np.intp)
            buf = np.zeros(len(gather))
        else:
            in_offset = lo.external_offsets[i]
        in_ptr = buf.ctypes.data_as(_DOUBLE_P) if in_offset is None else ptr(in_offset)
        der = None
        if self.input_derivatives and f.can_interpolate_inputs and ext_in:
            vr_ext = [f.variable(v).vr for v in ext_in]
            n = 2 * len(ext_in)
            values = np.zeros(n)
            orders = c_array([1] * len(ext_in) + [2] * len(ext_in), ctypes.c_int)
            der = DerivativePlan(ext_in, c_array(vr_ext + vr_ext), n, orders, values, values.ctypes.data_as(_DOUBLE_P))
        out_off = lo.output_offsets[i]
        out_vr = c_array([f.variable(v).vr for v in out_names])
        in_vr = c_array([f.variable(v).vr for v in in_names])
        typed_out = self._typed_calls(f, [(v, lo.signal_index[f"{self.names[i]}.{v}"]) for v in lo.typed_outputs[i]],
                                      setting=False)
        typed_in = self._typed_calls(f, lo.typed_inputs[i], setting=True)
        typed_connected = len(lo.typed_inputs[i]) > len(lo.typed_external[i])
        return FMUPlan(i, self.names[i], f, f.fmi2,
                       out_names, out_vr, len(out_names), ptr(out_off), out_off,
                       in_names, in_vr, len(in_names), in_ptr, in_offset,
                       bool(conn_in), gather, buf, der, typed_out, typed_in, typed_connected)

    def _typed_calls(self, f: FMU, names_at: Sequence[tuple[str, int]], setting: bool) -> tuple[TypedCalls, ...]:
        """One `TypedCalls` per fmi2Get/fmi2Set family for the (variable, position) pairs."""
        by_access: dict[str, list[tuple[str, int]]] = {}
        for v, pos in names_at:
            by_access.setdefault(f.variables[v].access, []).append((v, pos))
        return tuple(TypedCalls.make(f, access, [v for v, _ in pairs], [p for _, p in pairs], setting, self.strings)
                     for access, pairs in by_access.items())

    # ------------------------------------------------------------------ names and values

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
        """The FMI type of each "instance.variable" in `signals` (Real, Integer, Enumeration, Boolean, String)."""
        return self.layout.types

    def value(self, ref: str):
        """The value of "instance.variable" now, as the Python value of its type."""
        return self.decode(ref, self.signals[self.index(ref)])

    def decode(self, ref: str, values):
        """Values of `ref` as held in `signals` (a number, or a column of recorded rows) as
        its type: float, int, bool or str (a column: a numpy array of float64, int64, bool
        or str objects)."""
        t = self.types.get(ref) or self.fmus[self._pos[split_ref(ref)[0]]].variable(split_ref(ref)[1]).type
        a = np.asarray(values)
        if t == "Real":
            out = a.astype(float)
        elif t == "Boolean":
            out = a != 0
        elif t == "String":
            out = np.array([self.strings.text(x) for x in a.ravel()], dtype=object).reshape(a.shape)
        else:
            out = a.astype(np.int64)
        return out.item() if out.ndim == 0 else out

    def _encode(self, ref: str, value) -> float:
        """`value` checked against the type of `ref` (ValueError naming it) as held in `signals`."""
        inst, var = split_ref(ref)
        v = self.fmus[self._pos[inst]].variable(var)
        x = coerce(v, value, f"'{inst}.")
        return float(self.strings.code(x)) if v.type == "String" else float(x)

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

    @property
    def time(self) -> float:
        t, k = self._origin
        return t + (self.step_index - k) * self._step_size

    # ------------------------------------------------------------------ initialization

    def initialize(self, connect_initial_values: bool = True) -> None:
        """Set parameters, external start values, initialize each FMU, read the outputs at t0.

        FMUs are initialized in connection order (sources first), so that an FMU's
        connected inputs hold its sources' outputs at t0 before it leaves initialization
        mode.  `connect_initial_values=False` reproduces fmpy's `simulate_ssp`, whose
        connectors are all 0.0 before the first step: the FMUs start from their start
        values and the first step sees 0.0 on every connected input.
        """
        lo = self.layout
        index = lo.signal_index
        for i, (name, f) in enumerate(zip(self.names, self.fmus)):  # externals take the FMU's start values
            for v in lo.external_names[i] + lo.typed_external[i]:
                start = f.variables[v].start_value()
                self.signals[index[f"{name}.{v}"]] = 0.0 if start is None else self._encode(f"{name}.{v}", start)
            for k, val in self.parameters[name].items():
                if f"{name}.{k}" in index and (k in lo.external_names[i] or k in lo.typed_external[i]):
                    self.signals[index[f"{name}.{k}"]] = self._encode(f"{name}.{k}", val)
        done: set[int] = set()
        pending = list(range(len(self.fmus)))
        while pending:
            ready = [i for i in pending
                     if all(s in done or s == i for s, _, _ in lo.connected_inputs[i])] or pending[:1]
            i = ready[0]
            pending.remove(i)
            f, name, p = self.fmus[i], self.names[i], self.plans[i]
            values = dict(self.parameters[name])
            if connect_initial_values:
                for s, sv, tv in lo.connected_inputs[i]:
                    if s in done:
                        values[tv] = float(self.signals[index[f"{self.names[s]}.{sv}"]])
                typed_src = {pos: tv for tv, pos in lo.typed_inputs[i] if tv not in lo.typed_external[i]}
                for ref, pos in index.items():
                    if pos in typed_src and self._pos[split_ref(ref)[0]] in done:
                        values[typed_src[pos]] = self.decode(ref, self.signals[pos])
            f.initialize(self.start_time, values)
            f.check(p.calls.getReal(p.calls.component, p.out_vr, p.n_out, p.out_ptr), "fmi2GetReal")
            for tc in p.typed_out:
                f.check(tc.get(p.calls.component, self.signals), f"fmi2Get{tc.access}({', '.join(tc.names)})")
            done.add(i)
        if not connect_initial_values:
            for c in self.connections:
                self.signals[index[c.source]] = 0.0
        for p in self.plans:
            p.gather_buf[:] = 0.0
            if p.der is not None:
                p.der.values[:] = 0.0
        self.step_index = 0
        self._origin = (self.start_time, 0)
        self._stepped_with = None
        self._dirty[:] = [True] * len(self.fmus)
        self._der_active[:] = [False] * len(self.fmus)
        self._inconsistent = ""
        self.end = None
        self.initialized = True

    def reset(self, connect_initial_values: bool = True) -> None:
        """fmi2Reset every FMU and initialize again with `parameters` (no re-instantiation)."""
        for f in self.fmus:
            f.reset()
        self.initialize(connect_initial_values)

    # ------------------------------------------------------------------ the stepping loop

    def _flush_inputs(self) -> None:
        """Before a run of steps: set external-only FMUs whose inputs changed, note derivatives."""
        for i, p in enumerate(self.plans):
            if not self._dirty[i]:
                continue
            self._dirty[i] = False
            f, c = p.fmu, p.calls
            if not p.connected and p.n_in:
                f.check(c.setReal(c.component, p.in_vr, p.n_in, p.in_ptr), "fmi2SetReal")
            if not p.typed_in_connected:
                for tc in p.typed_in:
                    f.check(tc.set(c.component, self.signals), f"fmi2Set{tc.access}({', '.join(tc.names)})")
            if p.der is not None:
                active = bool(p.der.values.any())
                if self._der_active[i] and not active:  # send the zeros once
                    d = p.der
                    f.check(c.setRealInputDerivatives(c.component, d.vr, d.n, d.order, d.ptr),
                            "fmi2SetRealInputDerivatives")
                self._der_active[i] = active

    @property
    def no_set_prior(self) -> bool:
        """The noSetFMUStatePriorToCurrentPoint the next doStep passes: False while a
        snapshot is alive (it may be restored), True otherwise."""
        return not self._live_snapshots

    def step(self, n: int = 1, record: np.ndarray | None = None) -> int:
        """Advance `n` communication steps, running due hooks between steps; returns the
        steps done (fewer than n if an FMU ended the run with fmi2Discard: see `end`).

        `record`, an array of shape (n, len(signals)), receives `signals` after each step.
        """
        if not self.initialized:
            raise MasterError("initialize() the master before stepping")
        if self.closed:
            raise MasterError("the master is closed")
        if self._inconsistent:
            raise MasterError(f"the last step was cut off ({self._inconsistent}): restore a snapshot or reset first")
        n = int(n)
        if record is not None and (record.shape[0] < n or record.shape[1] != len(self.signals)):
            raise MasterError(f"record has shape {record.shape}: expected ({n}, {len(self.signals)})")
        kernel = self._kernel
        claim_logger()
        h = self._step_size
        t_origin, k_origin = self._origin
        t0 = t_origin - k_origin * h   # step k starts at t0 + k h (t_origin itself while the step never changed)
        if n > 0:
            self._stepped_with = h
        end = self.step_index + n
        done = 0
        try:
            while self.step_index < end:
                stop = end
                for hk in self._hooks:
                    if hk.next_step < stop:
                        stop = max(hk.next_step, self.step_index + 1)
                m = stop - self.step_index
                self._flush_inputs()
                try:  # a hook may have taken or freed a snapshot: the flag is decided per call
                    kernel(self.step_index, m, t0, h, record[done:done + m] if record is not None else None,
                           int(self.no_set_prior))
                except StepFailed as e:
                    if e.what == "fmi2DoStep" and e.status == FMI2_DISCARD:
                        done += e.k
                        row = record[done] if record is not None and done < len(record) else None
                        return done + int(self._ended(e, row))
                    self._broken(e.k, f"{self.names[e.fmu_index]} failed")
                    f = self.fmus[e.fmu_index]
                    raise FMUError(f"{self.names[e.fmu_index]} ({f.path.name}): {e.what} at t = {self.time:.6g} s "
                                   f"returned {FMI2_STATUS[e.status] if e.status < len(FMI2_STATUS) else e.status}: "
                                   f"{f.last_error()}") from None
                except BaseException:  # Ctrl-C inside the loop
                    self._broken(self._progress[0], "interrupted in the middle of a step")
                    raise
                self.step_index += m
                done += m
                for hk in list(self._hooks):
                    if hk.next_step <= self.step_index:
                        hk.schedule(self.step_index)
                        hk.fn(self)
        finally:
            self._sync_time()
        return done

    def _ended(self, e: StepFailed, row: np.ndarray | None) -> bool:
        """FMU e.fmu_index returned fmi2Discard from doStep in step e.k of the kernel call:
        the steps before it are complete.  Where the FMU says it did compute the whole step
        (fmi2LastSuccessfulTime = t + h, as the Reference FMUs' Stair does when it
        terminates), the step is finished (the FMUs after it in the order step too, `row`
        receives the signals) and the run ends after it; otherwise it ends before it.
        Returns whether the step was finished; `end` says where and why the run ended."""
        name, f, h = self.names[e.fmu_index], self.fmus[e.fmu_index], self.step_size
        t = self.time + e.k * h
        d = f.discarded(t, f"fmi2DoStep(t = {t:.9g} s, h = {h:.9g} s)")
        whole = d.last_successful_time is not None and abs(d.last_successful_time - (t + h)) <= 1e-9 * max(1.0, t + h)
        finished = whole and self._finish_step(e.fmu_index, t)
        self._broken(e.k + int(finished), f"{name} ended the run with fmi2Discard at t = {t:.9g} s")
        if finished and row is not None:
            row[:] = self.signals
        self.end = RunEnd(name, "fmi2Discard", self.time, self.step_index, d.terminated, d.last_successful_time,
                          str(d))
        return finished

    def _finish_step(self, j: int, t: float) -> bool:
        """The rest of the step from t after FMU j computed it whole but returned fmi2Discard:
        read j's outputs, then set (Gauss-Seidel; Jacobi set them all already), step and
        read every FMU after j.  False if any call fails (the run then ends at t)."""
        sig, h, nsp = self.signals, self.step_size, int(self.no_set_prior)
        p = self.plans[j]
        c = p.calls
        if c.getReal(c.component, p.out_vr, p.n_out, p.out_ptr) > 1 or \
                any(tc.get(c.component, sig) > 1 for tc in p.typed_out):
            return False
        for q in self.plans[j + 1:]:
            c = q.calls
            if self.scheme != JACOBI:
                if q.connected:
                    if q.gather is not None:
                        np.take(sig, q.gather, out=q.gather_buf)
                    if c.setReal(c.component, q.in_vr, q.n_in, q.in_ptr) > 1:
                        return False
                if q.typed_in_connected and any(tc.set(c.component, sig) > 1 for tc in q.typed_in):
                    return False
                d = q.der
                if d is not None and self._der_active[q.index] and \
                        c.setRealInputDerivatives(c.component, d.vr, d.n, d.order, d.ptr) > 1:
                    return False
            if c.doStep(c.component, t, h, nsp) > 1 or c.getReal(c.component, q.out_vr, q.n_out, q.out_ptr) > 1 or \
                    any(tc.get(c.component, sig) > 1 for tc in q.typed_out):
                return False
        return True

    def _broken(self, completed: int, why: str) -> None:
        """A step was cut off: count the complete ones; the FMUs may disagree on the time
        now, so further steps need a `restore` or `reset` first."""
        self.step_index += completed
        self._inconsistent = why

    def run_until(self, t: float, record: np.ndarray | None = None) -> int:
        """Step to the first communication point at or after t, to 1e-9 of a step (with
        10 ms steps run_until(1.005) stops at 1.01 s, run_until(1.0) at 1.00 s however
        1.0 / 0.01 rounds); a t not after the current time takes no step.  Returns the
        number of steps."""
        if isinstance(t, bool) or not (isinstance(t, (int, float)) and np.isfinite(t)):
            raise MasterError(f"run_until({t!r}): expected a finite time (s)")
        steps = (t - self.time) / self.step_size
        n = int(np.ceil(steps - 1e-9)) if steps > 0 else 0
        if n > 0:
            n = self.step(n, record)
        return n

    def _sync_time(self) -> None:
        for f in self.fmus:
            f.time = self.time

    # ------------------------------------------------------------------ hooks

    def add_hook(self, fn: Callable[["Master"], None], every: int = 1, first: int | None = None) -> _Hook:
        """Call `fn(master)` between steps: after step `first` (an absolute step index;
        default: `every` steps from now), then every `every` steps (0: only once).
        Returns a handle for `remove_hook`.  After a `restore` the hook fires again at the
        steps it is due from the restored point on."""
        every = int(every)
        if every < 0:
            raise MasterError(f"hook every = {every!r}: expected a whole number of steps >= 0")
        first = self.step_index + max(every, 1) if first is None else int(first)
        hk = _Hook(fn, every, first)
        hk.schedule(self.step_index - 1 if first > self.step_index else self.step_index)
        self._hooks.append(hk)
        return hk

    def remove_hook(self, hook: _Hook) -> None:
        self._hooks.remove(hook)

    def clear_hooks(self) -> None:
        """Remove every hook (a system reused for another run)."""
        self._hooks.clear()

    # ------------------------------------------------------------------ snapshots

    def snapshot(self) -> Snapshot:
        """The whole system now (FMU states, step counter, signals); free() it when done
        (until then every doStep passes noSetFMUStatePriorToCurrentPoint = fmi2False)."""
        if self.closed:
            raise MasterError("the master is closed")
        if not self.initialized:
            raise MasterError("initialize() the master before taking a snapshot")
        stateless = [f"{n} ({f.path.name})" for n, f in zip(self.names, self.fmus)
                     if not f.capabilities["canGetAndSetFMUstate"]]
        if stateless:
            raise MasterError(f"a snapshot needs every FMU's state, but {', '.join(stateless)} "
                              f"declare{'s' if len(stateless) == 1 else ''} canGetAndSetFMUstate = false")
        return Snapshot(self)

    def restore(self, snap: Snapshot) -> None:
        """Roll every FMU and the master back to `snap` (which stays valid)."""
        if self.closed:
            raise MasterError("the master is closed")
        if snap._master is not self:
            raise MasterError("this snapshot belongs to another master")
        if snap.freed:
            raise MasterError("this snapshot has been freed")
        for f, s in zip(self.fmus, snap.states):
            f.set_state(s, snap.time)
        self.step_index = snap.step_index
        self._step_size, self._origin, self._stepped_with = snap.step_size, snap.origin, snap.stepped_with
        self.signals[:] = snap.signals
        for p, sd, sb in zip(self.plans, snap.ders, snap.input_buffers):
            if p.der is not None:
                p.der.values[:] = sd
            p.gather_buf[:] = sb
        self._dirty[:] = [True] * len(self.fmus)
        self._der_active[:] = [p.der is not None and bool(p.der.values.any()) for p in self.plans]
        for hk in self._hooks:
            hk.schedule(self.step_index)
        self._inconsistent = ""
        self.end = None
        self._sync_time()

    # ------------------------------------------------------------------ lifecycle

    def close(self) -> None:
        """Free the FMU instances (the master owns them) and the states of every snapshot
        not freed yet."""
        if self.closed:
            return
        self.closed = True
        for f in self.fmus:
            f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
