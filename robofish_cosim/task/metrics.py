"""Swimming metrics: one definition each, used by summaries (summary.json of `robofish
run`, per disturbance phase), the env's `info` and the docs' scripts.

Whole periods.  The metrics that describe progress, sway and energy are taken over the
largest whole number n of CPG periods T = 1/f that fits the window, from its first sample
t0 to t1 = t0 + n T (values at t1 interpolated linearly between samples); over the
window as it is when it is shorter than one period.  Quantities "per period" are taken in
each whole period and averaged.  Samples: arrays over times t whose first entry is the
state at the window's start (the sample before the first step measured).

Metrics (module functions, formula and unit in each docstring):

    net_displacement / net_speed   head displacement over whole periods / their time, m/s
    speed_through_water            the same with the water's own displacement (the current)
                                   taken off: the speed a cost of transport divides by, m/s
    point_lateral_velocity         v + r d at a point d ahead of the head's centre of mass, m/s
    lateral_range_per_period       range of a lateral velocity in each period, averaged, m/s
    yaw_amplitude                  half the range of the heading in each period (turning
                                   taken off), averaged, rad
    tail_excursion                 range of the tail tip's lateral position in each period
                                   (across the path), averaged, m
    strouhal_number                tail excursion * f / speed through the water, 1
    mean_rate                      difference of a running integral over whole periods / time
    cost_of_transport              energy / (m g distance through the water), 1

Per phase (`task.span_metrics.phase_summary`): phases are cut at t = 0, every disturbance's start /
end-of-ramp / end, every scheduled CPG change, and the end of the run.  Inside a phase
the first `settle_periods` periods are skipped (the fish has not settled yet) unless that
would leave less than one period.  Keys (docs/scenarios.md, "summary.json"):

    mean_forward_speed        mean of u, the head's forward velocity (head frame), m/s
    lateral_velocity_range    range of v (head's centre of mass, head frame) per period, m/s
    net_speed                 `net_speed` of the head over ground, m/s
    speed_through_water       `speed_through_water`, m/s
    imu_distance              d of the IMU's point (scenario [summary] imu_distance), m
    lateral_velocity_range_imu  range of v + r d per period at the IMU's point, m/s
    head_yaw_amplitude_deg    `yaw_amplitude` of psi, deg
    tail_excursion            `tail_excursion` of the fin's trailing edge, m
    tail_excursion_body_lengths   tail_excursion / body length (nose to trailing edge, straight)
    strouhal_number           `strouhal_number`
    mean_ground_velocity      mean (vx, vy) in the world frame, m/s
    mean_power                mean mechanical power of the joints (pike.work), W
    mean_joint_power          the same per joint, W (4 values)
    mean_positive_power       mean positive mechanical power (pike.positive_work), W
    mean_dissipated_power     mean power the fish loses to the water (pike.hydro_work), W
    cost_of_transport_mechanical  positive mechanical work / (m g distance through the water)
    cost_of_transport         the electrical one with servos, else the mechanical one; its
                              basis is named by cost_of_transport_basis
                              ("electrical" | "positive_mechanical")
    periods_measured          n, whole periods in the measured window
    distance                  path length of the head over the whole phase, m
    displacement              net (dx, dy) of the head over the whole phase, m

With servos (a scenario's `servo`), from the servos' running integrals:

    mean_electrical_power     the four servos' electrical power drawn, motor losses and
                              standby included (servo.total_electrical_energy), W
    mean_joint_electrical_power   the same per servo (servo.electrical_energy), W
    cost_of_transport_electrical  electrical energy / (m g distance through the water)
    saturation_fraction       per joint, the fraction of the time its servo was at its
                              torque limit (servo.saturated_time)
    max_thermal_load          per joint, the highest winding temperature rise over the
                              window as a fraction of the allowed rise (servo.thermal_load)

Every mean power comes from the FMUs' running integrals (integrated at their internal
step), not from sampled powers: the pike's sampled `power` output is 4.8 % above the
exact mean at the paper's gait at 10 ms (issue 11).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .paper import G

#: The IMU's place in the head by default: its distance ahead of the head's centre of mass
#: along the head axis, m.  The paper puts the IMU "in the head" with the microcontroller
#: and gives no position; 0 (the centre of mass, where the pike's v is) until one is known.
DEFAULT_IMU_DISTANCE = 0.0


def positive_power(torque: np.ndarray, joint_velocity: np.ndarray) -> np.ndarray:
    """Positive mechanical power of the joints, W: the sum over joints of max(tau_i dtheta_i, 0)
    (n x joints in, n out), from sampled signals.  Work the water does on a joint is not
    counted back: a servo's gear does not recover it.  Summaries use the pike's integral of
    the same quantity (pike.positive_work), not this sampled form."""
    return np.sum(np.maximum(np.asarray(torque) * np.asarray(joint_velocity), 0.0), axis=-1)


def cost_of_transport(energy: float, mass: float, distance: float) -> float | None:
    """The one cost of transport of this project: E / (m g d), dimensionless.

    E is the energy spent over the window, J: the electrical energy the servos drew where
    servos are in the loop, else the joints' positive mechanical work (negative joint work
    is not recovered); m the fish's mass, kg; g = 9.81 m/s2; d the distance travelled
    through the water over the window, m (`speed_through_water` times the time: sway is not
    progress, and a fish held in place by a current is not free).  Equal to mean power /
    (m g U).  None when d ~ 0."""
    return float(energy / (mass * G * distance)) if distance > 1e-9 else None


@dataclass(frozen=True)
class Window:
    """Whole periods of a sampled window: from t0 (the first sample) to t1 = t0 + n T, or
    to the last sample when the window is shorter than one period (n = 0)."""

    t0: float
    t1: float
    periods: int
    period: float

    @classmethod
    def of(cls, t: np.ndarray, period: float) -> "Window":
        t = np.asarray(t, float)
        n = int(np.floor((t[-1] - t[0]) / period + 1e-9)) if period > 0 else 0
        return cls(float(t[0]), float(t[0] + n * period) if n else float(t[-1]), n, float(period))

    @property
    def duration(self) -> float:
        return self.t1 - self.t0

    def edges(self) -> list[tuple[float, float]]:
        """(start, end) of each whole period; the window itself when n = 0."""
        if self.periods == 0:
            return [(self.t0, self.t1)]
        return [(self.t0 + k * self.period, self.t0 + (k + 1) * self.period) for k in range(self.periods)]


def _at(t, values, when: float) -> np.ndarray:
    """values (n or n x k) at time `when`, interpolated linearly between samples (as
    np.interp: the end values outside; a sample's own value at its time)."""
    values = np.asarray(values, float)
    if values.ndim == 1:
        return np.asarray(np.interp(when, t, values))
    t = np.asarray(t, float)  # all k columns at once (a window's edges are often samples)
    i = int(np.searchsorted(t, when))
    if i < len(t) and t[i] == when:
        return values[i].copy()
    if i == 0 or i == len(t):
        return values[min(i, len(t) - 1)].copy()
    w = (when - t[i - 1]) / (t[i] - t[i - 1])
    return (1.0 - w) * values[i - 1] + w * values[i]


def _inside(t, a: float, b: float) -> np.ndarray:
    h = 1e-9 * max(1.0, abs(b))
    return (t >= a - h) & (t <= b + h)


def mean_rate(t, cumulative, window: Window) -> float | list[float]:
    """(C(t1) - C(t0)) / (t1 - t0) of a running integral C (n or n x k) over the window:
    a mean power from an energy (J -> W), a time fraction from a time (s -> 1).  A float,
    or a list of k."""
    t = np.asarray(t, float)
    r = (_at(t, cumulative, window.t1) - _at(t, cumulative, window.t0)) / window.duration
    return r.tolist() if r.ndim else float(r)


def thermal_equilibrium(t, thermal_load, time_constants) -> list[float]:
    """Per servo, the thermal load its winding would settle at if the window's gait went
    on: the mean over the window of P_cu / P_cont, the copper loss over the
    continuous-torque loss.  Servo.fmu integrates dL/dt = (q - L) / T_th exactly over each
    step with the step's q = P_cu / P_cont held (fmu_src/servo/doc.md), so from two samples
    a step h apart q = (L1 - L0 e^(-h/T)) / (1 - e^(-h/T)); the mean weighs each step by h.
    t: (n,) s, the first sample at the window's start; thermal_load: (n, k); time_constants:
    k values of T_th, s."""
    t = np.asarray(t, float)
    load = np.asarray(thermal_load, float).reshape(len(t), -1)
    h = np.diff(t)
    keep = h > 0
    decay = np.exp(-h[keep, None] / np.asarray(time_constants, float)[None, :])
    q = (load[1:][keep] - load[:-1][keep] * decay) / (1.0 - decay)
    return (np.sum(q * h[keep, None], axis=0) / np.sum(h[keep])).tolist()


def net_displacement(t, x, y, window: Window) -> np.ndarray:
    """(dx, dy) of the head from t0 to t1, m."""
    t = np.asarray(t, float)
    return np.array([_at(t, x, window.t1) - _at(t, x, window.t0), _at(t, y, window.t1) - _at(t, y, window.t0)])


def net_speed(t, x, y, window: Window) -> float:
    """|head displacement over whole periods| / their time, m/s: what the fish gained,
    whatever its head did on the way (a head yawing in place has net speed 0 however large
    its surge u; a straight translation at u has net speed u)."""
    return float(np.hypot(*net_displacement(t, x, y, window)) / window.duration)


def water_displacement(t, current_x, current_y, window: Window) -> np.ndarray:
    """(dx, dy) the water moved from t0 to t1: the integral of the (uniform) current, m."""
    t = np.asarray(t, float)
    if not (np.any(current_x) or np.any(current_y)):  # still water: nothing to integrate
        return np.zeros(2)
    out = []
    for c in (current_x, current_y):
        inside = _inside(t, window.t0, window.t1)
        ts = np.concatenate([[window.t0], t[inside & (t > window.t0) & (t < window.t1)], [window.t1]])
        out.append(np.trapezoid(np.interp(ts, t, np.asarray(c, float)), ts))
    return np.array(out)


def speed_through_water(t, x, y, current_x, current_y, window: Window) -> float:
    """|head displacement - the water's displacement| / time over whole periods, m/s: the
    net speed relative to the water (equal to `net_speed` in still water)."""
    d = net_displacement(t, x, y, window) - water_displacement(t, current_x, current_y, window)
    return float(np.hypot(*d) / window.duration)


def point_lateral_velocity(v, r, distance: float) -> np.ndarray:
    """Lateral velocity (head frame, to port), m/s, of the point `distance` (m) ahead of the
    head's centre of mass on the head axis: v + r d (v the pike's lateral velocity of the
    head's centre of mass, r its yaw rate, counter-clockwise; rigid-body kinematics)."""
    return np.asarray(v, float) + np.asarray(r, float) * float(distance)


def lateral_range_per_period(t, lateral, window: Window) -> float:
    """Mean over the whole periods of max - min of a lateral velocity in each, m/s (the
    head-swing term of the paper's eq. 14)."""
    t, lateral = np.asarray(t, float), np.asarray(lateral, float)
    return float(np.mean([np.ptp(lateral[_inside(t, a, b)]) for a, b in window.edges()]))


def _detrended(t, values, a: float, b: float) -> tuple[np.ndarray, np.ndarray]:
    """Samples of a signal in [a, b] minus the chord from its value at a to its value at b:
    a periodic signal plus a steady drift (a turn) keeps its periodic part exactly."""
    inside = _inside(t, a, b)
    ts = t[inside]
    va, vb = float(np.interp(a, t, values)), float(np.interp(b, t, values))
    return ts, values[inside] - (va + (vb - va) * (ts - a) / (b - a))


def yaw_amplitude(t, psi, window: Window) -> float:
    """Head yaw amplitude, rad: half of max - min of the heading psi in each whole period
    after the period's steady turn (the chord from its start to its end) is taken off,
    averaged over the periods.  psi = Psi0 + A sin(2 pi f t) + w t gives A."""
    t, psi = np.asarray(t, float), np.asarray(psi, float)
    return float(np.mean([0.5 * np.ptp(_detrended(t, psi, a, b)[1]) for a, b in window.edges()]))


def tail_excursion(t, tip_x, tip_y, x, y, psi, window: Window) -> float:
    """Peak-to-peak lateral excursion of the tail tip, m: in each whole period the tip's
    world position projected on the normal to the head's path in that period (the
    direction of the head's displacement over it; the mean heading where the head did not
    move), its steady drift taken off as in `yaw_amplitude`, max - min, averaged over the
    periods.  The wake width of the Strouhal number."""
    t = np.asarray(t, float)
    tip_x, tip_y, x, y, psi = (np.asarray(a, float) for a in (tip_x, tip_y, x, y, psi))
    out = []
    for a, b in window.edges():
        d = np.array([np.interp(b, t, x) - np.interp(a, t, x), np.interp(b, t, y) - np.interp(a, t, y)])
        if np.hypot(*d) > 1e-9:
            e = d / np.hypot(*d)
        else:
            mean_heading = float(np.mean(psi[_inside(t, a, b)]))
            e = np.array([np.cos(mean_heading), np.sin(mean_heading)])
        lateral = -tip_x * e[1] + tip_y * e[0]
        out.append(np.ptp(_detrended(t, lateral, a, b)[1]))
    return float(np.mean(out))


def strouhal_number(excursion: float, frequency: float, speed: float) -> float | None:
    """St = A f / U, dimensionless: A the tail tip's peak-to-peak excursion (m), f the
    tail-beat frequency (Hz), U the net speed through the water (m/s).  Cruising fish and
    efficient swimmers: about 0.2-0.4 (Triantafyllou et al. 1993; Taylor et al. 2003).
    None when U ~ 0."""
    return float(excursion * frequency / speed) if speed > 1e-9 else None


@dataclass(frozen=True)
class SwimInputs:
    """What `swim_metrics` reads, over a window's samples (the first one at its start).

    t, x, y, psi, u, v, r, vx, vy, current_x, current_y: (n,); tip_x, tip_y: the fin's trailing
    edge in the world, (n,); work, positive_work: the pike's running integrals per joint
    (n, 4), J; hydro_work: (n,), J; electrical_energy: the servos' (n, 4), J, or None
    without servos; saturated_time: (n, 4), s, or None; thermal_load: (n, 4), or None."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    psi: np.ndarray
    u: np.ndarray
    v: np.ndarray
    r: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    current_x: np.ndarray
    current_y: np.ndarray
    tip_x: np.ndarray
    tip_y: np.ndarray
    work: np.ndarray
    positive_work: np.ndarray
    hydro_work: np.ndarray
    electrical_energy: np.ndarray | None = None
    saturated_time: np.ndarray | None = None
    thermal_load: np.ndarray | None = None

    def take(self, index) -> "SwimInputs":
        """The same signals at the samples `index`."""
        return SwimInputs(**{k: None if getattr(self, k) is None else np.asarray(getattr(self, k))[index]
                             for k in self.__dataclass_fields__})


def swim_metrics(s: SwimInputs, frequency: float, mass: float, body_length: float,
                 imu_distance: float = DEFAULT_IMU_DISTANCE) -> dict:
    """The metrics of the module docstring over the whole periods of a window of samples
    (keys as in summaries).  Needs at least two samples.  The reference, window by window and
    period by period, of the one-pass forms: task/span_metrics.py (to the bit, windows of
    any length), task/window_metrics.py (to round-off, at most one period)."""
    period = 1.0 / frequency if frequency > 0 else float(s.t[-1] - s.t[0])
    w = Window.of(s.t, period)
    inside = _inside(np.asarray(s.t, float), w.t0, w.t1)
    through_water = speed_through_water(s.t, s.x, s.y, s.current_x, s.current_y, w)
    excursion = tail_excursion(s.t, s.tip_x, s.tip_y, s.x, s.y, s.psi, w)
    joint_power = mean_rate(s.t, s.work, w)
    positive = float(np.sum(mean_rate(s.t, s.positive_work, w)))
    m = {"mean_forward_speed": float(np.mean(np.asarray(s.u)[inside][1:] if np.sum(inside) > 1 else s.u)),
         "lateral_velocity_range": lateral_range_per_period(s.t, s.v, w),
         "mean_ground_velocity": [float(np.mean(np.asarray(c)[inside][1:] if np.sum(inside) > 1 else c))
                                  for c in (s.vx, s.vy)],
         "net_speed": net_speed(s.t, s.x, s.y, w),
         "speed_through_water": through_water,
         "imu_distance": float(imu_distance),
         "lateral_velocity_range_imu": lateral_range_per_period(s.t, point_lateral_velocity(s.v, s.r, imu_distance), w),
         "head_yaw_amplitude_deg": float(np.degrees(yaw_amplitude(s.t, s.psi, w))),
         "tail_excursion": excursion,
         "tail_excursion_body_lengths": excursion / body_length,
         "strouhal_number": strouhal_number(excursion, frequency, through_water),
         "mean_power": float(np.sum(joint_power)), "mean_joint_power": joint_power,
         "mean_positive_power": positive,
         "mean_dissipated_power": mean_rate(s.t, s.hydro_work, w),
         "cost_of_transport_mechanical": cost_of_transport(positive, mass, through_water),
         "periods_measured": w.periods}
    m["cost_of_transport"], m["cost_of_transport_basis"] = m["cost_of_transport_mechanical"], "positive_mechanical"
    if s.electrical_energy is not None:
        per_servo = mean_rate(s.t, s.electrical_energy, w)
        m["mean_electrical_power"] = float(np.sum(per_servo))
        m["mean_joint_electrical_power"] = per_servo
        m["cost_of_transport_electrical"] = cost_of_transport(m["mean_electrical_power"], mass, through_water)
        m["cost_of_transport"], m["cost_of_transport_basis"] = m["cost_of_transport_electrical"], "electrical"
    if s.saturated_time is not None:
        m["saturation_fraction"] = mean_rate(s.t, s.saturated_time, w)
    if s.thermal_load is not None:
        m["max_thermal_load"] = np.max(np.asarray(s.thermal_load)[inside], axis=0).tolist()
    return m
