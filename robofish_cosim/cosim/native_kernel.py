"""The compiled stepping kernel (native/stepping_kernel.c, built by `robofish build` into
``fmus/native/stepping_kernel.so``), loaded with ctypes: the master's stretch of steps
between hooks in C, through the same FMU entry points, on the same `signals`.

`native_stepping_loop` returns a kernel with the signature of plan.py's Python
`stepping_loop` (kernel(k0, n, t0, h, rec, no_set_prior) -> n, raising `StepFailed`), or
None and why not: the library is missing, stale (built from another source than the
checkout's), or an FMU needs calls it does not make (non-Real inputs or outputs, an FMI
3.0 FMU).  The
Python loop then runs; `kernel_note` says why once per process and reason.

Python runs only at hooks and every `CHUNK` steps (so that Ctrl-C is seen within a
fraction of a second: the C loop cannot be interrupted); the C loop counts the steps it
completes into a tally the Python side reads, so that an interrupt between two calls
knows exactly how many steps were done.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from .. import paths
from ..errors import InputError
from .plan import JACOBI, FMUPlan, MasterError, StepFailed

#: the kernel's library beside the FMUs (fmu_build/native_kernel.py writes it)
KERNEL_FILE = Path("native") / "stepping_kernel.so"
KERNEL_SOURCE = Path(__file__).resolve().parent / "native" / "stepping_kernel.c"
KERNEL_ABI = 2
#: ``$ROBOFISH_KERNEL``: the master's default kernel, "auto" (compiled where it can), "native" or "python"
ENV_KERNEL = "ROBOFISH_KERNEL"
KERNELS = ("auto", "native", "python")
#: steps per C call at most: Python sees a Ctrl-C between calls
CHUNK = 4096
WHAT = {1: "fmi2SetReal", 2: "fmi2SetRealInputDerivatives", 3: "fmi2DoStep", 4: "fmi2GetReal"}

_P = ctypes.c_void_p
_SIZE = ctypes.c_size_t


class RfEntry(ctypes.Structure):
    _fields_ = [("fmu_index", ctypes.c_int32), ("set_inputs", ctypes.c_int32), ("set_derivatives", ctypes.c_int32),
                ("stepping", ctypes.c_int32), ("component", _P), ("set_real", _P),
                ("set_real_input_derivatives", _P), ("do_step", _P), ("get_real", _P),
                ("gather", _P), ("n_gather", _SIZE), ("gather_buf", _P),
                ("in_vr", _P), ("n_in", _SIZE), ("in_values", _P),
                ("der_vr", _P), ("n_der", _SIZE), ("der_order", _P), ("der_values", _P),
                ("out_vr", _P), ("n_out", _SIZE), ("out_values", _P)]


class RfStretch(ctypes.Structure):
    _fields_ = [("entries", _P), ("n_entries", _SIZE), ("der_active", _P), ("signals", _P), ("n_signals", _SIZE),
                ("k0", ctypes.c_int64), ("n", ctypes.c_int64), ("t0", ctypes.c_double), ("h", ctypes.c_double),
                ("record", _P), ("no_set_prior", ctypes.c_int32), ("completed", _P)]


class RfFailure(ctypes.Structure):
    _fields_ = [("steps_done", ctypes.c_int64), ("fmu_index", ctypes.c_int32), ("what", ctypes.c_int32),
                ("status", ctypes.c_int32)]


_LIBRARIES: dict[tuple[str, int], tuple[ctypes.CDLL | None, str]] = {}
_SAID: set[str] = set()


def kernel_note(reason: str) -> None:
    """Say once per process and reason why the Python loop steps (on stderr)."""
    if reason not in _SAID:
        _SAID.add(reason)
        print(f"note: the master steps in Python: {reason}", file=sys.stderr)


def library_path() -> Path:
    """Where the kernel's library is looked for: beside the FMUs (`paths.fmu_dir()`), else
    in the source checkout's fmus/."""
    path = paths.fmu_dir() / KERNEL_FILE
    root = paths.source_checkout()
    if not path.is_file() and root is not None:
        path = root / "fmus" / KERNEL_FILE
    return path


def load_library() -> tuple[ctypes.CDLL | None, str]:
    """The loaded library and "", or None and why not (once per file version)."""
    path = library_path()
    if not path.is_file():
        return None, f"no compiled kernel {path} (`robofish build` makes it)"
    key = (str(path), path.stat().st_mtime_ns)
    if key not in _LIBRARIES:
        _LIBRARIES[key] = _load(path)
    return _LIBRARIES[key]


def _load(path: Path) -> tuple[ctypes.CDLL | None, str]:
    try:
        lib = ctypes.CDLL(str(path))
        lib.rf_kernel_abi.restype = ctypes.c_int
        lib.rf_kernel_source_sha256.restype = ctypes.c_char_p
    except (OSError, AttributeError) as e:
        return None, f"the compiled kernel {path} does not load ({e})"
    if lib.rf_kernel_abi() != KERNEL_ABI:
        return None, f"the compiled kernel {path} has ABI {lib.rf_kernel_abi()}, expected {KERNEL_ABI}: `robofish build`"
    if KERNEL_SOURCE.is_file():
        built = lib.rf_kernel_source_sha256().decode()
        if built != hashlib.sha256(KERNEL_SOURCE.read_bytes()).hexdigest():
            return None, (f"the compiled kernel {path} was built from another {KERNEL_SOURCE.name}: `robofish build` "
                          "(a process that has loaded it keeps it: start a new one)")
    lib.rf_step.restype = ctypes.c_int
    lib.rf_step.argtypes = [ctypes.POINTER(RfStretch), ctypes.POINTER(RfFailure)]
    lib.rf_step_systems.restype = ctypes.c_int
    lib.rf_step_systems.argtypes = [ctypes.POINTER(RfStretch), ctypes.c_size_t, ctypes.POINTER(RfFailure)]
    return lib, ""


def default_kernel() -> str:
    """The kernel `Master` uses when none is named: ``$ROBOFISH_KERNEL``, else "auto";
    InputError for any other value."""
    value = os.environ.get(ENV_KERNEL, "").strip()
    if value and value not in KERNELS:
        raise InputError(f"${ENV_KERNEL} = {value!r}: expected one of {', '.join(KERNELS)} (or unset: auto)")
    return value or "auto"


def record_fits(rec: np.ndarray, n_signals: int) -> bool:
    """Whether the compiled kernel can write `rec`'s rows: C-contiguous, aligned, writable
    float64 rows of `n_signals` (any other record goes through the Python loop)."""
    return (rec.dtype == np.float64 and rec.ndim == 2 and rec.shape[1] == n_signals and rec.flags.c_contiguous
            and rec.flags.aligned and rec.flags.writeable)


def unsupported(plans: Sequence[FMUPlan]) -> str:
    """Why the C kernel cannot step these plans ("" if it can)."""
    fmi3 = [p.name for p in plans if getattr(p.fmu, "fmi_version", "2.0") != "2.0"]
    if fmi3:
        return (f"{', '.join(fmi3)} {'is an FMI 3.0 FMU' if len(fmi3) == 1 else 'are FMI 3.0 FMUs'} "
                "(the compiled kernel makes FMI 2.0 calls)")
    typed = [p.name for p in plans if p.typed_out or (p.typed_in and p.typed_in_connected)]
    if typed:
        return (f"{', '.join(typed)} {'sets or reads' if len(typed) == 1 else 'set or read'} non-Real variables "
                "every step (the compiled kernel makes Real calls only)")
    wrapped = [p.name for p in plans if not all(isinstance(getattr(p.calls, f), ctypes._CFuncPtr) for f in
                                                ("setReal", "getReal", "doStep", "setRealInputDerivatives"))]
    if wrapped:
        return f"the entry points of {', '.join(wrapped)} are Python functions, not the FMU's C functions"
    return ""


def _address(x) -> int:
    return ctypes.cast(x, _P).value or 0


def _entry(p: FMUPlan, setting: bool, stepping: bool) -> RfEntry:
    c = p.calls
    e = RfEntry()
    e.fmu_index, e.component = p.index, c.component
    e.set_real, e.set_real_input_derivatives = _address(c.setReal), _address(c.setRealInputDerivatives)
    e.do_step, e.get_real = _address(c.doStep), _address(c.getReal)
    e.set_inputs = int(setting and p.connected)
    if e.set_inputs:
        if p.gather is not None:
            e.gather, e.n_gather, e.gather_buf = p.gather.ctypes.data, len(p.gather), p.gather_buf.ctypes.data
        e.in_vr, e.n_in, e.in_values = _address(p.in_vr), p.n_in, _address(p.in_ptr)
    if setting and p.der is not None:
        d = p.der
        e.set_derivatives, e.der_vr, e.n_der, e.der_order, e.der_values = 1, _address(d.vr), d.n, _address(d.order), \
            _address(d.ptr)
    e.stepping = int(stepping)
    if stepping:
        e.out_vr, e.n_out, e.out_values = _address(p.out_vr), p.n_out, _address(p.out_ptr)
    return e


class NativeKernel:
    """The compiled stretch of steps for one master's plans: called as plan.py's kernel;
    `stretch` and `failed` let `step_systems` step several masters in one call."""

    def __init__(self, lib: ctypes.CDLL, plans: Sequence[FMUPlan], scheme: str, signals: np.ndarray,
                 der_active: list[bool], progress: list[int]):
        phases = ((True, True),) if scheme != JACOBI else ((True, False), (False, True))
        entries = [_entry(p, setting, stepping) for setting, stepping in phases for p in plans]
        self.lib = lib
        self._entries = (RfEntry * len(entries))(*entries)
        self._der = (ctypes.c_int32 * max(1, len(plans)))()
        self.der_active, self.progress, self.signals = der_active, progress, signals
        self._plans = plans  # keeps the buffers the entries point into alive
        self._stretch = s = RfStretch()
        s.entries, s.n_entries, s.der_active = ctypes.addressof(self._entries), len(entries), ctypes.addressof(self._der)
        s.signals, s.n_signals = signals.ctypes.data, len(signals)
        self._failure = RfFailure()
        self.completed = ctypes.c_int64(0)  # the C loop's tally of complete steps (see `__call__`)
        s.completed = ctypes.addressof(self.completed)
        self._record = None  # the record being written: kept alive until the next stretch

    def stretch(self, k0: int, n: int, t0: float, h: float, rec: np.ndarray | None, no_set_prior: int) -> RfStretch:
        """This master's next `n` steps as the C kernel takes them."""
        for i, a in enumerate(self.der_active):
            self._der[i] = a
        s = self._stretch
        s.k0, s.n, s.t0, s.h, s.no_set_prior = k0, n, t0, h, no_set_prior
        if rec is None:
            s.record = None
        else:
            if not record_fits(rec, len(self.signals)):
                raise ValueError(f"record rows of shape {rec.shape} ({rec.dtype}): expected C-contiguous, aligned, "
                                 f"writable float64 rows of {len(self.signals)}")
            s.record = rec.ctypes.data
        self._record = rec
        return s

    def failed(self, failure: RfFailure, done: int) -> StepFailed:
        """The StepFailed of a failure `done` steps into the kernel call."""
        if failure.what not in WHAT:
            raise RuntimeError(f"the compiled kernel refused its arguments (what = {failure.what})")
        return StepFailed(done + failure.steps_done, failure.fmu_index, WHAT[failure.what], failure.status)

    def __call__(self, k0: int, n: int, t0: float, h: float, rec: np.ndarray | None, no_set_prior: int) -> int:
        """n steps in calls of at most `CHUNK`; the steps done are the C loop's tally
        (`completed`), which only the C loop writes, so that an exception (Ctrl-C between
        two calls) leaves in progress[0] exactly the steps complete."""
        step, failure, tally = self.lib.rf_step, self._failure, self.completed
        self.progress[0] = 0
        tally.value = 0
        try:
            while tally.value < n:
                done = tally.value
                m = min(CHUNK, n - done)
                s = self.stretch(k0 + done, m, t0, h, rec[done:done + m] if rec is not None else None, no_set_prior)
                if step(ctypes.byref(s), ctypes.byref(failure)):
                    raise self.failed(failure, done)
        except BaseException:
            self.progress[0] = tally.value
            raise
        return n


def native_stepping_loop(plans: Sequence[FMUPlan], scheme: str, signals: np.ndarray, der_active: list[bool],
                         progress: list[int]) -> tuple[NativeKernel | None, str]:
    """The compiled kernel for these plans and "", or None and why the Python loop must step."""
    why = unsupported(plans)
    if why:
        return None, why
    lib, why = load_library()
    if lib is None:
        return None, why
    return NativeKernel(lib, plans, scheme, signals, der_active, progress), ""


def choose_kernel(kernel: str | None, plans: Sequence[FMUPlan], scheme: str, signals: np.ndarray,
                  der_active: list[bool], progress: list[int]) -> tuple[NativeKernel | None, str]:
    """The master's `kernel` argument decided (None: `default_kernel`): the compiled kernel
    and "", or None and why not ("native" then raises MasterError; "auto" says why once)."""
    named = kernel is not None
    kernel = default_kernel() if kernel is None else kernel
    if kernel not in KERNELS:
        raise MasterError(f"kernel = {kernel!r}: expected one of {list(KERNELS)}")
    if kernel == "python":
        return None, "kernel = 'python'" if named else f"${ENV_KERNEL} = 'python'"
    native, why = native_stepping_loop(plans, scheme, signals, der_active, progress)
    if native is None and kernel == "native":
        if named:
            raise MasterError(f"kernel = 'native', but {why}")
        raise InputError(f"${ENV_KERNEL} = 'native', but {why}")
    if native is None:
        kernel_note(why)
    return native, why


def step_systems(kernels: Sequence[NativeKernel], stretches: Sequence[RfStretch], failures=None) -> list[RfFailure]:
    """Step each kernel's stretch in one C call (all kernels from one library); each one's
    failure record (what = 0: no call failed; its tally says how many steps it did) goes to
    `failures` (a ctypes array of RfFailure, allocated here when None) and is returned."""
    n = len(kernels)
    failures = (RfFailure * n)() if failures is None else failures
    array = (RfStretch * n)(*stretches)
    kernels[0].lib.rf_step_systems(array, n, failures)
    return list(failures)
