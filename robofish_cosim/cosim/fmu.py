"""One FMI 2.0 co-simulation FMU under fmpy: extracted once, instantiated once, reused.

The file is checked and read first (model_description.py, fmu_archive.py); a broken one,
or a binary that does not load, raises FMUError naming the file and what is wrong.
`close()` (or leaving a `with` block) frees the FMU states still held, the instance and
the library and removes the extracted folder (fmu_resources.py); an FMU nobody closes
does so when it is collected or the interpreter exits (weakref.finalize), and one that
fails half-way through its construction before it raises.  Variables are addressed by
name when setting up and through preallocated ctypes buffers (`RealBuffer`, and the raw
entry points `RawCalls`) in hot loops.

Every FMI 2.0 type is first-class: `get` and `set` dispatch on each variable's declared
type (Real: fmi2Get/SetReal; Integer and Enumeration: fmi2Get/SetInteger; Boolean:
fmi2Get/SetBoolean; String: fmi2Get/SetString) and check a value against its type (and
an Enumeration's items) before it reaches the FMU (`coerce`, variables.py).  The
capability flags of <CoSimulation> are honoured: taking or setting an FMU state
(`get_state`, `set_state`) on an FMU that declares canGetAndSetFMUstate = false,
serializing one that declares canSerializeFMUstate = false, or changing the
communication step of one that declares canHandleVariableCommunicationStepSize = false
raises FMUError naming the flag, before the FMU is called.  An fmi2Discard from doStep
raises `StepDiscarded` (an FMUError); log messages are kept formatted (fmu_log.py).
"""
from __future__ import annotations

import ctypes
import os
import tempfile
import weakref
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import fmpy
import numpy as np
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2StepFinishedTYPE)
from fmpy import calloc, free

from .fmu_archive import extract_fmu
from .fmu_errors import FMI2_DISCARD, FMI2_STATUS, FMUError, StepDiscarded
from .fmu_log import FMULog, logger_callbacks, claim_logger
from .fmu_resources import FMUResources
from .model_description import read_fmu
from .raw_calls import RawCalls
from .variables import Variable, coerce

_fmi2LastSuccessfulTime, _fmi2Terminated = 2, 3  # fmi2StatusKind (fmi2Functions.h)


def _items(v) -> tuple[int, ...]:
    """An Enumeration variable's item values (FMI 2.0: 1, 2, ... in the order declared,
    fmpy's Item.value), from its declared type; () for other types."""
    t = getattr(v, "declaredType", None)
    if v.type != "Enumeration" or t is None or not getattr(t, "items", None):
        return ()
    return tuple(int(it.value) for it in t.items)


def _needed(name: str) -> bool:
    return (name == "modelDescription.xml" or name.startswith(f"binaries/{fmpy.platform}/")
            or name.startswith("resources/"))


class RealBuffer:
    """Preallocated value references and values for batched fmi2GetReal / fmi2SetReal."""

    def __init__(self, fmu: "FMU", names: Sequence[str]):
        self.names = list(names)
        self.n = len(self.names)
        self.vr = (ctypes.c_uint * self.n)(*[fmu.variable(n).vr for n in self.names])
        self.values = np.zeros(self.n)
        self._ptr = self.values.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


class FMU:
    """An FMI 2.0 co-simulation FMU instance (fmpy's FMU2Slave, driven through its ctypes functions).

    Args:
        path: the .fmu file.
        instance_name: the instance name passed to fmi2Instantiate.
        unzip_dir: an extracted copy to reuse (each FMU object otherwise extracts what an
            instance needs, modelDescription.xml, binaries/<platform>/ and resources/, into
            a folder of its own, removed by close()).
    """

    def __init__(self, path: str | Path, instance_name: str | None = None,
                 unzip_dir: str | Path | None = None):
        self.path = Path(path)
        # the members' CRCs are checked as they are extracted
        self.model_description = md = read_fmu(self.path, test_members=unzip_dir is not None)
        self.guid = md.guid
        self.model_name = md.modelName
        self.instance_name = instance_name or md.modelName
        self._own_unzip = unzip_dir is None
        self.unzip_dir = str(unzip_dir) if unzip_dir else tempfile.mkdtemp()
        # from here on everything outside Python is in `res`, freed by close() or, for an
        # FMU nobody closes, by this finalizer (at garbage collection or interpreter exit)
        self._res = res = FMUResources(self.unzip_dir, self._own_unzip)
        self._finalizer = weakref.finalize(self, res.release)
        try:
            self._open(md, res)
        except BaseException:
            self._finalizer()
            raise
        self.time = 0.0
        self.initialized = False

    def _open(self, md, res: FMUResources) -> None:
        if self._own_unzip:
            try:
                # what an instance needs: its binary and resources (and the description)
                extract_fmu(self.path, self.unzip_dir, include=_needed)
            except OSError as e:
                raise FMUError(f"{self.path}: cannot be extracted into {self.unzip_dir} "
                               f"({type(e).__name__}: {e})") from None
        self.variables: dict[str, Variable] = {
            v.name: Variable(v.name, v.valueReference, v.type, v.causality, v.variability,
                             v.unit, v.start, v.description or "", _items(v))
            for v in md.modelVariables}
        cs = md.coSimulation
        self.can_interpolate_inputs = bool(cs.canInterpolateInputs)
        #: <CoSimulation>'s capability flags this class checks (FMI 2.0.5 section 4.3.1)
        self.capabilities = {flag: bool(getattr(cs, flag)) for flag in (
            "canGetAndSetFMUstate", "canSerializeFMUstate", "canHandleVariableCommunicationStepSize",
            "canInterpolateInputs")}
        self._last_h: float | None = None
        log = FMULog()
        self.messages = log.messages
        cwd = os.getcwd()
        try:
            res.slave = FMU2Slave(guid=md.guid, unzipDirectory=self.unzip_dir,
                                  modelIdentifier=md.coSimulation.modelIdentifier,
                                  instanceName=self.instance_name)
        except Exception as e:  # fmpy: no library, or it does not load (wrong platform, damaged)
            raise FMUError(f"{self.path}: cannot load its binary for {fmpy.platform}: "
                           f"{' '.join(str(e).split())}") from None
        finally:
            if os.getcwd() != cwd:  # fmpy leaves the working directory in binaries/ when loading fails
                os.chdir(cwd)
        res.log = log  # `_ROUTES` holds it weakly: it lives as long as the instance
        res.callbacks = cb = logger_callbacks(log)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        cb.stepFinished = fmi2StepFinishedTYPE()
        try:
            res.slave.instantiate(callbacks=cb, loggingOn=True)
        except Exception:
            raise FMUError(f"{self.instance_name} ({self.path}): fmi2Instantiate failed: {self.last_error()}") from None
        res.instantiated = True
        self._slave = res.slave
        self._callbacks = cb
        dll = self._slave.dll
        self._c = self._slave.component
        self._set_real = dll.fmi2SetReal
        self._get_real = dll.fmi2GetReal
        self._do_step = dll.fmi2DoStep
        self._set_der = dll.fmi2SetRealInputDerivatives
        #: the raw entry points for hot loops (see `RawCalls`)
        self.fmi2 = RawCalls(self._c, self._set_real, self._get_real, self._do_step, self._set_der)

    @property
    def closed(self) -> bool:
        return not self._finalizer.alive

    @property
    def live_states(self) -> int:
        """FMU states handed out (get_state, deserialize_state) and not freed yet."""
        return len(self._res.states)

    # ----------------------------------------------------------------- logging

    def last_error(self) -> str:
        errs = [m for s, _, m in self.messages if s in ("fmi2Discard", "fmi2Error", "fmi2Fatal")]
        return errs[-1] if errs else "(the FMU logged no message)"

    def _live(self) -> None:
        if self.closed:
            raise FMUError(f"{self.instance_name} ({self.path.name}): the FMU is closed")

    def check(self, status: int, what: str) -> None:
        """Raise FMUError (naming `what` and the FMU's last logged error) if `status` is
        fmi2Discard or worse; fmi2OK and fmi2Warning pass."""
        if status > 1:
            raise FMUError(f"{self.instance_name} ({self.path.name}): {what} returned "
                           f"{FMI2_STATUS[status] if status < len(FMI2_STATUS) else status}: {self.last_error()}")

    _check = check  # the old private name, still used inside this module

    # ----------------------------------------------------------------- variables

    def variable(self, name: str) -> Variable:
        try:
            return self.variables[name]
        except KeyError:
            close = [n for n in self.variables if n.split("[")[0] == name.split("[")[0]]
            raise KeyError(f"{self.path.name} has no variable '{name}'"
                           + (f" (did you mean {close[:4]}?)" if close else "")) from None

    def buffer(self, names: Sequence[str]) -> RealBuffer:
        return RealBuffer(self, names)

    def set(self, values: Mapping[str, float | bool | int | str]) -> None:
        """Set variables by name, one batched call per fmi2Set family (Real; Integer and
        Enumeration; Boolean; String), each value checked against its variable's type
        first (`coerce`: ValueError naming the variable, the value and what was expected)."""
        self._live()
        by_access, where = {}, f"{self.instance_name} ({self.path.name}): "  # access -> (names, vrs, values)
        for name, value in values.items():
            v = self.variable(name)
            value = coerce(v, value, where)
            names, vrs, vals = by_access.setdefault(v.access, ([], [], []))
            names.append(name)
            vrs.append(v.vr)
            vals.append(value)
        dll = self._slave.dll
        for access, (names, vrs, vals) in by_access.items():
            n = len(vrs)
            c_vr = (ctypes.c_uint * n)(*vrs)
            if access == "Real":
                status = dll.fmi2SetReal(self._c, c_vr, n, (ctypes.c_double * n)(*vals))
            elif access == "Boolean":
                status = dll.fmi2SetBoolean(self._c, c_vr, n, (ctypes.c_int * n)(*vals))
            elif access == "String":
                status = dll.fmi2SetString(self._c, c_vr, n, (ctypes.c_char_p * n)(*[x.encode() for x in vals]))
            else:
                status = dll.fmi2SetInteger(self._c, c_vr, n, (ctypes.c_int * n)(*vals))
            self._check(status, f"fmi2Set{access}({', '.join(names)})")

    def get(self, names: Iterable[str]) -> dict[str, float | int | bool | str]:
        """Values by name, one batched call per fmi2Get family, each as the Python value of
        its variable's type (float, int, bool, str)."""
        self._live()
        names = list(names)
        by_access: dict[str, list[Variable]] = {}
        for n in names:
            v = self.variable(n)
            by_access.setdefault(v.access, []).append(v)
        dll = self._slave.dll
        got: dict[str, float | int | bool | str] = {}
        for access, vs in by_access.items():
            k = len(vs)
            c_vr = (ctypes.c_uint * k)(*[v.vr for v in vs])
            what = f"fmi2Get{access}({', '.join(v.name for v in vs)})"
            if access == "Real":
                val = (ctypes.c_double * k)()
                self._check(dll.fmi2GetReal(self._c, c_vr, k, val), what)
                got.update((v.name, float(x)) for v, x in zip(vs, val))
            elif access == "String":
                val = (ctypes.c_char_p * k)()
                self._check(dll.fmi2GetString(self._c, c_vr, k, val), what)
                got.update((v.name, (x or b"").decode(errors="replace")) for v, x in zip(vs, val))
            else:
                val = (ctypes.c_int * k)()
                self._check((dll.fmi2GetBoolean if access == "Boolean" else dll.fmi2GetInteger)(self._c, c_vr, k, val),
                            what)
                got.update((v.name, bool(x) if access == "Boolean" else int(x)) for v, x in zip(vs, val))
        return {n: got[n] for n in names}

    def get_real(self, buf: RealBuffer) -> np.ndarray:
        self._live()
        self._check(self._get_real(self._c, buf.vr, buf.n, buf._ptr), "fmi2GetReal")
        return buf.values

    def set_real(self, buf: RealBuffer) -> None:
        self._live()
        self._check(self._set_real(self._c, buf.vr, buf.n, buf._ptr), "fmi2SetReal")

    def set_real_input_derivatives(self, buf: RealBuffer, order: int, values: np.ndarray) -> None:
        self._live()
        orders = (ctypes.c_int * buf.n)(*([order] * buf.n))
        vals = np.ascontiguousarray(values, dtype=float)
        self._check(self._set_der(self._c, buf.vr, buf.n, orders,
                                  vals.ctypes.data_as(ctypes.POINTER(ctypes.c_double))),
                    "fmi2SetRealInputDerivatives")

    # ----------------------------------------------------------------- lifecycle

    def initialize(self, start_time: float = 0.0, parameters: Mapping[str, float] | None = None,
                   stop_time: float | None = None) -> None:
        """fmi2SetupExperiment, set `parameters`, enter and exit initialization mode."""
        self._live()
        claim_logger()
        s = self._slave
        self._check(s.dll.fmi2SetupExperiment(self._c, 0, 0.0, float(start_time),
                                              int(stop_time is not None), float(stop_time or 0.0)),
                    "fmi2SetupExperiment")
        if parameters:
            self.set(parameters)
        self._check(s.dll.fmi2EnterInitializationMode(self._c), "fmi2EnterInitializationMode")
        self._check(s.dll.fmi2ExitInitializationMode(self._c), "fmi2ExitInitializationMode")
        self.time = float(start_time)
        self.initialized = True

    def check_step_size(self, h: float) -> None:
        """Raise FMUError if the FMU declares canHandleVariableCommunicationStepSize =
        false and h differs from the step it was last stepped with."""
        last = self._last_h
        if last is not None and h != last and not self.capabilities["canHandleVariableCommunicationStepSize"]:
            raise FMUError(f"{self.instance_name} ({self.path.name}): communication step {h:.9g} s after "
                           f"{last:.9g} s, but the FMU declares canHandleVariableCommunicationStepSize = false "
                           f"(every step must be {last:.9g} s)")
        self._last_h = h

    def do_step(self, h: float, no_set_prior: bool = True) -> None:
        """fmi2DoStep from `time` by h.  `no_set_prior` is noSetFMUStatePriorToCurrentPoint:
        pass False while a state taken before now may still be set (`set_state`).
        fmi2Discard raises `StepDiscarded` (time stays at the step's start)."""
        self._live()
        claim_logger()
        self.check_step_size(h)
        status = self._do_step(self._c, self.time, h, int(bool(no_set_prior)))
        if status == FMI2_DISCARD:
            raise self.discarded(self.time, f"fmi2DoStep(t = {self.time:.6g}, h = {h:.6g})")
        self._check(status, f"fmi2DoStep(t = {self.time:.6g}, h = {h:.6g})")
        self.time += h

    def discarded(self, time: float, what: str) -> StepDiscarded:
        """The `StepDiscarded` for a doStep from `time` that returned fmi2Discard, with the
        FMU's fmi2Terminated and fmi2LastSuccessfulTime (None where it does not give them)."""
        dll = self._slave.dll
        flag, t_ok = ctypes.c_int(), ctypes.c_double()
        terminated = bool(flag.value) if dll.fmi2GetBooleanStatus(self._c, _fmi2Terminated, ctypes.byref(flag)) <= 1 \
            else None
        last = float(t_ok.value) if dll.fmi2GetRealStatus(self._c, _fmi2LastSuccessfulTime, ctypes.byref(t_ok)) <= 1 \
            else None
        said = [m for s, _, m in self.messages if s == "fmi2Discard"]
        return StepDiscarded(f"{self.instance_name} ({self.path.name}): {what} returned fmi2Discard"
                             + (f" (terminated: {str(terminated).lower()})" if terminated is not None else "")
                             + (f", last successful time {last:.9g} s" if last is not None else "")
                             + (f": {said[-1]}" if said else ""), time, terminated, last)

    def reset(self) -> None:
        self._live()
        self._check(self._slave.dll.fmi2Reset(self._c), "fmi2Reset")
        self.time = 0.0
        self.initialized = False
        self._last_h = None

    def require(self, flag: str, what: str) -> None:
        """Raise FMUError if the FMU declares capability `flag` false (`what` needs it)."""
        if not self.capabilities[flag]:
            raise FMUError(f"{self.instance_name} ({self.path.name}): {what} needs {flag} = true, "
                           f"but the FMU declares {flag} = false")

    def get_state(self):
        """A copy of the FMU's state (fmi2GetFMUstate); `free_state` it when done (close()
        frees every state still held)."""
        self._live()
        self.require("canGetAndSetFMUstate", "taking its state (fmi2GetFMUstate)")
        state = ctypes.c_void_p()
        self._check(self._slave.dll.fmi2GetFMUstate(self._c, ctypes.byref(state)), "fmi2GetFMUstate")
        self._res.states[state.value] = state
        return state

    def set_state(self, state, time: float) -> None:
        self._live()
        self.require("canGetAndSetFMUstate", "setting its state (fmi2SetFMUstate)")
        self._check(self._slave.dll.fmi2SetFMUstate(self._c, state), "fmi2SetFMUstate")
        self.time = time

    def free_state(self, state) -> None:
        """Free a state of this FMU; a state already freed (also by close()) is left alone."""
        if self.closed or state.value not in self._res.states:
            return
        key = state.value
        self._check(self._slave.dll.fmi2FreeFMUstate(self._c, ctypes.byref(state)), "fmi2FreeFMUstate")
        del self._res.states[key]

    def serialize_state(self, state) -> bytes:
        self._live()
        self.require("canSerializeFMUstate", "serializing its state (fmi2SerializeFMUstate)")
        size = ctypes.c_size_t()
        self._check(self._slave.dll.fmi2SerializedFMUstateSize(self._c, state, ctypes.byref(size)),
                    "fmi2SerializedFMUstateSize")
        buf = ctypes.create_string_buffer(size.value)
        self._check(self._slave.dll.fmi2SerializeFMUstate(self._c, state, buf, size), "fmi2SerializeFMUstate")
        return buf.raw

    def deserialize_state(self, data: bytes):
        self._live()
        self.require("canSerializeFMUstate", "deserializing a state (fmi2DeSerializeFMUstate)")
        state = ctypes.c_void_p()
        buf = ctypes.create_string_buffer(data, len(data))
        self._check(self._slave.dll.fmi2DeSerializeFMUstate(self._c, buf, len(data), ctypes.byref(state)),
                    "fmi2DeSerializeFMUstate")
        self._res.states[state.value] = state
        return state

    def close(self) -> None:
        """Free the FMU states still held, the instance and the library; remove the
        extracted folder (if this object extracted it).  Twice is harmless."""
        self._finalizer()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __getstate__(self):
        raise TypeError("an FMU instance cannot be pickled: build it inside each process")
