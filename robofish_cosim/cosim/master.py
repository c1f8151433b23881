"""A fixed-step co-simulation master over FMI 2.0 and 3.0 (fmu3.py) co-simulation FMUs and connections.

The master owns time.  A communication step from t to t + h

* Gauss-Seidel (default): for each FMU in `order`: set its inputs from the latest values
  (FMUs earlier in the order are already at t + h), pass input derivatives, doStep, read
  its outputs;
* Jacobi: set every FMU's inputs from the values at t, then step all, then read all.

All values live in one numpy array, `signals`, laid out once with each FMU's calls
(wiring.py); values are read and written by name through signal_access.py.  FMUs whose
inputs are all external are set only when an input changed.

The stepping loop (the "kernel") runs uninterrupted up to the next step at which a hook
is due: compiled (native_kernel.py: the same calls in C, bit-identical signals) where
its library is built and every FMU's per-step calls are Real ones, else the Python loop
over the plans (plan.py), with a note saying why once.  Hooks (`add_hook(fn, every=n)`)
run between steps; with none, the kernel runs all the steps in one call.

Snapshots hold every FMU's state (fmi2GetFMUstate), the master's step counter and the
signal values; `restore` rolls the whole system back to one.  While a snapshot is alive
(not freed), doStep passes noSetFMUStatePriorToCurrentPoint = fmi2False, since the
master may still set an FMU back to it; with none, fmi2True.  A snapshot of a system
with an FMU that declares canGetAndSetFMUstate = false is refused (MasterError naming it).

An fmi2Discard from an FMU's doStep ends the run cleanly, as fmpy's simulate_fmu stops:
`step` returns after the last complete communication step (the discarded one too, where
the FMU's fmi2LastSuccessfulTime says it computed it whole) with `end` (a `RunEnd`: which
FMU, the time, its fmi2Terminated and fmi2LastSuccessfulTime) and the rows recorded so
far; stepping on needs a `restore` or `reset`.  Any other failure raises FMUError.
"""
from __future__ import annotations

import weakref
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np

from .fmu import FMU
from .fmu_errors import FMI2_DISCARD, FMI2_STATUS, FMUError
from .fmu_log import claim_logger
from .hooks import Hook, next_stop, run_due_hooks
from .initialization import Initialization
from .native_kernel import choose_kernel, record_fits
from .plan import GAUSS_SEIDEL, SCHEMES, Connection, FMUPlan, MasterError, StepFailed, StringTable, stepping_loop
from .run_end import RunEnd, finish_step
from .signal_access import SignalAccess
from .snapshot import Snapshot
from .wiring import Wiring


class Master(Wiring, SignalAccess, Initialization):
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
        kernel: "auto" (the compiled kernel where it can step these FMUs, else the Python
            loop, saying why once), "native" (the compiled one or MasterError) or
            "python"; default ``$ROBOFISH_KERNEL``, else "auto".

    Attributes: `layout` (a `Layout`: where each value lives in `signals`), `plans` (one
    `FMUPlan` per FMU, in stepping order), `signal_index` ("instance.variable" -> position
    in `signals`, read-only), `kernel` ("native" or "python": what steps) and
    `kernel_reason` (why not the compiled one; "" when it steps).
    """

    def __init__(self, fmus: Mapping[str, FMU], connections: Iterable[Connection | tuple[str, str]],
                 step: float, scheme: str = GAUSS_SEIDEL, order: Sequence[str] | None = None,
                 input_derivatives: bool = True, outputs: Mapping[str, Sequence[str]] | None = None,
                 parameters: Mapping[str, Mapping[str, float]] | None = None, start_time: float = 0.0,
                 kernel: str | None = None):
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
        self._hooks: list[Hook] = []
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
        self._python_kernel: Callable = stepping_loop(self.plans, self.scheme, self.signals, self._der_active,
                                                      self._progress)
        self.native_kernel, self.kernel_reason = choose_kernel(kernel, self.plans, self.scheme, self.signals,
                                                               self._der_active, self._progress)
        native = self.native_kernel
        self.kernel = "native" if native is not None else "python"
        self._kernel: Callable = native if native is not None else self._python_kernel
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

    @property
    def time(self) -> float:
        t, k = self._origin
        return t + (self.step_index - k) * self._step_size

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
        n = self._check_steppable(n, record)
        kernel = self._kernel
        if record is not None and not record_fits(record, len(self.signals)):
            kernel = self._python_kernel  # the compiled kernel writes whole, writable C rows of doubles
        claim_logger()
        h = self._step_size
        t0 = self._first_time()
        if n > 0:
            self._stepped_with = h
        end = self.step_index + n
        done = 0
        try:
            while self.step_index < end:
                m = next_stop(self._hooks, self.step_index, end) - self.step_index
                self._flush_inputs()
                try:  # a hook may have taken or freed a snapshot: the flag is decided per call
                    kernel(self.step_index, m, t0, h, record[done:done + m] if record is not None else None,
                           int(self.no_set_prior))
                except StepFailed as e:
                    return self._step_failed(e, done, record)
                except BaseException:  # Ctrl-C inside the loop
                    self._broken(self._progress[0], "interrupted")
                    raise
                self.step_index += m
                done += m
                run_due_hooks(self._hooks, self)
        finally:
            self._sync_time()
        return done

    def _check_steppable(self, n: int, record: np.ndarray | None) -> int:
        if not self.initialized:
            raise MasterError("initialize() the master before stepping")
        if self.closed:
            raise MasterError("the master is closed")
        if self._inconsistent:
            raise MasterError(f"the last step was cut off ({self._inconsistent}): restore a snapshot or reset first")
        n = int(n)
        if record is not None and (record.shape[0] < n or record.shape[1] != len(self.signals)):
            raise MasterError(f"record has shape {record.shape}: expected ({n}, {len(self.signals)})")
        return n

    def _first_time(self) -> float:
        """t0 of the step times t0 + k h (the origin itself while the step never changed)."""
        t_origin, k_origin = self._origin
        return t_origin - k_origin * self._step_size

    def _step_failed(self, e: StepFailed, done: int, record: np.ndarray | None) -> int:
        """A call failed `e.k` steps into a kernel call made after `done` steps: an
        fmi2Discard ends the run (returns the steps done), anything else raises FMUError."""
        if e.what == "fmi2DoStep" and e.status == FMI2_DISCARD:
            done += e.k
            row = record[done] if record is not None and done < len(record) else None
            return done + int(self._ended(e, row))
        self._broken(e.k, f"{self.names[e.fmu_index]} failed")
        f = self.fmus[e.fmu_index]
        raise FMUError(f"{self.names[e.fmu_index]} ({f.path.name}): {e.what} at t = {self.time:.6g} s "
                       f"returned {FMI2_STATUS[e.status] if e.status < len(FMI2_STATUS) else e.status}: "
                       f"{f.last_error()}") from None

    # ------------------------------------------------------------------ stepping with others (batch.py)

    def stretch_begin(self, n: int, record: np.ndarray | None):
        """The next `n` steps as one stretch of the compiled kernel, to be run with other
        masters' (`native_kernel.step_systems`), then `stretch_end`.  No hook may be due
        before the stretch's last step (batch.py checks)."""
        n = self._check_steppable(n, record)
        if self.native_kernel is None:
            raise MasterError(f"stepping with others needs the compiled kernel: {self.kernel_reason}")
        if next_stop(self._hooks, self.step_index, self.step_index + n) < self.step_index + n:
            raise MasterError("a hook is due inside the stretch: step this master on its own")
        claim_logger()
        if n > 0:
            self._stepped_with = self._step_size
        self._flush_inputs()
        self.native_kernel.completed.value = 0
        return self.native_kernel.stretch(self.step_index, n, self._first_time(), self._step_size, record,
                                          int(self.no_set_prior))

    def stretch_end(self, n: int, record: np.ndarray | None, failure) -> int:
        """After `stretch_begin`'s stretch ran (or did not: a Ctrl-C before its call): count
        the steps the kernel's tally says it did, run the hooks due after it; returns the
        steps done (as `step`)."""
        try:
            if failure.what:
                return self._step_failed(self.native_kernel.failed(failure, 0), 0, record)
            done = self.native_kernel.completed.value
            self.step_index += done
            if done == n:
                run_due_hooks(self._hooks, self)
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
        finished = whole and finish_step(self.plans, self.scheme, self.signals, self._der_active, e.fmu_index, t,
                                         self.step_size, int(self.no_set_prior))
        self._broken(e.k + int(finished), f"{name} ended the run with fmi2Discard at t = {t:.9g} s")
        if finished and row is not None:
            row[:] = self.signals
        self.end = RunEnd(name, "fmi2Discard", self.time, self.step_index, d.terminated, d.last_successful_time,
                          str(d))
        return finished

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

    def add_hook(self, fn: Callable[["Master"], None], every: int = 1, first: int | None = None) -> Hook:
        """Call `fn(master)` between steps: after step `first` (an absolute step index;
        default: `every` steps from now), then every `every` steps (0: only once).
        Returns a handle for `remove_hook`.  After a `restore` the hook fires again at the
        steps it is due from the restored point on."""
        every = int(every)
        if every < 0:
            raise MasterError(f"hook every = {every!r}: expected a whole number of steps >= 0")
        first = self.step_index + max(every, 1) if first is None else int(first)
        hk = Hook(fn, every, first)
        hk.schedule(self.step_index - 1 if first > self.step_index else self.step_index)
        self._hooks.append(hk)
        return hk

    def remove_hook(self, hook: Hook) -> None:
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
        return Snapshot(self)  # (refused for an FMU that declares canGetAndSetFMUstate = false)

    def restore(self, snap: Snapshot) -> None:
        """Roll every FMU and the master back to `snap` (which stays valid)."""
        if self.closed:
            raise MasterError("the master is closed")
        if snap._master is not self:
            raise MasterError("this snapshot belongs to another master")
        if snap.freed:
            raise MasterError("this snapshot has been freed")
        snap.put_back()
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
