"""Gymnasium env: tune the N-CPG of the co-simulated robotic pike for speed and a steady head."""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..cosim.configurations import PAPER
from ..task.objective import (DEFAULT_NEGATIVE_SPEED_PENALTY, DEFAULT_POWER_WEIGHT, DEFAULT_SATURATION_LIMIT,
                              DEFAULT_SATURATION_WEIGHT, DEFAULT_STEP_DEG, DEFAULT_THERMAL_WEIGHT,
                              DEFAULT_YAW_WEIGHT, N_ACTIONS, OBS_HIGH, OBS_LOW, THERMAL_OBS_HIGH, action_meaning,
                              apply_action, check_reward_name, feasible)
from ..task.paper import JOINTS, PAPER_AMPLITUDES_DEG, PAPER_FREQUENCY_HZ, PAPER_PHASE_LAGS_DEG
from ..cosim.batch import drive
from .cosimulation import EnvCoSimulation, servo_scenario
from .reset_options import reset_settings
from .rendering import EnvRendering, control_rate
from .scoring import EnvScoring

DEFAULT_SETTLE_PERIODS = 2.0
DEFAULT_MEASURE_PERIODS = 1.0
#: `protocol`: "robot", a reset changes only the CPG parameters; "paper", a reset restores a
#: snapshot of the whole co-simulation (the paper's simulated protocol).
PROTOCOLS = ("robot", "paper")


class PikeNCPGEnv(EnvScoring, EnvCoSimulation, EnvRendering, gym.Env):
    """The robotic pike (Pike.fmu) driven by its N-CPG (NCPG.fmu), co-simulated; the agent
    tunes the CPG's amplitudes and phase lags once per swimming period (paper section 4).

    ## Observation: `Box(8, float32)`, `Box(12, float32)` with `observe_thermal`

    | index | observation | unit | range |
    |---|---|---|---|
    | 0-3 | amplitude of joint 1-4 (head to tail) | deg | 0 .. 60 |
    | 4-6 | phase lag of joint i+1 behind joint i | deg | 0 .. 60 |
    | 7 | mean forward speed u over the measured period | m/s | -2 .. 2 |
    | 8-11 | with `observe_thermal`: thermal load of servo 1-4 at the window's end (the winding's temperature rise / the allowed rise; 1: the torque limit has fallen to the continuous torque) | 1 | 0 .. 2 (Servo.fmu's declared range; clipped) |

    ## Action: `Discrete(15)`

    | action | effect |
    |---|---|
    | 2i, 2i+1 (i = 0..3) | amplitude of joint i+1 up / down by `amplitude_step` |
    | 8+2j, 9+2j (j = 0..2) | phase lag j+1 up / down by `phase_step` |
    | 14 | no change |

    An action that would break the paper's prior knowledge (everything in [0, 60] deg,
    amplitudes non-decreasing from head to tail) leaves the parameters unchanged;
    `info["constraint_violated"]` says so.

    ## Step

    The new parameters go to the N-CPG (which keeps the joint angles continuous), the
    fish swims `settle_periods` periods to settle, then one period is measured.

    ## Reward

    By default (`reward="paper"`) `a * mean(u)^2 - b * range(v)` over the measured period
    (eq. 14; u: head forward speed, v: head lateral velocity at its centre of mass, head
    frame), a = 200, b = 100.  The head-frame u rewards a yawing head (issue 12: at the
    PSO optimum u = 0.585 m/s while the head advances 0.496 m per period), so named
    alternatives (`task.objective.REWARDS`) replace it by the net speed U_net (the head's
    displacement over the measured whole periods / their time, `task.metrics.net_speed`):

    | reward | formula |
    |---|---|
    | "paper" | a mean(u)^2 - b range(v) |
    | "net_speed" | a U_net^2 - b range(v) |
    | "net_speed_yaw" | a U_net^2 - yaw_weight psi_A, psi_A the head yaw amplitude (rad) |
    | "net_speed_power" | a U_net^2 - b range(v) - power_weight P, P the mean electrical power with servos, else the mean positive mechanical power (W) |
    | "sustained" | a U_net^2 - b range(v) - c_th sum_i max(0, L_eq,i - L_0) - c_sat sum_i max(0, s_i - s_0) |

    yaw_weight = 50 /rad and power_weight = 2 /W by default (`task.objective` says why).
    "sustained" charges what the robot pays for a gait it cannot hold: L_eq,i = mean(P_cu,i)
    / P_cont,i, the thermal load servo i's winding settles at if the window's gait goes on
    (P_cont = continuous_torque^2 no_load_speed / stall_torque; `task.metrics.thermal_equilibrium`),
    above L_0 = `thermal_margin` (default: the servo's derate_start, 0.9, where the drive starts
    to lower its torque limit), and s_i, the fraction of the window servo i spent at its torque
    limit, above s_0 = `saturation_limit` (0.2); c_th = `thermal_weight` (30), c_sat =
    `saturation_weight` (50).  Both are properties of the gait, not of how warm the windings
    are, so its reward does not drift as they heat; without servos the penalties are 0 and
    it is "net_speed".  The default reward is "paper" in the paper reproduction
    (configuration "paper") and "sustained" in every other configuration: the realistic
    robot has servos, and a gait that overheats them is not an optimum it can swim.
    Whatever the reward, a negative mean forward speed u gives `negative_speed_penalty`
    instead and ends the episode; the observation is the same 8 numbers.

    ## Info

    `amplitudes_deg`, `phase_lags_deg`, `best_params`, `reward` (before the negative-speed
    penalty), `mean_u` and `v_range` (eq. 14's terms), and the metrics of
    `task.metrics.swim_metrics` over the measured whole periods, as in a run's summary:
    `net_speed`, `speed_through_water` (m/s), `head_yaw_amplitude_deg`,
    `lateral_velocity_range_imu` (m/s, at `imu_distance`), `tail_excursion` (m),
    `tail_excursion_body_lengths`, `strouhal_number`, `mean_power`, `mean_positive_power`,
    `mean_dissipated_power` (W, from the pike's energy integrals), `cost_of_transport` and
    its `cost_of_transport_basis`; with servos also `mean_electrical_power` (W),
    `saturation_fraction`, `thermal_load` (at the window's end) and `thermal_equilibrium` per
    joint.  Always `experiment_time` = `swim_time` + `rest_time`, simulated seconds since the
    experiment began (the first or a seeded reset; the warm-up counts as swimming; under the
    paper's protocol the sum of all the swimming simulated, though its snapshots rewind the
    co-simulation's clock).  A step
    adds `action` and `constraint_violated`; a reset after a rest adds `rest` (its seconds,
    the thermal loads before and after).

    ## Episode end

    `terminated` on a negative mean forward speed; truncation after 30 actions comes from
    the `TimeLimit` of the registered ids (`max_episode_steps=30`): `RoboFish/PikeNCPG-bounded-v0`
    (configuration "bounded") and `RoboFish/PikeNCPG-paper-v0` (the paper reproduction), and
    their older aliases `RoboFish/PikeNCPG-v1` and `-v0` (Gymnasium warns that `-v0` is out of
    date because `-v1` exists: the new ids make no warning).

    ## Reset

    `reset(seed=, options={"to": "best" | "initial", "rest_seconds": s})` (any other key, or
    options that are not a dict, are refused with the known keys): to the best parameters
    recorded so far (the paper's trick, default `reset_to`) or to the initial ones A = [10,
    15, 20, 25] deg, lags [30, 15, 15] deg at 1 Hz.  What else a reset does is the `protocol`:

    - "robot" (the default but in the paper reproduction): what an operator can reset, the
      CPG parameters, and nothing else.  The body, the water and the windings swim on; after
      `rest_seconds` (default `rest_seconds`, 0) of rest if asked (amplitudes 0: the servos
      hold the joints straight and their windings cool at the model's rate, e^(-t/T_th) once
      the tail has stopped), the fish swims `settle_periods` and one period is measured for
      the observation.  Reset-to-best restores parameters, never a state.
    - "paper" (the default of configuration "paper"): a snapshot of the whole co-simulation is
      restored, heat included (the one taken when the best was measured, or after the
      warm-up), as the paper's simulated protocol does; no re-settling.

    The first reset builds the co-simulation and warms it up.  A seeded reset starts a new
    experiment: it forgets the best record and restores the state after the warm-up (a cold
    robot swimming the initial parameters), so that seeded resets are reproducible under both
    protocols.

    ## Arguments

    - `amplitude_step`, `phase_step` (deg, default 5): an action's increment.  Twelve
      steps span the range, so 30 actions reach any point of it from the start.
    - `settle_periods` (default 2): periods swum before measuring.  After a 5 deg change
      the measured reward is then within 0.5 % of its final value (the N-CPG follows an
      amplitude change within 0.2 s, the fish's speed with a time constant of about
      0.3 s, a phase-lag change within about a second).
    - `measure_periods` (default 1): the paper's "one period after the speed settled".
    - `reward` (default: "paper" in configuration "paper", else "sustained"; the table above),
      `reward_a`, `reward_b`, `yaw_weight`, `power_weight`, `thermal_weight`, `thermal_margin`,
      `saturation_weight`, `saturation_limit`, `negative_speed_penalty` (default -100).  An
      unknown reward name is refused with the known ones.
    - `protocol`: "robot" or "paper" (default: "paper" in configuration "paper", else "robot";
      the Reset section); `rest_seconds` (s, default 0, "robot" only): the rest before every
      unseeded reset's episode; `observe_thermal` (default False): the four thermal loads in
      the observation (servos only).
    - `imu_distance` (m): the IMU's point, ahead of the head's centre of mass on its axis,
      of `lateral_velocity_range_imu` (default: the scenario's `[summary] imu_distance`,
      else 0, the centre of mass).
    - `reset_to`: "best" (default) or "initial".
    - `warmup_periods` (default 20): swum once at the initial parameters before the first
      reset, from rest to steady swimming.
    - `frequency` (Hz, default 1), `initial_amplitudes`, `initial_phase_lags` (deg).
    - `scenario`: a scenario file or `Scenario` (FMUs, parameter overrides, comm step,
      disturbances as functions of simulated time); `pike_parameters`, `ncpg_parameters`,
      `comm_step` override it (`comm_step` from `fish.MIN_COMM_STEP` to `fish.MAX_COMM_STEP`, 0.1 to 50 ms).
    - `servo`: None (default: the paper's kinematic joints, its reproduction), a preset
      "ideal" | "standard" | "high_torque" | "hobby", or a dict `{"preset": ..., Servo.fmu parameter:
      value, ...}`: the N-CPG drives the torque-driven pike through four servos
      (cosim/servo_system.py), exactly as a scenario's top-level `servo` key does
      (docs/scenarios.md; validated the same way, a bad value is a ScenarioError).  With a
      scenario, give the servo in the scenario file instead.
    - `configuration`: None or "paper" (default of the class; `RoboFish/PikeNCPG-paper-v0`: the
      paper reproduction, the pike's calibrated defaults with kinematic joints, the paper's
      protocol and reward) or "bounded" (`RoboFish/PikeNCPG-bounded-v0`, the default of the
      CLI: coefficients inside literature bounds, unsteady fin, the standard servo unless
      `servo` says otherwise, the robot's protocol and the sustained reward;
      cosim/configurations.py, docs/calibration.md).  With a scenario, give it in the
      scenario file instead.

    - `render_mode`: None or "rgb_array": `render()` returns a frame (`RENDER_SIZE`, uint8
      RGB), a top view centred on the body: the body outline at the current instant, the
      head's path since the reset, the time, mean speed u, last reward and a scale bar
      (envs/frame.py).  `metadata["render_fps"]`: the control rate (`control_rate`).

    The co-simulation is built on the first reset inside the process that uses the env,
    so the env pickles (an FMU never does) and runs in vector envs.  The guide, with SB3
    and DQN examples: docs/env.md.
    """

    metadata = {"render_modes": ["rgb_array"],  # render_fps of the defaults; `__init__` sets the instance's
                "render_fps": control_rate(PAPER_FREQUENCY_HZ, DEFAULT_SETTLE_PERIODS, DEFAULT_MEASURE_PERIODS)}

    def __init__(self, amplitude_step: float = DEFAULT_STEP_DEG, phase_step: float = DEFAULT_STEP_DEG,
                 settle_periods: float = DEFAULT_SETTLE_PERIODS, measure_periods: float = DEFAULT_MEASURE_PERIODS,
                 reward_a: float = 200.0, reward_b: float = 100.0,
                 negative_speed_penalty: float = DEFAULT_NEGATIVE_SPEED_PENALTY, reset_to: str = "best", warmup_periods: float = 20.0,
                 frequency: float = PAPER_FREQUENCY_HZ,
                 initial_amplitudes: Sequence[float] = PAPER_AMPLITUDES_DEG,
                 initial_phase_lags: Sequence[float] = PAPER_PHASE_LAGS_DEG,
                 scenario: Any = None, pike_parameters: Mapping[str, float] | None = None,
                 ncpg_parameters: Mapping[str, float] | None = None, comm_step: float | None = None,
                 render_mode: str | None = None, servo: str | Mapping[str, Any] | None = None,
                 reward: str | None = None, yaw_weight: float = DEFAULT_YAW_WEIGHT,
                 power_weight: float = DEFAULT_POWER_WEIGHT, imu_distance: float | None = None,
                 configuration: str | None = None, protocol: str | None = None, rest_seconds: float = 0.0,
                 observe_thermal: bool = False, thermal_weight: float = DEFAULT_THERMAL_WEIGHT,
                 thermal_margin: float | None = None, saturation_weight: float = DEFAULT_SATURATION_WEIGHT,
                 saturation_limit: float = DEFAULT_SATURATION_LIMIT):
        super().__init__()
        self._reward = None if reward is None else check_reward_name(reward)
        if protocol is not None and protocol not in PROTOCOLS:
            raise ValueError(f"protocol = {protocol!r}: expected one of {', '.join(repr(p) for p in PROTOCOLS)}")
        self._protocol = protocol
        if isinstance(rest_seconds, bool) or not isinstance(rest_seconds, (int, float)) or not rest_seconds >= 0 \
                or not np.isfinite(rest_seconds):
            raise ValueError(f"rest_seconds = {rest_seconds!r}: expected a finite number of seconds >= 0")
        self.rest_seconds = float(rest_seconds)
        if not isinstance(observe_thermal, bool):
            raise ValueError(f"observe_thermal = {observe_thermal!r}: expected True or False")
        self.observe_thermal = observe_thermal
        for name, v in (("thermal_weight", thermal_weight), ("saturation_weight", saturation_weight),
                        ("saturation_limit", saturation_limit), ("thermal_margin", thermal_margin)):
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0):
                raise ValueError(f"{name} = {v!r}: expected a finite number >= 0")
        self.thermal_weight, self.saturation_weight = float(thermal_weight), float(saturation_weight)
        self.thermal_margin = None if thermal_margin is None else float(thermal_margin)
        self.saturation_limit = float(saturation_limit)
        self.yaw_weight, self.power_weight = float(yaw_weight), float(power_weight)
        if imu_distance is not None and (isinstance(imu_distance, bool) or not isinstance(imu_distance, (int, float))
                                         or not np.isfinite(imu_distance)):
            raise ValueError(f"imu_distance = {imu_distance!r}: expected a finite number of m (ahead of the head's "
                             "centre of mass, within the head)")
        self.imu_distance = imu_distance
        if scenario is not None:
            for what, value in (("servo", servo), ("configuration", configuration)):
                if value is not None:
                    raise ValueError(f"{what} = {value!r} with a scenario: give the {what} in the scenario "
                                     f"(its top-level {what} key)")
        if servo is not None:
            servo = servo if isinstance(servo, str) else dict(servo)
        self.configuration = configuration or PAPER
        if scenario is None and (servo is not None or self.configuration != PAPER):
            servo_scenario(servo, self.configuration)  # a bad value fails here, not at the first reset
        self.servo = servo
        if observe_thermal and scenario is None and servo is None and self.configuration == PAPER:
            raise ValueError("observe_thermal = True in the paper's kinematic system: expected servos in the loop "
                             "(configuration 'bounded', a servo, or a scenario with one)")
        self._init_rendering(render_mode)
        if reset_to not in ("best", "initial"):
            raise ValueError(f"reset_to = {reset_to!r}: expected 'best' or 'initial'")
        if not feasible(initial_amplitudes, initial_phase_lags):
            raise ValueError(f"initial parameters {list(initial_amplitudes)}, {list(initial_phase_lags)} break the "
                             "prior knowledge: expected values in [0, 60] deg, amplitudes non-decreasing")
        for name, v in (("amplitude_step", amplitude_step), ("phase_step", phase_step),
                        ("measure_periods", measure_periods), ("frequency", frequency)):
            if not v > 0:
                raise ValueError(f"{name} = {v}: expected > 0")
        if not settle_periods >= 0:
            raise ValueError(f"settle_periods = {settle_periods}: expected >= 0")
        if comm_step is not None:
            from ..cosim.fish import comm_step_problem
            problem = comm_step_problem(comm_step)
            if problem:
                raise ValueError(f"comm_step = {comm_step!r}: expected {problem}")
        self.amplitude_step, self.phase_step = float(amplitude_step), float(phase_step)
        self.settle_periods, self.measure_periods = float(settle_periods), float(measure_periods)
        self.reward_a, self.reward_b = float(reward_a), float(reward_b)
        self.negative_speed_penalty = float(negative_speed_penalty)
        self.reset_to = reset_to
        self.warmup_periods = float(warmup_periods)
        self.frequency = float(frequency)
        self.metadata = {**type(self).metadata,
                         "render_fps": control_rate(self.frequency, self.settle_periods, self.measure_periods)}
        self.initial_amplitudes = tuple(float(a) for a in initial_amplitudes)
        self.initial_phase_lags = tuple(float(p) for p in initial_phase_lags)
        self.scenario = scenario
        self.pike_parameters = dict(pike_parameters or {})
        self.ncpg_parameters = dict(ncpg_parameters or {})
        self.comm_step = comm_step
        if rest_seconds > 0 and self.scenario is None and self.protocol == "paper":
            raise ValueError(f"rest_seconds = {rest_seconds!r} with protocol 'paper': a rest needs the 'robot' "
                             "protocol (the paper's resets restore a snapshot, heat included)")
        low, high = (OBS_LOW, OBS_HIGH) if not observe_thermal else \
            (np.concatenate([OBS_LOW, np.zeros(JOINTS, np.float32)]), np.concatenate([OBS_HIGH, THERMAL_OBS_HIGH]))
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = spaces.Discrete(N_ACTIONS)
        self._system = None
        self._initial = None          # (snapshot, observation, metrics) at the initial parameters
        self.best_params: dict[str, Any] | None = None
        self._best_snapshot = None
        self._best_obs = None
        self._best_metrics: dict[str, Any] = {}
        self.amplitudes = np.array(self.initial_amplitudes)
        self.phase_lags = np.array(self.initial_phase_lags)
        self._obs = None
        self._last_swim = None
        self._servo_constants = None   # (thermal time constants (s), derate_start) of the servos, None without
        self._swim_time = 0.0          # simulated s swum since the experiment began (warm-up included)
        self._rest_time = 0.0          # simulated s rested since then

    @property
    def model_configuration(self) -> str:
        """The named model configuration of this env's system: its scenario's, else `configuration`."""
        if self.scenario is not None:
            return self.system_scenario().configuration
        return self.configuration

    @property
    def protocol(self) -> str:
        """`protocol`, else the paper's for the paper reproduction (configuration "paper"),
        the robot's for every other configuration."""
        return self._protocol or ("paper" if self.model_configuration == PAPER else "robot")

    @property
    def reward(self) -> str:
        """`reward`, else "paper" (eq. 14) for the paper reproduction (configuration "paper"),
        "sustained" for every other configuration."""
        return self._reward or ("paper" if self.model_configuration == PAPER else "sustained")

    def _info(self, metrics: dict[str, float], **extra) -> dict[str, Any]:
        return {"amplitudes_deg": self.amplitudes.tolist(), "phase_lags_deg": self.phase_lags.tolist(),
                "best_params": dict(self.best_params) if self.best_params else None, **metrics,
                "experiment_time": self._swim_time + self._rest_time, "swim_time": self._swim_time,
                "rest_time": self._rest_time, **extra}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        return drive(self.reset_requests(seed=seed, options=options))

    def reset_requests(self, *, seed: int | None = None, options: dict | None = None):
        """`reset` as a generator of the swims it needs (envs/cosimulation.py's module doc)."""
        to, rest = reset_settings(options, self.reset_to, self.rest_seconds, self.protocol)
        super().reset(seed=seed)
        built = self._system is None
        if built:
            self._build()
        if seed is not None:
            self._forget_best()
        snap, obs, metrics, swum = self._initial
        new_experiment = built or seed is not None
        if new_experiment:
            self._swim_time, self._rest_time = swum, 0.0
        self.amplitudes = np.array(self.initial_amplitudes)
        self.phase_lags = np.array(self.initial_phase_lags)
        if to == "best" and self.best_params is not None:
            self.amplitudes = np.array(self.best_params["amplitudes_deg"])
            self.phase_lags = np.array(self.best_params["phase_lags_deg"])
            if self.protocol == "paper":
                snap, obs, metrics = self._best_snapshot, self._best_obs, self._best_metrics
        if self.protocol == "paper" or new_experiment:
            if not built:
                self._system.restore(snap)
        else:  # the robot swims on: only the CPG parameters change, after a rest if asked
            rested = yield from self._rest(float(rest))
            self._system.set_cpg(amplitudes_deg=self.amplitudes, phase_lags_deg=self.phase_lags)
            obs, metrics = yield from self._measure_window()
            if rested is not None:
                metrics = {**metrics, "rest": rested}
        if self.render_mode is not None:
            m = self._system.master
            self._path = [np.array([[m.value("pike.x"), m.value("pike.y")]])]
        if self.best_params is None:
            self._record_best(metrics, obs)  # the initial parameters are the first best
        self._obs = obs.copy()
        self._last_reward = None
        return obs.copy(), self._info(metrics)

    def step(self, action):
        return drive(self.step_requests(action))

    def step_requests(self, action):
        """`step` as a generator of the swims it needs (envs/cosimulation.py's module doc)."""
        if self._system is None:
            raise RuntimeError("call reset() before step()")
        if not self.action_space.contains(action):
            raise ValueError(f"action {action!r}: expected an integer in [0, {N_ACTIONS - 1}]")
        action = int(action)
        amplitudes, lags, violated = apply_action(self.amplitudes, self.phase_lags, action,
                                                  self.amplitude_step, self.phase_step)
        if not violated:
            self.amplitudes, self.phase_lags = amplitudes, lags
            self._system.set_cpg(amplitudes_deg=self.amplitudes, phase_lags_deg=self.phase_lags)
        obs, metrics = yield from self._measure_window()
        if self.render_mode is not None:
            self._path.append(np.column_stack([self._last_swim.x, self._last_swim.y]))
        reward, terminated = self.step_reward(metrics)
        if not terminated:
            self._record_best(metrics, obs)
        self._obs = obs
        self._last_reward = float(reward)
        return obs, float(reward), bool(terminated), False, self._info(
            metrics, action=action_meaning(action), constraint_violated=violated)
