"""One FMI 3.0 co-simulation FMU under fmpy's FMU3Slave, with the interface of `FMU` (fmu.py)
so that a master mixes FMI 2.0 and FMI 3.0 FMUs (`open_fmu` opens either by its version).

The file is checked as an FMI 2.0 one is (model_description.py: the archive, the
description, fmiVersion 3.0 with <CoSimulation>, the binary under binaries/x86_64-linux/).
Every variable of a type the master handles (Float64, Int32, Boolean, String, Binary) is
one scalar per element in `variables` (fmu3_access.py: an array `theta` of 4 is
"theta[1]" ... "theta[4]"), typed as an FMI 2.0 variable would be (Float64: Real, Int32:
Integer; Binary its own type), so that a 2.0 Real connects to a 3.0 Float64.  An input or
output of another FMI 3.0 type (Float32, Int8 ... UInt64, Enumeration, Clock) raises
FMUError naming it.  The raw entry points `fmi2` (`RawCalls`) have fmi2's signatures over
element value references (fmu3_access.Routes); FMI 3.0 has no input derivatives
(`can_interpolate_inputs` is false).  fmi3DoStep's terminateSimulation and
lastSuccessfulTime are kept from each step for `discarded`.  The capability flags
canGetAndSetFMUState, canSerializeFMUState and canHandleVariableCommunicationStepSize are
honoured as for FMI 2.0.  The compiled stepping kernel makes FMI 2.0 calls only: a system
with an FMI 3.0 FMU steps in the Python loop (native_kernel.unsupported says why).
"""
from __future__ import annotations

import ctypes
import os
import tempfile
import weakref
from pathlib import Path
from typing import Iterable, Mapping

import fmpy
from fmpy.fmi3 import FMU3Slave

from .fmu import FMU
from .fmu_archive import extract_fmu
from .fmu_errors import FMUError, StepDiscarded
from .fmu_resources import FMUResources
from .fmu3_access import Elements, Routes
from .model_description import binary_folder, read_fmu
from .raw_calls import RawCalls
from .variables import coerce

FMI3_STATUS = ("fmi3OK", "fmi3Warning", "fmi3Discard", "fmi3Error", "fmi3Fatal")
FMI3_DISCARD = 2
#: the fmi2 names the master gives the calls (plan.py, initialization.py), as FMI 3.0 calls
_FMI3_NAMES = {"fmi2SetReal": "fmi3SetFloat64", "fmi2GetReal": "fmi3GetFloat64", "fmi2DoStep": "fmi3DoStep",
               "fmi2SetInteger": "fmi3SetInt32", "fmi2GetInteger": "fmi3GetInt32", "fmi2SetBoolean": "fmi3SetBoolean",
               "fmi2GetBoolean": "fmi3GetBoolean", "fmi2SetString": "fmi3SetString", "fmi2GetString": "fmi3GetString",
               "fmi2SetBinary": "fmi3SetBinary", "fmi2GetBinary": "fmi3GetBinary"}


def open_fmu(path: str | Path, instance_name: str | None = None, unzip_dir: str | Path | None = None) -> FMU:
    """The FMU object for the file `path`: an `FMU` for FMI 2.0, an `FMU3` for FMI 3.0."""
    md = read_fmu(Path(path), test_members=unzip_dir is not None, fmi3=True)
    cls = FMU3 if md.fmiVersion == "3.0" else FMU
    return cls(path, instance_name, unzip_dir)


class _Log3:
    """The FMI 3.0 logMessage callback (messages come formatted): keeps the messages, with no
    reference to the FMU object."""

    def __init__(self):
        self.messages: list[tuple[str, str, str]] = []

    def __call__(self, env, status, category, message):
        self.messages.append((FMI3_STATUS[status] if 0 <= status < len(FMI3_STATUS) else str(status),
                              (category or b"").decode(errors="replace"), (message or b"").decode(errors="replace")))
        if len(self.messages) > 1000:
            del self.messages[:500]


class FMU3(FMU):
    """An FMI 3.0 co-simulation FMU instance (fmpy's FMU3Slave) with `FMU`'s interface.

    Args: as `FMU` (`instance_name` is passed to fmi3InstantiateCoSimulation).
    """

    fmi_version = "3.0"

    def __init__(self, path: str | Path, instance_name: str | None = None,
                 unzip_dir: str | Path | None = None):
        self.path = Path(path)
        self.model_description = md = read_fmu(self.path, test_members=unzip_dir is not None, fmi3=True)
        if md.fmiVersion != "3.0":
            raise FMUError(f"{self.path}: an FMI {md.fmiVersion} FMU: expected FMI 3.0 (open it with FMU or open_fmu)")
        self.guid = md.instantiationToken
        self.model_name = md.modelName
        self.instance_name = instance_name or md.modelName
        self._own_unzip = unzip_dir is None
        self.unzip_dir = str(unzip_dir) if unzip_dir else tempfile.mkdtemp()
        self._res = res = FMUResources(self.unzip_dir, self._own_unzip)
        res.free_state = "fmi3FreeFMUState"
        self._finalizer = weakref.finalize(self, res.release)
        try:
            self._open3(md, res)
        except BaseException:
            self._finalizer()
            raise
        self.time = 0.0
        self.initialized = False

    def _open3(self, md, res: FMUResources) -> None:
        folder = binary_folder("3.0")
        if self._own_unzip:
            try:
                extract_fmu(self.path, self.unzip_dir, include=lambda n: n == "modelDescription.xml"
                            or n.startswith(folder) or n.startswith("resources/"))
            except OSError as e:
                raise FMUError(f"{self.path}: cannot be extracted into {self.unzip_dir} "
                               f"({type(e).__name__}: {e})") from None
        self._elements = el = Elements(md, f"{self.instance_name} ({self.path.name})")
        self.variables = el.variables
        cs = md.coSimulation
        self.can_interpolate_inputs = False  # FMI 3.0 has no fmi2SetRealInputDerivatives
        self.capabilities = {"canGetAndSetFMUstate": bool(cs.canGetAndSetFMUstate),
                             "canSerializeFMUstate": bool(cs.canSerializeFMUstate),
                             "canHandleVariableCommunicationStepSize": bool(cs.canHandleVariableCommunicationStepSize),
                             "canInterpolateInputs": False}
        self._last_h: float | None = None
        self._pending: dict[int, object] = {}  # element vr -> value set before initialization
        self._step_end = (None, None)  # the last fmi3DoStep's terminateSimulation, lastSuccessfulTime
        self._initializing = False
        log = _Log3()
        self.messages = log.messages
        cwd = os.getcwd()
        try:
            res.slave = FMU3Slave(guid=md.instantiationToken, unzipDirectory=self.unzip_dir,
                                  modelIdentifier=cs.modelIdentifier, instanceName=self.instance_name)
        except Exception as e:  # fmpy: no library, it does not load, or lacks FMI 3.0 functions
            raise FMUError(f"{self.path}: cannot load its FMI 3.0 binary for {fmpy.platform_tuple}: "
                           f"{' '.join(str(e).split())}") from None
        finally:
            if os.getcwd() != cwd:
                os.chdir(cwd)
        res.log = log
        try:
            res.slave.instantiate(loggingOn=True, logMessage=log)
        except Exception:
            raise FMUError(f"{self.instance_name} ({self.path}): fmi3InstantiateCoSimulation failed: "
                           f"{self.last_error()}") from None
        res.instantiated = True
        res.callbacks = res.slave.logMessage
        self._slave = s = res.slave
        self._c = s.component
        self._routes = routes = Routes(s, el, self._fill)
        self._set_real, self._get_real = routes.set_real, routes.get_real
        self._do_step, self._set_der = self._raw_do_step, self._no_derivatives
        self.fmi2 = RawCalls(self._c, self._set_real, self._get_real, self._do_step, self._set_der)
        dll = s.dll
        self._fmi3_do_step = dll.fmi3DoStep
        self._step_flags = [ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool(), ctypes.c_double()]
        self._step_refs = [ctypes.byref(x) for x in self._step_flags]

    # ----------------------------------------------------------------- raw calls (fmi2 signatures)

    def _raw_do_step(self, c, t, h, no_set_prior) -> int:
        st = self._fmi3_do_step(c, t, h, bool(no_set_prior), *self._step_refs)
        if st >= FMI3_DISCARD:
            self._step_end = (bool(self._step_flags[1].value), float(self._step_flags[3].value))
        return st

    def _no_derivatives(self, c, vr, n, order, values) -> int:
        if n == 0:
            return 0
        self.messages.append(("fmi3Error", "logStatusError", "FMI 3.0 has no input derivatives"))
        return 3

    def typed_call(self, access: str, setting: bool):
        """The raw fmi2Get/fmi2Set<access> call over element vrs (plan.TypedCalls)."""
        return self._routes.typed(access, setting)

    def _fill(self, access: str, elements: list[int]) -> list:
        """Current values of `elements` (a partial set of an array): the FMU's own once it
        is initializing or initialized, else those set since instantiation or the starts."""
        if self.initialized or self._initializing:
            r = self._routes.route(elements, len(elements))
            if access == "Real":
                buf = (ctypes.c_double * len(elements))()
                self.check(self._routes.get_real(self._c, elements, len(elements), buf), "fmi3GetFloat64")
                return list(buf)
            st, got = self._routes.get_values(access, r)
            self.check(st, f"fmi3Get{access}")
            return got
        out = []
        for e in elements:
            v = self._elements.by_vr[e]
            x = self._pending.get(e, v.start_value())
            if x is None:
                x = 0.0 if access == "Real" else (b"" if access in ("String", "Binary") else 0)
            out.append(x.encode() if isinstance(x, str) else x)
        return out

    # ----------------------------------------------------------------- logging

    def last_error(self) -> str:
        errs = [m for s, _, m in self.messages if s in ("fmi3Discard", "fmi3Error", "fmi3Fatal")]
        return errs[-1] if errs else "(the FMU logged no message)"

    def check(self, status: int, what: str) -> None:
        """Raise FMUError if `status` is fmi3Discard or worse (as `FMU.check`; a call the master
        names by its fmi2 name, "fmi2SetReal", is named as the FMI 3.0 call it made)."""
        if status > 1:
            what = _FMI3_NAMES.get(what.split("(")[0], what.split("(")[0]) + what[len(what.split("(")[0]):]
            raise FMUError(f"{self.instance_name} ({self.path.name}): {what} returned "
                           f"{FMI3_STATUS[status] if status < len(FMI3_STATUS) else status}: {self.last_error()}")

    _check = check

    # ----------------------------------------------------------------- variables

    def set(self, values: Mapping[str, float | bool | int | str | bytes]) -> None:
        """Set variables (elements) by name, one FMI 3.0 call per type, each value checked first."""
        self._live()
        by_access: dict[str, tuple[list[int], list]] = {}
        for name, value in values.items():
            v = self.variable(name)
            value = coerce(v, value, f"{self.instance_name} ({self.path.name}): ")
            vrs, vals = by_access.setdefault(v.access, ([], []))
            vrs.append(v.vr)
            vals.append(value.encode() if isinstance(value, str) else value)
        for access, (vrs, vals) in by_access.items():
            n = len(vrs)
            what = f"fmi3Set{'Float64' if access == 'Real' else access}"
            if access == "Real":
                st = self._routes.set_real(self._c, vrs, n, (ctypes.c_double * n)(*vals))
            else:
                st = self._routes.set_values(access, self._routes.route(vrs, n), vals)
            self.check(st, f"{what}({', '.join(self._elements.by_vr[e].name for e in vrs)})")
            if not self.initialized:
                self._pending.update(zip(vrs, vals))

    def get(self, names: Iterable[str]) -> dict[str, float | int | bool | str | bytes]:
        """Values by name (elements too), each as the Python value of its type."""
        self._live()
        names = list(names)
        got: dict[str, object] = {}
        by_access: dict[str, list] = {}
        for n in names:
            v = self.variable(n)
            by_access.setdefault(v.access, []).append(v)
        for access, vs in by_access.items():
            vrs = [v.vr for v in vs]
            k = len(vrs)
            what = f"fmi3Get{'Float64' if access == 'Real' else access}({', '.join(v.name for v in vs)})"
            if access == "Real":
                buf = (ctypes.c_double * k)()
                self.check(self._routes.get_real(self._c, vrs, k, buf), what)
                got.update((v.name, float(x)) for v, x in zip(vs, buf))
                continue
            st, vals = self._routes.get_values(access, self._routes.route(vrs, k))
            self.check(st, what)
            for v, x in zip(vs, vals):
                got[v.name] = (int(x) if access == "Integer" else bool(x) if access == "Boolean"
                               else x.decode(errors="replace") if access == "String" else x)
        return {n: got[n] for n in names}

    def set_real_input_derivatives(self, buf, order: int, values) -> None:
        raise FMUError(f"{self.instance_name} ({self.path.name}): FMI 3.0 has no input derivatives")

    # ----------------------------------------------------------------- lifecycle

    def initialize(self, start_time: float = 0.0, parameters: Mapping[str, object] | None = None,
                   stop_time: float | None = None) -> None:
        """Set `parameters`, fmi3EnterInitializationMode (start and stop time), exit it."""
        self._live()
        if parameters:
            self.set(parameters)
        s = self._slave.dll
        self._initializing = True
        try:
            self.check(s.fmi3EnterInitializationMode(self._c, False, 0.0, float(start_time), stop_time is not None,
                                                     float(stop_time or 0.0)), "fmi3EnterInitializationMode")
            self.check(s.fmi3ExitInitializationMode(self._c), "fmi3ExitInitializationMode")
        finally:
            self._initializing = False
        self.time = float(start_time)
        self.initialized = True
        self._pending.clear()

    def do_step(self, h: float, no_set_prior: bool = True) -> None:
        """fmi3DoStep from `time` by h; fmi3Discard raises `StepDiscarded`."""
        self._live()
        self.check_step_size(h)
        what = f"fmi3DoStep(t = {self.time:.6g}, h = {h:.6g})"
        status = self._raw_do_step(self._c, self.time, h, no_set_prior)
        if status == FMI3_DISCARD:
            raise self.discarded(self.time, what)
        self.check(status, what)
        self.time += h

    def discarded(self, time: float, what: str) -> StepDiscarded:
        """The `StepDiscarded` of a doStep from `time` that returned fmi3Discard, with its
        terminateSimulation and lastSuccessfulTime."""
        terminated, last = self._step_end
        said = [m for s, _, m in self.messages if s == "fmi3Discard"]
        return StepDiscarded(f"{self.instance_name} ({self.path.name}): {what} returned fmi3Discard"
                             + (f" (terminated: {str(terminated).lower()})" if terminated is not None else "")
                             + (f", last successful time {last:.9g} s" if last is not None else "")
                             + (f": {said[-1]}" if said else ""), time, terminated, last)

    def reset(self) -> None:
        self._live()
        self.check(self._slave.dll.fmi3Reset(self._c), "fmi3Reset")
        self.time = 0.0
        self.initialized = False
        self._last_h = None
        self._pending.clear()
        self._step_end = (None, None)

    def get_state(self):
        """A copy of the FMU's state (fmi3GetFMUState); `free_state` it when done."""
        self._live()
        self.require("canGetAndSetFMUstate", "taking its state (fmi3GetFMUState)")
        state = ctypes.c_void_p()
        self.check(self._slave.dll.fmi3GetFMUState(self._c, ctypes.byref(state)), "fmi3GetFMUState")
        self._res.states[state.value] = state
        return state

    def set_state(self, state, time: float) -> None:
        self._live()
        self.require("canGetAndSetFMUstate", "setting its state (fmi3SetFMUState)")
        self.check(self._slave.dll.fmi3SetFMUState(self._c, state), "fmi3SetFMUState")
        self.time = time

    def free_state(self, state) -> None:
        if self.closed or state.value not in self._res.states:
            return
        key = state.value
        self.check(self._slave.dll.fmi3FreeFMUState(self._c, ctypes.byref(state)), "fmi3FreeFMUState")
        del self._res.states[key]

    def serialize_state(self, state) -> bytes:
        self._live()
        self.require("canSerializeFMUstate", "serializing its state (fmi3SerializeFMUState)")
        size = ctypes.c_size_t()
        dll = self._slave.dll
        self.check(dll.fmi3SerializedFMUStateSize(self._c, state, ctypes.byref(size)), "fmi3SerializedFMUStateSize")
        buf = ctypes.create_string_buffer(size.value)
        self.check(dll.fmi3SerializeFMUState(self._c, state, ctypes.cast(buf, ctypes.POINTER(ctypes.c_uint8)), size),
                   "fmi3SerializeFMUState")
        return buf.raw

    def deserialize_state(self, data: bytes):
        self._live()
        self.require("canSerializeFMUstate", "deserializing a state (fmi3DeserializeFMUState)")
        state = ctypes.c_void_p()
        buf = ctypes.create_string_buffer(data, len(data))
        self.check(self._slave.dll.fmi3DeserializeFMUState(self._c, ctypes.cast(buf, ctypes.POINTER(ctypes.c_uint8)),
                                                           len(data), ctypes.byref(state)), "fmi3DeserializeFMUState")
        self._res.states[state.value] = state
        return state
