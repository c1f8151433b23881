"""The steady swim of one parameter set, which every number `robofish train` and `optimize`
report about an optimum comes from (best_params.json, the console, the figures): a fresh
swim from rest, `STEADY_SETTLE_PERIODS` periods settled, `STEADY_MEASURE_PERIODS` measured
(as studies/results.py does), not the optimiser's own reading, which was taken while the swim
still settled from the previous candidate and is kept as `search_reward`; with the paper's
Fig. 7 speed comparison of the initial and the optimised parameters.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ...envs import PikeNCPGEnv
from ...task.paper import PAPER_AMPLITUDES_DEG, PAPER_PHASE_LAGS_DEG

STEADY_SETTLE_PERIODS = 20.0
STEADY_MEASURE_PERIODS = 1.0
#: The steady figures of a parameter set, in best_params.json and on the console.
STEADY_KEYS = ("reward", "mean_u", "v_range", "net_speed", "head_yaw_amplitude_deg", "lateral_velocity_range_imu",
               "strouhal_number", "tail_excursion_body_lengths", "mean_power", "mean_positive_power",
               "mean_dissipated_power", "mean_electrical_power", "saturation_fraction", "thermal_equilibrium",
               "cost_of_transport", "cost_of_transport_basis")


def format_deg(values) -> str:
    """Angles in degrees for the console: one decimal, none when whole."""
    return "[" + ", ".join(f"{float(v):.1f}".removesuffix(".0") for v in values) + "]"


@dataclass
class SteadyWindow:
    """What `steady_window` measured: `metrics`, the env's `info` metrics of the measured
    whole periods (`PikeSystem.window_metrics`: net speed, yaw, Strouhal number, powers
    from the energy integrals, cost of transport, saturation) with `mean_u`, `v_range` and
    `reward` (as an env step pays it); `window`, the measured samples, the first row the
    state at the window's start; `extra`, the samples swum after it (None without extra
    periods); `probed`, what `probe(fish)` returned before the system was closed."""

    metrics: dict[str, Any]
    window: Any
    extra: Any = None
    probed: Any = None


def steady_window(amplitudes_deg, phase_lags_deg, env_kw: dict[str, Any] | None = None,
                  settle_periods: float = STEADY_SETTLE_PERIODS, extra_periods: float = 0.0,
                  probe=None, measure_periods: float = STEADY_MEASURE_PERIODS) -> SteadyWindow:
    """A fresh swim of one parameter set in the env's system (its scenario or named
    configuration, servo, parameters, frequency): from rest, `settle_periods` settled,
    `measure_periods` measured (default `STEADY_MEASURE_PERIODS`), then `extra_periods`
    more for a figure.  With servos the metrics also hold `thermal_load` (at the end) and
    `thermal_equilibrium` (task.metrics.thermal_equilibrium) per joint."""
    from ...cosim.fish import PikeSystem, Swim
    from ...envs.cosimulation import servo_constants
    from ...task.command import CPGCommand
    from ...task.metrics import thermal_equilibrium
    from ...task.paper import JOINTS

    env = PikeNCPGEnv(**(env_kw or {}))  # its settings; it builds no FMU
    try:
        sc = env.system_scenario()
        kwargs: dict[str, Any] = sc.system_arguments() if sc is not None else {}
        if env.comm_step is not None:
            kwargs["comm_step"] = env.comm_step
        kwargs["cpg"] = CPGCommand(tuple(float(a) for a in amplitudes_deg), tuple(float(p) for p in phase_lags_deg),
                                   env.frequency)
        with PikeSystem(pike_parameters=env.pike_parameters, ncpg_parameters=env.ncpg_parameters, **kwargs) as fish:
            if sc is not None and sc.disturbances:
                sc.disturbances.attach(fish)
            fish.run_periods(settle_periods, record=False)
            t0, before = fish.time, fish.master.signals.copy()
            swim = fish.run_periods(measure_periods)
            extra = fish.run_periods(extra_periods) if extra_periods > 0 else None
            imu = env.imu_distance if env.imu_distance is not None else getattr(sc, "imu_distance", None)
            t, rows = np.concatenate([[t0], swim.t]), np.vstack([before, swim.rows])
            metrics = fish.window_metrics(t, rows, *(() if imu is None else (imu,)))
            constants = servo_constants(fish)
            if constants is not None:  # the sustained reward's equilibrium thermal loads, as the env measures them
                index = fish.master.signal_index
                loads = rows[:, [index[f"servo.thermal_load[{i}]"] for i in range(1, JOINTS + 1)]]
                metrics.update(thermal_load=[float(x) for x in loads[-1]],
                               thermal_equilibrium=thermal_equilibrium(t, loads, constants[0]))
                env.use_servo_constants(constants)
            window = Swim(t, rows, fish.master.signal_index)
            probed = probe(fish) if probe is not None else None
    finally:
        env.close()
    metrics.update(mean_u=float(np.mean(swim.u)), v_range=float(np.ptp(swim.v)))
    metrics["reward"] = env.step_reward(metrics)[0]
    return SteadyWindow(metrics, window, extra, probed)


def steady_swim(amplitudes_deg, phase_lags_deg, env_kw: dict[str, Any] | None = None,
                extra_periods: float = 0.0):
    """`steady_window` with `STEADY_SETTLE_PERIODS` settled.  Returns (figures, swim) with
    figures the `STEADY_KEYS` of the measured period and swim the measured plus the extra
    periods (None without extra periods)."""
    s = steady_window(amplitudes_deg, phase_lags_deg, env_kw, extra_periods=extra_periods)
    figures = {k: s.metrics[k] for k in STEADY_KEYS if k in s.metrics}
    if s.extra is None:
        return figures, None
    swim, extra = s.window, s.extra
    t = np.concatenate([swim.t[1:], extra.t])
    signals = {k: np.concatenate([getattr(swim, k)[1:], getattr(extra, k)]) for k in ("u", "v", "power")}
    return figures, dict(signals, t=t)


def steady_record(best: dict, env_kw: dict[str, Any] | None = None) -> dict:
    """`best` (amplitudes_deg, phase_lags_deg, reward of the search, anything else) with
    the steady figures of those parameters in place of the search's (which stays as
    `search_reward`) and how they were measured."""
    figures, _ = steady_swim(best["amplitudes_deg"], best["phase_lags_deg"], env_kw)
    out = {k: v for k, v in best.items() if k not in STEADY_KEYS}
    out.update(figures, search_reward=best.get("reward"),
               measured={"settle_periods": STEADY_SETTLE_PERIODS, "measure_periods": STEADY_MEASURE_PERIODS,
                         "from": "rest, a fresh swim of these parameters"})
    return out


def steady_line(best: dict) -> str:
    """The console's line of a steady record: reward 2 decimals, speeds 3 significant digits."""
    cot = best.get("cost_of_transport")
    return (f"steady swim ({STEADY_SETTLE_PERIODS:g} periods settled, {STEADY_MEASURE_PERIODS:g} measured): "
            f"reward {best['reward']:.2f}, u = {best['mean_u']:#.3g} m/s, v range = {best['v_range']:#.3g} m/s, "
            f"net speed = {best['net_speed']:#.3g} m/s, head yaw = +-{best['head_yaw_amplitude_deg']:.1f} deg, "
            f"P = {best['mean_power']:#.3g} W, cost of transport {'-' if cot is None else f'{cot:#.3g}'}")


def speed_comparison(best: dict, out_png: Path, env_kw: dict[str, Any] | None = None, periods: float = 3.0) -> Path:
    """Fig. 7: u(t), v(t) and the motor power of steady swimming under the initial and the
    optimised parameters (`steady_swim`; the legend's numbers are its measured period)."""
    from ...figures import pyplot, write_figure
    plt = pyplot()
    sets = {"initial": (PAPER_AMPLITUDES_DEG, PAPER_PHASE_LAGS_DEG),
            "optimised": (best["amplitudes_deg"], best["phase_lags_deg"])}
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for (label, (amps, lags)), color in zip(sets.items(), ("tab:blue", "tab:red")):
        m, swim = steady_swim(amps, lags, env_kw, extra_periods=max(periods - STEADY_MEASURE_PERIODS, 0.0))
        t = swim["t"] - swim["t"][0]
        a1.plot(t, swim["u"], color=color, lw=0.9,
                label=f"{label}: A = {format_deg(amps)}, lags = {format_deg(lags)} deg, mean u = {m['mean_u']:.3f} m/s, "
                      f"reward {m['reward']:.2f}")
        a2.plot(t, swim["v"], color=color, lw=0.9, label=f"{label}: range of v = {m['v_range']:.3f} m/s")
        cot = m["cost_of_transport"]
        a3.plot(t, swim["power"], color=color, lw=0.9,
                label=f"{label}: mean P = {m['mean_power']:#.3g} W, cost of transport "
                      f"{'-' if cot is None else f'{cot:#.3g}'}")
    a1.set_ylabel("u (m/s)")
    a2.set_ylabel("v (m/s)")
    a3.set_ylabel("motor power (W)")
    a3.set_xlabel(f"t (s), steady swimming after {STEADY_SETTLE_PERIODS:g} periods (legend: the first period)")
    for a in (a1, a2, a3):
        a.legend(fontsize=7)
    a1.set_title("Fig. 7: forward and lateral head velocity and power, initial vs optimised CPG parameters",
                 fontsize=9)
    return write_figure(fig, out_png, dpi=110)
