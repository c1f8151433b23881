"""The robotic pike swimming under its N-CPG: a system description (cosim/system.py;
`PIKE_NCPG` by default) on the master, with the fish's controls and signals by name.

    with PikeSystem() as fish:                      # opens the built FMUs once
        fish.set_cpg(amplitudes_deg=[10, 15, 20, 25], phase_lags_deg=[30, 15, 15], frequency=1.0)
        fish.run_periods(5)                         # settle
        swim = fish.run_periods(1)                  # measure: arrays over one period
        print(swim.u.mean(), np.ptp(swim.v))
        snap = fish.snapshot(); ...; fish.restore(snap)
        fish.reset()                                # back to t = 0, same instances

Coupling.  The NCPG's `theta[i]`, `dtheta[i]`, `ddtheta[i]` feed the pike's inputs of
the same names; the pike expands the joint motion across a communication step from the
values at the step's start.  The NCPG does not depend on the pike, so the pike must see
the NCPG's values at t, not at t + h: in Gauss-Seidel order the pike steps first, which
makes Gauss-Seidel and Jacobi identical for this system (tested).  `order=("ncpg",
"pike")` hands the pike the NCPG's end-of-step values instead; docs/accuracy.md shows
what that costs.  The water current (`current_x`, `current_y`, world frame) is an
external input of the pike, passed with its time derivatives (the pike declares
canInterpolateInputs).  Any system description with an instance "ncpg" (the N-CPG's
command inputs) and an instance "pike" (the current inputs, the swimming outputs) can
stand in for PIKE_NCPG: other FMUs between or beside them are stepped with the rest.

CPG commands.  `set_cpg` takes degrees and Hz and may be called between any two steps
(the N-CPG keeps theta continuous).  The amplitude the NCPG receives is the commanded one
times the actuator efficiency of that joint (1 by default, lowered by an actuator fault:
the joint reaches only part of its commanded amplitude).
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from .plan import GAUSS_SEIDEL
from .snapshot import Snapshot
from .system import CPG_INPUTS, CURRENT_INPUTS, PIKE_NCPG, SystemDescription
from ..task.command import CPGCommand, cpg_inputs
from ..task.metrics import DEFAULT_IMU_DISTANCE, SwimInputs
from ..task.paper import JOINTS
from ..task.span_metrics import concatenated, spans_metrics
from ..task.window_metrics import whole_periods, window_metrics_dicts

#: Default communication step (s); docs/accuracy.md says why.
DEFAULT_COMM_STEP = 0.01
#: The largest communication step (s) the accuracy study (docs/accuracy.md) measured;
#: scenarios and the env refuse larger ones (at 1 s the fish "swims" backwards).
MAX_COMM_STEP = 0.05
#: The smallest (s): the accuracy study's reference step.  Finer steps add only the
#: master's overhead, and a swimming period's buffers grow as 1/h (at 1 ns, a terabyte).
MIN_COMM_STEP = 1e-4


def comm_step_problem(h) -> str | None:
    """What is wrong with `h` as a scenario's or the env's communication step (None: nothing)."""
    if isinstance(h, bool) or not isinstance(h, (int, float)) or not (h > 0):
        return "a number > 0 (s)"
    if h < MIN_COMM_STEP:
        return (f"a step >= {MIN_COMM_STEP:g} s, the finest the accuracy study measured (docs/accuracy.md; a finer "
                "one only multiplies the work and the memory of a run)")
    if h > MAX_COMM_STEP:
        return (f"a step <= {MAX_COMM_STEP:g} s, the largest the accuracy study supports "
                "(docs/accuracy.md; beyond it the co-simulation error is not measured, and at 1 s it swims backwards)")
    return None


class Swim:
    """Signals recorded over a run: `t` (s, end of each step) and one row per step.

    Attributes by name: x, y, psi, u, v, r, vx, vy, com_x, com_y, power, thrust (1-D),
    torque, theta, dtheta, ddtheta (n x 4), current (n x 2); `signal("pike.u")` for any
    other recorded signal.
    """

    def __init__(self, t: np.ndarray, rows: np.ndarray, index: Mapping[str, int]):
        self.t = t
        self.rows = rows
        self._index = index

    def signal(self, ref: str) -> np.ndarray:
        return self.rows[:, self._index[ref]]

    def __getattr__(self, name: str) -> np.ndarray:
        if name.startswith("_"):
            raise AttributeError(name)
        idx = self.__dict__["_index"]
        if f"pike.{name}" in idx:
            return self.rows[:, idx[f"pike.{name}"]]
        if name in ("torque", "theta", "dtheta", "ddtheta"):
            src = "pike" if name == "torque" else "ncpg"
            return self.rows[:, [idx[f"{src}.{name}[{i}]"] for i in range(1, JOINTS + 1)]]
        if name == "current":
            return self.rows[:, [idx["pike.current_x"], idx["pike.current_y"]]]
        raise AttributeError(f"Swim has no signal '{name}'")

    def __len__(self) -> int:
        return len(self.t)

    def mean_forward_speed(self) -> float:
        return float(np.mean(self.u))

    def lateral_range(self) -> float:
        return float(np.ptp(self.v))


def tail_tip(t: np.ndarray, rows: np.ndarray, index: Mapping[str, int], geometry) -> np.ndarray:
    """World x, y (n x 2) of the fin's trailing edge from a system's recorded rows:
    `body.chain_points` at the pike's joint angles, or at the body's angles from the
    N-CPG's signals where the pike does not record its own."""
    from .body import body_joint_angles, fin_trailing_edge
    joints = lambda ref: rows[:, [index[f"{ref}[{i}]"] for i in range(1, JOINTS + 1)]]  # noqa: E731
    if "pike.joint_angle[1]" in index:
        theta = joints("pike.joint_angle")
    else:
        theta = body_joint_angles(joints("ncpg.theta"), joints("ncpg.dtheta"), joints("ncpg.ddtheta"),
                                  float(t[1] - t[0]) if len(t) > 1 else 0.0)
    return fin_trailing_edge(rows[:, index["pike.x"]], rows[:, index["pike.y"]], rows[:, index["pike.psi"]], theta,
                             geometry)


#: What `swim_inputs` reads: the pike's scalar signals, and the per-joint ones (4 each) by
#: their SwimInputs field (the servo ones where the system has servos)
SWIM_SCALARS = ("x", "y", "psi", "u", "v", "r", "vx", "vy", "current_x", "current_y", "hydro_work")
SWIM_JOINT_ARRAYS = {"work": "pike.work", "positive_work": "pike.positive_work",
                     "electrical_energy": "servo.electrical_energy", "saturated_time": "servo.saturated_time",
                     "thermal_load": "servo.thermal_load"}


def swim_input_signals(index: Mapping[str, int]) -> list[str]:
    """The recorded signals `swim_inputs` (and `tail_tip`) read, of those `index` has: a
    caller that keeps rows for them alone keeps these columns."""
    scalars = {f"pike.{k}" for k in SWIM_SCALARS}
    arrays = set(SWIM_JOINT_ARRAYS.values()) | {"pike.joint_angle"}
    if "pike.joint_angle[1]" not in index:  # tail_tip's angles from the N-CPG's signals
        arrays |= {"ncpg.theta", "ncpg.dtheta", "ncpg.ddtheta"}
    return [n for n in index if n in scalars or n.split("[")[0] in arrays]


def swim_inputs(t: np.ndarray, rows: np.ndarray, index: Mapping[str, int], geometry) -> SwimInputs:
    """The signals `task.metrics.swim_metrics` reads, from a system's recorded rows (first
    row: the state at the window's start): the pose, velocities and current of the pike,
    the fin's trailing edge (`tail_tip`), the pike's energy integrals and, with servos,
    their electrical energy, time at the limit and winding temperature.  `geometry`: the
    `body.BodyGeometry` simulated."""
    joints = lambda ref: rows[:, [index[f"{ref}[{i}]"] for i in range(1, JOINTS + 1)]]  # noqa: E731
    tip = tail_tip(t, rows, index, geometry)
    per_joint = {k: joints(ref) if f"{ref}[1]" in index or ref.startswith("pike.") else None  # servo ones: if any
                 for k, ref in SWIM_JOINT_ARRAYS.items()}
    return SwimInputs(t=np.asarray(t, float), **{k: rows[:, index[f"pike.{k}"]] for k in SWIM_SCALARS},
                      tip_x=tip[:, 0], tip_y=tip[:, 1], **per_joint)


def recorded_swim(master, k0: int, rows: np.ndarray) -> Swim:
    """The `Swim` of `rows` recorded after the steps from step k0 on."""
    t = master.start_time + (k0 + 1 + np.arange(len(rows))) * master.step_size
    return Swim(t, rows, master.signal_index)


def metrics_of_windows(windows: Sequence[tuple["PikeSystem", np.ndarray, np.ndarray, float]]) -> list[dict]:
    """`PikeSystem.window_metrics` of each (system, t, rows, imu_distance): the windows of
    at most one period (a step's measured window) with the same frequency, fish, IMU point
    and number of samples in one pass (task/window_metrics.py), the others (more than one
    period) in one pass of task/span_metrics.py each group, `swim_metrics` to the bit; the
    same figures for a window whatever it is measured with."""
    from .body import BodyGeometry
    out: list[dict | None] = [None] * len(windows)
    groups: dict[tuple, list[int]] = {}
    inputs, facts = [], []  # each window's SwimInputs and (frequency, mass, body length, IMU point)
    for i, (system, t, rows, imu) in enumerate(windows):
        geometry = BodyGeometry.of_system(system)
        inputs.append(swim_inputs(t, rows, system.master.signal_index, geometry))
        facts.append((system.command.frequency, system.fish_mass(), geometry.length, float(imu)))
        missing = tuple(getattr(inputs[-1], k) is None for k in SwimInputs.__dataclass_fields__)
        periods = int(whole_periods(np.asarray(t, float)[None], facts[-1][0])[0])  # one or more: apart
        groups.setdefault((facts[-1], len(t), missing, min(periods, 2)), []).append(i)
    for (fact, *_), members in groups.items():
        got = window_metrics_dicts([inputs[i] for i in members], *fact)
        if got is None:  # more than a period: swim_metrics of each, all in one pass
            joined, first, last = concatenated([inputs[i] for i in members])
            got = spans_metrics(joined, first, last, [fact[0]] * len(members), *fact[1:])
        for n, i in enumerate(members):
            out[i] = got[n]
    return out


class PikeSystem:
    """A system description with a pike and an N-CPG, coupled on a `Master`; constructed
    once, reset or restored after.

    Args:
        comm_step: communication step (s), a multiple of every FMU's `dt`.
        scheme: "gauss-seidel" (default) or "jacobi".
        order: Gauss-Seidel order (default: the description's); ("ncpg", "pike") hands the
            pike the CPG's end-of-step values (see the module docstring).
        input_derivatives: pass the current's time derivatives to the pike.
        pike_parameters, ncpg_parameters: FMU parameter overrides by variable name.
        parameters: overrides for any instance by name (merged with the two above).
        cpg: the CPG command at t = 0 (default: the paper's initial parameters).
        pike_fmu, ncpg_fmu: FMU files for the two instances (default: the description's,
            i.e. the built ones); each must be the model of its role, else FMUError.
        description: the system (default `PIKE_NCPG`); it needs instances "pike" and "ncpg".

    Use it as a context manager (or call `close()`); whatever fails during construction
    frees what was made, and a system nobody closes is cleaned up by its FMUs when it is
    collected or the interpreter exits.
    """

    def __init__(self, comm_step: float = DEFAULT_COMM_STEP, scheme: str = GAUSS_SEIDEL,
                 order: Sequence[str] | None = None, input_derivatives: bool = True,
                 pike_parameters: Mapping[str, float] | None = None,
                 ncpg_parameters: Mapping[str, float] | None = None,
                 cpg: CPGCommand | None = None,
                 pike_fmu: str | Path | None = None, ncpg_fmu: str | Path | None = None,
                 description: SystemDescription = PIKE_NCPG,
                 parameters: Mapping[str, Mapping[str, float]] | None = None):
        missing = {"pike", "ncpg"} - set(description.names)
        if missing:
            raise ValueError(f"system {description.names}: a PikeSystem needs the instances {sorted(missing)}")
        self.description = description = description.with_files({"pike": pike_fmu, "ncpg": ncpg_fmu})
        self.pike_fmu_path = description.fmu("pike").file()
        self.ncpg_fmu_path = description.fmu("ncpg").file()
        self.parameters = {n: dict((parameters or {}).get(n, {})) for n in description.names}
        self.parameters["pike"].update(pike_parameters or {})
        self.parameters["ncpg"].update(ncpg_parameters or {})
        self.pike_parameters = self.parameters["pike"]
        self.ncpg_parameters = self.parameters["ncpg"]
        self.master = description.build(comm_step, scheme, order, input_derivatives, self.parameters)
        try:  # whatever fails on the way (a bad step, a refused parameter) frees what was made
            m = self.master
            self.comm_step = m.step_size
            self.guids = {n: f.guid for n, f in zip(m.names, m.fmus)}
            self._cpg_port = m.input_port("ncpg", list(CPG_INPUTS))
            self._current_port = m.input_port("pike", list(CURRENT_INPUTS))
            self.command = cpg or CPGCommand()
            self.efficiency = np.ones(JOINTS)
            self.reset()
        except BaseException:
            self.master.close()
            raise

    # ------------------------------------------------------------------ state

    def reset(self, cpg: CPGCommand | None = None,
              parameters: Mapping[str, Mapping[str, float]] | None = None) -> None:
        """Back to t = 0 from rest (fmi2Reset + initialization, same instances), with `cpg`
        (default: the command given at construction) and no current, full efficiency.
        `parameters`: new parameter overrides per instance, replacing the old ones (an
        instance not named gets none: fmi2Reset gives every variable its start value back)."""
        if cpg is not None:
            self.command = cpg
        if parameters is not None:
            unknown = set(parameters) - set(self.parameters)
            if unknown:
                raise ValueError(f"parameters for unknown instance(s) {sorted(unknown)}: expected {list(self.parameters)}")
            for n in self.parameters:  # in place: pike_parameters and ncpg_parameters are these dicts
                self.parameters[n].clear()
                self.parameters[n].update(parameters.get(n, {}))
            for n in self.master.names:
                self.master.parameters[n] = dict(self.parameters[n])
        self.efficiency = np.ones(JOINTS)
        self.master.parameters["ncpg"] = dict(self.ncpg_parameters, **self._ncpg_inputs())
        if self.master.initialized:
            self.master.reset()
        else:
            self.master.initialize()

    def snapshot(self) -> Snapshot:
        """The whole system now; `restore` it any number of times, `free()` it when done."""
        snap = self.master.snapshot()
        snap.extra = (self.command, self.efficiency.copy())
        return snap

    def restore(self, snap: Snapshot) -> None:
        self.master.restore(snap)
        self.command, eff = snap.extra
        self.efficiency = eff.copy()

    @property
    def time(self) -> float:
        return self.master.time

    # ------------------------------------------------------------------ inputs

    def _ncpg_inputs(self) -> dict[str, float]:
        c = self.command
        return cpg_inputs(c.amplitudes_deg, c.phase_lags_deg, c.frequency, c.offsets_deg, self.efficiency)

    def set_cpg(self, amplitudes_deg: Sequence[float] | None = None, phase_lags_deg: Sequence[float] | None = None,
                frequency: float | None = None, offsets_deg: Sequence[float] | None = None) -> None:
        """Change the CPG command before the next step (None keeps a value)."""
        c = self.command
        new = CPGCommand(
            tuple(float(x) for x in amplitudes_deg) if amplitudes_deg is not None else c.amplitudes_deg,
            tuple(float(x) for x in phase_lags_deg) if phase_lags_deg is not None else c.phase_lags_deg,
            float(frequency) if frequency is not None else c.frequency,
            tuple(float(x) for x in offsets_deg) if offsets_deg is not None else c.offsets_deg)
        for name, vals, n in (("amplitudes_deg", new.amplitudes_deg, 4), ("phase_lags_deg", new.phase_lags_deg, 3),
                              ("offsets_deg", new.offsets_deg, 4)):
            if len(vals) != n:
                raise ValueError(f"{name} = {list(vals)}: expected {n} values")
        self.command = new
        self._send_cpg()

    def set_actuator_efficiency(self, efficiency: Sequence[float]) -> None:
        """Fraction (0..1) of its commanded amplitude that each joint reaches."""
        eff = np.asarray(efficiency, float)
        if eff.shape != (JOINTS,) or np.any(eff < 0) or np.any(eff > 1):
            raise ValueError(f"efficiency = {efficiency}: expected {JOINTS} values in [0, 1]")
        if not np.array_equal(eff, self.efficiency):
            self.efficiency = eff
            self._send_cpg()

    def _send_cpg(self) -> None:
        self._cpg_port.set(list(self._ncpg_inputs().values()))

    def set_current(self, cx: float, cy: float, dcx: float = 0.0, dcy: float = 0.0,
                    ddcx: float = 0.0, ddcy: float = 0.0) -> None:
        """Water current (m/s, world frame) from now on, with its first and second time
        derivatives (used across the next step when input derivatives are on)."""
        self._current_port.set((cx, cy), (dcx, dcy), (ddcx, ddcy))

    @property
    def current_port(self):
        """Fast handle for hooks: `current_port.set((cx, cy), (dcx, dcy), (ddcx, ddcy))`."""
        return self._current_port

    # ------------------------------------------------------------------ running

    def steps_for(self, duration: float) -> int:
        return int(round(duration / self.comm_step))

    def run(self, duration: float | None = None, steps: int | None = None, record: bool = True) -> Swim | None:
        """Advance by `duration` seconds (or `steps` steps); returns the recorded `Swim`."""
        n = steps if steps is not None else self.steps_for(duration or 0.0)
        if not record:
            self.master.step(n)
            return None
        m = self.master
        rows = np.empty((n, len(m.signals)))
        k0 = m.step_index
        done = m.step(n, record=rows)
        return recorded_swim(m, k0, rows[:done])  # (fewer rows where an FMU ended the run)

    def run_periods(self, periods: float, record: bool = True) -> Swim | None:
        """Advance by `periods` swimming periods of the current frequency."""
        return self.run(periods / self.command.frequency, record=record)

    def add_hook(self, fn, every: int = 1, first: int | None = None):
        """`fn(system)` between steps (see Master.add_hook)."""
        return self.master.add_hook(lambda _m: fn(self), every, first)

    def remove_hook(self, handle) -> None:
        self.master.remove_hook(handle)

    # ------------------------------------------------------------------ facts

    def window_metrics(self, t: np.ndarray, rows: np.ndarray, imu_distance: float = DEFAULT_IMU_DISTANCE) -> dict:
        """`task.metrics.swim_metrics` of a window of this system's recorded rows (the first
        row at the window's start, e.g. `master.signals` before stepping) at the CPG's
        current frequency, with this fish's mass and body length (`metrics_of_windows`)."""
        return metrics_of_windows([(self, t, rows, imu_distance)])[0]

    def fish_mass(self) -> float:
        """Mass of the whole fish (kg), from the pike's parameters."""
        pike = self.master.fmus[self.master.names.index("pike")]
        val = lambda n: float(self.pike_parameters.get(n, pike.variables[n].start))  # noqa: E731
        return val("head_mass") + sum(val(f"link_mass[{i}]") for i in range(1, JOINTS + 1))

    def close(self) -> None:
        """Free the FMU instances, their states (snapshots too) and extracted folders."""
        self.master.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __getstate__(self):
        raise TypeError("a PikeSystem holds FMU instances and cannot be pickled: build it inside each process")
