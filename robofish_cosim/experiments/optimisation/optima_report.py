"""docs/results.md's report of the optima of one model configuration: mean ± sd and per-seed
tables of the steady and the long swim, sentences computed from the rows (where the optima
lie, whether they saturate the servos, whether the search still climbed), and the
convergence figure of every seed."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ...task.paper import JOINTS, MAX_DEG
from .constraints import BOUND_TOLERANCE_DEG, active_constraints, bound_reasons, on_bound
from .optima import (LONG_SWIM_PERIODS, METHOD_LABELS, METHODS, SUSTAINED_GAIN_MIN, SUSTAINED_SATURATION_MAX,
                     ModelConfiguration, sustained_verdict)


def _vals(rows, key):
    return [r[key] for r in rows if r.get(key) is not None]


def _pm(values, fmt: str) -> str:
    """mean ± standard deviation over the seeds (ddof 1; the value alone for one seed; - for none)."""
    values = [v for v in values if v is not None and np.isfinite(v)]
    if not values:
        return "-"
    if len(values) == 1:
        return format(values[0], fmt)
    return f"{format(float(np.mean(values)), fmt)} ± {format(float(np.std(values, ddof=1)), fmt)}"


def _fmt(x, fmt: str) -> str:
    return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else format(x, fmt)


def _list(xs, fmt: str = ".3g") -> str:
    return "-" if xs is None else "[" + ", ".join(format(float(x), fmt) for x in xs) + "]"


SUMMARY_HEADER = ("method", "amplitudes (deg)", "phase lags (deg)", "amplitudes on the 60 deg bound",
                  "mean u (m/s)", "net speed (m/s)", "range v (m/s)", "head yaw (deg)", "Strouhal number",
                  "electrical P (W)", "positive mech. P (W)",
                  "CoT electrical", "CoT mechanical", "saturation (max joint)", "thermal load, equilibrium (max joint)",
                  "reward (steady)", "best-reward gain in the last third", "wall time (s)")
SEED_HEADER = ("method", "seed", "amplitudes (deg)", "phase lags (deg)", "reached amplitudes (deg)", "mean u (m/s)",
               "net speed (m/s)", "range v (m/s)", "head yaw (deg)", "Strouhal number", "electrical P (W)", "positive mech. P (W)", "CoT electrical",
               "CoT mechanical", "saturation per joint", "thermal load, equilibrium (max joint)", "reward (steady)",
               "reward (search)", "gain last third", "wall time (s)")


def _table(header, rows) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + ["| " + " | ".join(r) + " |" for r in rows]


def summary_table(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Mean ± sd over seeds per method of one configuration's rows."""
    out = []
    for method in METHODS:
        rs = [r for r in rows if r["method"] == method]
        if not rs:
            continue
        amps = " / ".join(_pm([r["amplitudes_deg"][i] for r in rs], ".0f") for i in range(JOINTS))
        lags = " / ".join(_pm([r["phase_lags_deg"][i] for r in rs], ".0f") for i in range(JOINTS - 1))
        bound = sum(on_bound(r["amplitudes_deg"]) for r in rs)
        interior = sum(on_bound(r["amplitudes_deg"]) == 0 for r in rs)
        out.append([METHOD_LABELS[method], amps, lags, f"{bound} of {JOINTS * len(rs)} (interior in {interior} of {len(rs)} seeds)",
                    _pm(_vals(rs, "mean_u"), ".3f"), _pm(_vals(rs, "net_speed"), ".3f"), _pm(_vals(rs, "v_range"), ".3f"),
                    _pm(_vals(rs, "head_yaw_amplitude_deg"), ".1f"), _pm(_vals(rs, "strouhal_number"), ".2f"),
                    _pm(_vals(rs, "mean_electrical_power"), ".2f"), _pm(_vals(rs, "mean_positive_power"), ".2f"),
                    _pm(_vals(rs, "cost_of_transport_electrical"), ".2f"),
                    _pm(_vals(rs, "cost_of_transport_mechanical"), ".2f"),
                    _pm([max(r["saturation_fraction"]) for r in rs if r["saturation_fraction"]], ".2f"),
                    _pm([max(r["thermal_equilibrium"]) for r in rs if r["thermal_equilibrium"]], ".2f"),
                    _pm(_vals(rs, "reward"), ".1f"), _pm(_vals(rs, "gain_last_third"), ".2f"),
                    _pm(_vals(rs, "wall_time"), ".0f")])
    return _table(SUMMARY_HEADER, out)


def seed_table(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    out = []
    for r in rows:
        te = r.get("thermal_equilibrium")
        out.append([METHOD_LABELS.get(r["method"], r["method"]), "-" if r["seed"] is None else str(r["seed"]),
                    _list(r["amplitudes_deg"]), _list(r["phase_lags_deg"]), _list(r["joint_amplitude_deg"]),
                    _fmt(r["mean_u"], ".3f"), _fmt(r["net_speed"], ".3f"), _fmt(r["v_range"], ".3f"),
                    _fmt(r["head_yaw_amplitude_deg"], ".1f"), _fmt(r["strouhal_number"], ".2f"),
                    _fmt(r["mean_electrical_power"], ".2f"), _fmt(r["mean_positive_power"], ".2f"),
                    _fmt(r["cost_of_transport_electrical"], ".2f"), _fmt(r["cost_of_transport_mechanical"], ".2f"),
                    _list(r["saturation_fraction"], ".2f"), "-" if not te else format(max(te), ".2f"),
                    _fmt(r["reward"], ".1f"), _fmt(r["search_reward"], ".1f"), _fmt(r["gain_last_third"], ".2f"),
                    _fmt(r["wall_time"], ".0f")])
    return _table(SEED_HEADER, out)


LONG_SUMMARY_HEADER = ("method", "mean u (m/s)", "net speed (m/s)", "range v (m/s)", "head yaw (deg)",
                       "Strouhal number", "electrical P (W)",
                       "CoT electrical", "saturation (max joint)", "thermal load (max joint)", "reward",
                       "net speed, long / 20-period swim")
LONG_SEED_HEADER = ("method", "seed", "reached amplitudes (deg)", "mean u (m/s)", "net speed (m/s)", "range v (m/s)",
                    "head yaw (deg)", "Strouhal number", "electrical P (W)", "CoT electrical", "saturation per joint",
                    "thermal load per joint", "thermal load, equilibrium (max joint)", "reward",
                    "net speed vs the paper gait's", f"passes (>= +{SUSTAINED_GAIN_MIN:.0%}, saturation <= "
                    f"{SUSTAINED_SATURATION_MAX:.0%})", "on a bound")


def _long(rs, key):
    return [r["long"][key] for r in rs if r.get("long") and r["long"].get(key) is not None]


def long_summary_table(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Mean ± sd over seeds of the long swim (`LONG_SWIM_PERIODS`), per method."""
    out = []
    for method in METHODS:
        rs = [r for r in rows if r["method"] == method and r.get("long")]
        if not rs:
            continue
        ratio = [r["long"]["net_speed"] / r["net_speed"] for r in rs if r["net_speed"] > 1e-9]
        out.append([METHOD_LABELS[method], _pm(_long(rs, "mean_u"), ".3f"), _pm(_long(rs, "net_speed"), ".3f"),
                    _pm(_long(rs, "v_range"), ".3f"), _pm(_long(rs, "head_yaw_amplitude_deg"), ".1f"),
                    _pm(_long(rs, "strouhal_number"), ".2f"), _pm(_long(rs, "mean_electrical_power"), ".2f"),
                    _pm(_long(rs, "cost_of_transport_electrical"), ".2f"),
                    _pm([max(x) for x in _long(rs, "saturation_fraction")], ".2f"),
                    _pm([max(x) for x in _long(rs, "thermal_load")], ".2f"), _pm(_long(rs, "reward"), ".1f"),
                    _pm(ratio, ".2f")])
    return _table(LONG_SUMMARY_HEADER, out)


def long_seed_table(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Per row, the long swim's figures, its net speed against the paper gait's (the row of
    method "initial" in `rows`), whether it passes issue 21's bar, and why it is on a bound."""
    initial = next((r for r in rows if r["method"] == "initial"), None)
    out = []
    for r in rows:
        g = r.get("long")
        if not g:
            continue
        v = sustained_verdict(r, initial) if r["method"] != "initial" else None
        te = g.get("thermal_equilibrium")
        reasons = bound_reasons(r["amplitudes_deg"], r["phase_lags_deg"])
        out.append([METHOD_LABELS.get(r["method"], r["method"]), "-" if r["seed"] is None else str(r["seed"]),
                    _list(g["joint_amplitude_deg"]), _fmt(g["mean_u"], ".3f"), _fmt(g["net_speed"], ".3f"),
                    _fmt(g["v_range"], ".3f"), _fmt(g.get("head_yaw_amplitude_deg"), ".1f"),
                    _fmt(g.get("strouhal_number"), ".2f"), _fmt(g["mean_electrical_power"], ".2f"),
                    _fmt(g["cost_of_transport_electrical"], ".2f"), _list(g["saturation_fraction"], ".2f"),
                    _list(g["thermal_load"], ".2f"), "-" if not te else format(max(te), ".2f"), _fmt(g["reward"], ".1f"),
                    "-" if v is None else f"{v['gain']:+.0%}", "-" if v is None else ("yes" if v["passes"] else "no"),
                    "; ".join(reasons) or "-"])
    return _table(LONG_SEED_HEADER, out)


def findings(config: ModelConfiguration, rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Sentences computed from one configuration's rows: where the optima lie, whether they
    saturate the servos, whether the search was still climbing."""
    lines = []
    for method in METHODS:
        rs = [r for r in rows if r["method"] == method]
        if not rs:
            continue
        n_bound = [on_bound(r["amplitudes_deg"]) for r in rs]
        interior = sum(b == 0 for b in n_bound)
        lags = sum(any(p <= BOUND_TOLERANCE_DEG or p >= MAX_DEG - BOUND_TOLERANCE_DEG for p in r["phase_lags_deg"])
                   for r in rs)
        free = sum(not active_constraints(r["amplitudes_deg"], r["phase_lags_deg"]) for r in rs)
        where = (f"an interior optimum (no amplitude within {BOUND_TOLERANCE_DEG:g} deg of 60 deg) in {interior} of "
                 f"{len(rs)} seeds; {sum(n_bound)} of {JOINTS * len(rs)} amplitudes on the bound; a phase lag on its "
                 f"0 or 60 deg bound in {lags} of {len(rs)} seeds; no parameter on any constraint of the search "
                 f"space (bounds, non-decreasing amplitudes) in {free} of {len(rs)} seeds")
        sat = [max(r["saturation_fraction"]) for r in rs if r["saturation_fraction"]]
        sat_s = f"; the most saturated servo is at its torque limit {np.mean(sat):.0%} of the time on average" if sat else ""
        climbing = sum(r["gain_last_third"] is not None and r["gain_last_third"] > 1.0 for r in rs)
        initial = next((r for r in rows if r["method"] == "initial"), None)
        verdicts = [v for v in (sustained_verdict(r, initial) for r in rs) if v is not None]
        gains = ", ".join(f"{v['gain']:+.0%}" for v in verdicts)
        bar = (f"; over the last minute of a {LONG_SWIM_PERIODS}-period swim {sum(v['passes'] for v in verdicts)} of "
               f"{len(verdicts)} optima beat the paper gait's net speed by at least {SUSTAINED_GAIN_MIN:.0%} with no "
               f"servo saturated more than {SUSTAINED_SATURATION_MAX:.0%} of the time (gain {gains})"
               if verdicts else "")
        longs = [r for r in rs if r.get("long") and r["net_speed"] > 1e-9]
        long_s = (f"; after {LONG_SWIM_PERIODS} periods of swimming the net speed is {np.mean([r['long']['net_speed'] for r in longs]):.3f} m/s "
                  f"({np.mean([r['long']['net_speed'] / r['net_speed'] for r in longs]):.0%} of the 20-period swim's)"
                  if longs else "")
        lines.append(f"- {METHOD_LABELS[method]} in `{config.name}`: {where}{sat_s}{long_s}{bar}; the best reward still rose by more "
                     f"than 1 in the last third of the budget in {climbing} of {len(rs)} seeds.  {best_sentence(rs)}")
    return lines


def best_sentence(rows: Sequence[Mapping[str, Any]]) -> str:
    """Where the best of `rows` (highest steady reward) lies and how it swims."""
    rs = [r for r in rows if r.get("reward") is not None]
    if not rs:
        return ""
    b = max(rs, key=lambda r: r["reward"])
    active = active_constraints(b["amplitudes_deg"], b["phase_lags_deg"])
    where = ("interior (no parameter within {:g} deg of a bound or of the non-decreasing amplitude constraint)"
             .format(BOUND_TOLERANCE_DEG) if not active else
             "on the constraints " + "; ".join(bound_reasons(b["amplitudes_deg"], b["phase_lags_deg"])))
    yaw, st = b.get("head_yaw_amplitude_deg"), b.get("strouhal_number")
    return (f"Highest steady reward ({b['reward']:.1f}): seed {b['seed']}, A = {_list(b['amplitudes_deg'])} deg, "
            f"lags {_list(b['phase_lags_deg'])} deg, {where}; net speed {b['net_speed']:.3f} m/s, head yaw "
            f"{'-' if yaw is None else f'+-{yaw:.1f}'} deg, Strouhal number {_fmt(st, '.2f')}.")


def plot_convergence(rows: Sequence[Mapping[str, Any]], png: str | Path, episode_steps: int) -> Path:
    """Best reward so far against evaluations, per configuration (colour) and method (panel), every seed."""
    from ...figures import pyplot, write_figure
    plt = pyplot()
    configs = list(dict.fromkeys(r["configuration"] for r in rows if r["method"] in METHODS and r.get("curve")))
    methods = [m for m in METHODS if any(r["method"] == m and r.get("curve") for r in rows)] or list(METHODS[:1])
    fig, axes = plt.subplots(1, len(methods), figsize=(5.5 * len(methods), 4), sharey=True, squeeze=False)
    axes = axes[0]
    colours = dict(zip(configs, plt.rcParams["axes.prop_cycle"].by_key()["color"]))
    for ax, method in zip(axes, methods):
        for c in configs:
            for k, r in enumerate(x for x in rows if x["method"] == method and x["configuration"] == c and x.get("curve")):
                step = r["evaluations"] / len(r["curve"]) if r.get("evaluations") else episode_steps
                n = step * (1 + np.arange(len(r["curve"])))
                ax.plot(n, r["curve"], color=colours[c], lw=0.9, alpha=0.8, label=c if k == 0 else None)
        ax.set_title(f"{METHOD_LABELS[method]}: best reward so far, every seed", fontsize=9)
        ax.set_xlabel("evaluations (env steps / objective calls)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("reward (the configuration's: eq. 14 or sustained)")
    return write_figure(fig, png, dpi=100)
