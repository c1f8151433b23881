"""The co-simulation behind the env: built on the first reset (from its scenario or servo) and
warmed up, swum, rested and measured window by window, freed on close and never pickled.

Swims, rests and measured windows are generators of `SwimRequest`s and `MetricsRequest`s
(cosim/batch.py): one env drives them alone (`drive`), a batched env drives N envs'
together, so that their fish step in one kernel call per stretch, their windows are
measured in one pass, and each computes exactly what a single env does."""
from __future__ import annotations

from typing import Any

import numpy as np

from ..cosim.batch import MetricsRequest, SwimRequest, drive
from ..cosim.configurations import PAPER
from ..task.metrics import DEFAULT_IMU_DISTANCE, thermal_equilibrium
from ..task.objective import observation_of
from ..task.paper import JOINTS


class EnvCoSimulation:
    """The env's co-simulation: the system it swims, its warm-up, swims, rests and measured
    windows (the class docstring of `PikeNCPGEnv` says what they are).

    A mixin of `PikeNCPGEnv` (envs/pike_ncpg.py): its methods use the env's attributes,
    set in `PikeNCPGEnv.__init__`.
    """

    def system_scenario(self):
        """The `Scenario` this env's system comes from: its scenario (loaded once from a
        file), or one that is only its `servo`; None for the paper's system."""
        sc = self.scenario
        if sc is not None and not hasattr(sc, "disturbances"):
            from ..scenario import load_scenario
            sc = self.scenario = load_scenario(sc)
        if sc is None and (self.servo is not None or self.configuration != PAPER):
            sc = servo_scenario(self.servo, self.configuration)
        return sc

    def _build(self):
        from ..cosim.fish import PikeSystem
        from ..task.command import CPGCommand
        sc = self.system_scenario()
        kwargs: dict[str, Any] = sc.system_arguments() if sc is not None else {}
        if self.comm_step is not None:
            kwargs["comm_step"] = self.comm_step
        kwargs["cpg"] = CPGCommand(self.initial_amplitudes, self.initial_phase_lags, self.frequency)
        system = PikeSystem(pike_parameters=self.pike_parameters, ncpg_parameters=self.ncpg_parameters, **kwargs)
        try:
            from ..cosim.body import BodyGeometry
            half = 0.5 * BodyGeometry.of_system(system).head_length
            if abs(self.metric_imu_distance) > half:
                raise ValueError(f"imu_distance = {self.metric_imu_distance!r}: expected a point within the head, "
                                 f"|d| <= {half:g} m (half the head's length)")  # a warm-up that fails (an FMU refusing a value) frees the co-simulation at once
            if sc is not None and sc.disturbances:
                sc.disturbances.attach(system)
            self._servo_constants = servo_constants(system)
            if self.observe_thermal and self._servo_constants is None:
                raise ValueError("observe_thermal = True: expected servos in the loop, the scenario's system has none")
            if self.protocol == "paper" and self.rest_seconds > 0:
                raise ValueError(f"rest_seconds = {self.rest_seconds!r} with protocol 'paper': a rest needs the "
                                 "'robot' protocol")
            self._swim_time = self._rest_time = 0.0
            self._system = system
            drive(self._swim(self.warmup_periods, record=False))
            obs, metrics = self._measure()
            self._initial = (system.snapshot(), obs, metrics, self._swim_time)
        except BaseException:
            self._system = None
            system.close()
            raise

    def _swim(self, periods: float, record: bool = True):
        """`run_periods` of the system, counted as swimming time (a generator: see the module doc)."""
        s = self._system
        t0 = s.time
        out = yield SwimRequest(s, s.steps_for(periods / s.command.frequency), record)
        self._swim_time += s.time - t0
        return out

    def _thermal_loads(self) -> list[float] | None:
        if self._servo_constants is None:
            return None
        m = self._system.master
        return [float(m.value(f"servo.thermal_load[{i}]")) for i in range(1, JOINTS + 1)]

    def _rest(self, seconds: float):
        """The robot rests: amplitudes 0 (the servos hold the joints straight, the windings
        cool at the model's rate), the lags kept; then the CPG parameters come back.
        Returns info's `rest` (a generator): its seconds and the thermal loads before and after."""
        if seconds <= 0:
            return None
        s = self._system
        t0, before = s.time, self._thermal_loads()
        s.set_cpg(amplitudes_deg=[0.0] * JOINTS)
        yield SwimRequest(s, s.steps_for(seconds), False)
        self._rest_time += s.time - t0
        s.set_cpg(amplitudes_deg=self.amplitudes, phase_lags_deg=self.phase_lags)
        return {"seconds": s.time - t0, "thermal_load_before": before, "thermal_load_after": self._thermal_loads()}

    def _measure(self) -> tuple[np.ndarray, dict[str, float]]:
        """Settle, measure, return the observation and the period's figures."""
        return drive(self._measure_window())

    def _measure_window(self):
        """`_measure` as a generator (see the module doc)."""
        s = self._system
        if self.settle_periods > 0:
            yield from self._swim(self.settle_periods, record=False)
        m = s.master
        t0, before = m.time, m.signals.copy()
        swim = yield from self._swim(self.measure_periods)
        self._last_swim = swim
        mean_u, v_range = float(np.mean(swim.u)), float(np.ptp(swim.v))
        t, rows = np.concatenate([[t0], swim.t]), np.vstack([before, swim.rows])
        window = yield MetricsRequest(s, t, rows, self.metric_imu_distance)
        metrics = {"mean_u": mean_u, "v_range": v_range, **self._window_metrics(window)}
        load = None
        if self._servo_constants is not None:
            index = m.signal_index
            loads = rows[:, [index[f"servo.thermal_load[{i}]"] for i in range(1, JOINTS + 1)]]
            load = [float(x) for x in loads[-1]]
            metrics["thermal_load"] = load
            metrics["thermal_equilibrium"] = thermal_equilibrium(t, loads, self._servo_constants[0])
        metrics["reward"] = self.window_reward(metrics)
        return observation_of(self.amplitudes, self.phase_lags, mean_u, load if self.observe_thermal else None), metrics

    @staticmethod
    def _window_metrics(out: dict[str, Any]) -> dict[str, Any]:
        """What info keeps of `task.metrics.swim_metrics` of the measured window."""
        return {k: v for k, v in out.items() if k not in ("mean_forward_speed", "lateral_velocity_range",
                                                          "mean_ground_velocity", "max_thermal_load")}

    @property
    def metric_imu_distance(self) -> float:
        """The IMU's point of `lateral_velocity_range_imu`: `imu_distance`, else the scenario's."""
        if self.imu_distance is not None:
            return float(self.imu_distance)
        return float(getattr(self.scenario, "imu_distance", DEFAULT_IMU_DISTANCE))

    @property
    def system(self):
        """The co-simulated PikeSystem (built on first reset)."""
        return self._system

    def close(self):
        """Free the snapshots' FMU states and the co-simulation.  Twice is harmless; an
        env never closed is cleaned up when it is collected or the interpreter exits."""
        for snap in (self._initial[0] if self._initial else None, self._best_snapshot):
            if snap is not None:
                snap.free()
        self._initial = None
        self._best_snapshot = None
        self._best_obs = None
        self._best_metrics: dict[str, Any] = {}
        self.best_params = None  # its snapshot is gone: a reset after close starts afresh
        if self._system is not None:
            self._system.close()
            self._system = None
        super().close()

    def __getstate__(self):
        state = self.__dict__.copy()
        for k in ("_system", "_initial", "_best_snapshot", "_best_obs", "_obs", "_last_swim"):
            state[k] = None
        state["best_params"] = None
        return state


def servo_constants(system) -> tuple[list[float], float] | None:
    """The servos' thermal time constants (s, per joint) and their drive's derate_start of
    a built system, from its parameters or Servo.fmu's defaults; None without servos."""
    master = system.master
    if "servo" not in master.names:
        return None
    fmu = master.fmus[master.names.index("servo")]
    given = system.parameters.get("servo", {})

    def value(name: str) -> float:
        return float(given.get(name, fmu.variables[name].start))
    return [value(f"thermal_time_constant[{i}]") for i in range(1, JOINTS + 1)], value("derate_start")


def servo_scenario(servo, configuration: str = PAPER):
    """A scenario that is only the env's `configuration` and `servo` (its system and
    parameters), checked as a scenario file's keys are."""
    from ..scenario import parse_scenario
    doc = {"name": "env servo", "duration": 1.0, "configuration": configuration}
    if servo is not None:
        doc["servo"] = servo
    return parse_scenario(doc, source="env servo")
