"""Turning with joint offsets: steady turning radius and yaw rate against offset (docs/turning.md).

    python -m studies.turning [--out docs]

At the paper's gait (A = [10, 15, 20, 25] deg, lags [30, 15, 15] deg, 1 Hz) a common offset
b is added to the joint angles (theta_i = A_i y_i + b_i, fmu_src/ncpg/doc.md), either on all
four joints (b_i = b) or on the two tail joints only (b_3 = b_4 = b), for b = -20 .. 20 deg.
Each run starts from rest with the offset already commanded, settles for SETTLE_PERIODS
periods and then measures MEASURE_PERIODS whole periods:

    yaw_rate   change of the period-mean heading from the first to the last measured period,
               over the time between them; world frame, psi counter-clockwise from x (rad/s)
    radius     of the least-squares circle through the head origin's path (x, y) over the
               measured whole periods (algebraic fit, refined geometrically); inf when the
               path does not curve (|yaw rate| < 1e-4 rad/s)
    turn       "left" (counter-clockwise, yaw_rate > 0) or "right" (clockwise)

Writes docs/turning_model.csv and docs/turning.png.
"""
from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from robofish_cosim.cosim.fish import PikeSystem
from robofish_cosim.task.command import CPGCommand
from robofish_cosim.task.paper import PAPER_AMPLITUDES_DEG, PAPER_FREQUENCY_HZ, PAPER_PHASE_LAGS_DEG

ROOT = Path(__file__).resolve().parents[1]
OFFSETS = (-20.0, -15.0, -10.0, -7.5, -5.0, -2.5, 0.0, 2.5, 5.0, 7.5, 10.0, 15.0, 20.0)
MODES = {"all joints": (1.0, 1.0, 1.0, 1.0), "tail joints 3-4": (0.0, 0.0, 1.0, 1.0)}
SETTLE_PERIODS, MEASURE_PERIODS = 10, 12
STRAIGHT_YAW_RATE = 1e-4  # rad/s: below this the path is called straight


def fit_circle(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Centre (xc, yc) and radius of the least-squares circle through the points: the
    algebraic (Kasa) fit as the start of a geometric fit (distances to the circle)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    mx, my = x.mean(), y.mean()
    u, v = x - mx, y - my  # centred for conditioning
    A = np.column_stack([u, v, np.ones_like(u)])
    sol, *_ = np.linalg.lstsq(A, u ** 2 + v ** 2, rcond=None)
    uc, vc = sol[0] / 2.0, sol[1] / 2.0
    r0 = np.sqrt(max(sol[2] + uc ** 2 + vc ** 2, 1e-12))
    res = least_squares(lambda p: np.hypot(u - p[0], v - p[1]) - p[2], [uc, vc, r0], x_scale="jac")
    uc, vc, r = res.x
    return float(uc + mx), float(vc + my), float(abs(r))


def offsets_for(mode: str, offset_deg: float) -> tuple[float, ...]:
    return tuple(float(w * offset_deg) for w in MODES[mode])


def measure_turn(fish: PikeSystem, offsets_deg, settle_periods: float = SETTLE_PERIODS,
                 periods: float = MEASURE_PERIODS, amplitudes_deg=PAPER_AMPLITUDES_DEG,
                 frequency: float = PAPER_FREQUENCY_HZ) -> dict:
    """Steady turn from rest at the paper's gait with the given joint offsets (deg)."""
    fish.reset(CPGCommand(tuple(amplitudes_deg), PAPER_PHASE_LAGS_DEG, frequency, tuple(offsets_deg)))
    fish.run_periods(settle_periods, record=False)
    s = fish.run_periods(periods)
    T = len(s.t) * (s.t[1] - s.t[0])
    n = int(round(periods))
    per = np.array_split(s.psi, n)  # whole periods: their means remove the yaw oscillation
    yaw_rate = float((per[-1].mean() - per[0].mean()) / ((n - 1) / frequency))
    if abs(yaw_rate) < STRAIGHT_YAW_RATE:
        xc = yc = float("nan")
        radius = float("inf")
    else:
        xc, yc, radius = fit_circle(s.x, s.y)
    disp = np.hypot(s.x[-1] - s.x[0], s.y[-1] - s.y[0])
    return {"offsets_deg": list(offsets_deg), "yaw_rate": yaw_rate, "yaw_rate_deg": float(np.rad2deg(yaw_rate)),
            "radius": radius, "centre": (xc, yc), "turn": "straight" if radius == float("inf") else
            ("left" if yaw_rate > 0 else "right"), "mean_u": float(np.mean(s.u)),
            "path_speed": float(np.mean(np.hypot(s.vx, s.vy))), "chord_speed": float(disp / T),
            "heading_change_deg": float(np.rad2deg(yaw_rate * T)), "x": s.x, "y": s.y, "psi": s.psi}


def sweep() -> list[dict]:
    rows = []
    with PikeSystem() as fish:
        for mode in MODES:
            for b in OFFSETS:
                m = measure_turn(fish, offsets_for(mode, b))
                rows.append(dict(m, mode=mode, offset=b))
    return rows


def write_csv(rows: list[dict], path: Path) -> None:
    cols = ["mode", "offset", "turn", "radius", "yaw_rate_deg", "mean_u", "path_speed"]
    units = ["", "deg", "", "m", "deg/s", "m/s", "m/s"]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        w.writerow([f"({u})" if u else "" for u in units])
        for r in rows:
            w.writerow([r["mode"], f"{r['offset']:g}", r["turn"], "inf" if np.isinf(r["radius"]) else f"{r['radius']:.4g}",
                        f"{r['yaw_rate_deg']:.4g}", f"{r['mean_u']:.4g}", f"{r['path_speed']:.4g}"])


def plot(rows: list[dict], path: Path) -> None:
    from robofish_cosim.figures import pyplot, write_figure
    plt = pyplot()
    fig, ax = plt.subplots(1, 3, figsize=(16, 5))
    for k, mode in enumerate(MODES):
        rs = [r for r in rows if r["mode"] == mode]
        b = np.array([r["offset"] for r in rs])
        R = np.array([r["radius"] for r in rs])
        for side, lab in ((b < 0, mode), (b > 0, None)):  # no line across b = 0 (radius inf)
            ax[0].semilogy(b[side], R[side], "o-", color=f"C{k}", label=lab)
        ax[1].plot(b, [r["yaw_rate_deg"] for r in rs], "o-", color=f"C{k}", label=mode)
    ax[0].set_xlabel("common offset b (deg)")
    ax[0].set_ylabel("steady turning radius of the head's path (m)")
    ax[0].set_title("turning radius (circle fit over 12 whole periods)")
    ax[1].axhline(0, color="k", lw=0.6)
    ax[1].set_xlabel("common offset b (deg)")
    ax[1].set_ylabel("yaw rate dpsi/dt (deg/s, + = counter-clockwise)")
    ax[1].set_title("yaw rate: a positive offset turns clockwise (right)")
    for a in ax[:2]:
        a.grid(alpha=0.3, which="both")
        a.legend()
    for r in rows:
        if r["mode"] == "all joints" and r["offset"] in (-10.0, -5.0, 0.0, 5.0, 10.0):
            h = r["psi"][:100].mean()  # rotate so that the first period's mean heading is +x
            dx, dy = r["x"] - r["x"][0], r["y"] - r["y"][0]
            ax[2].plot(np.cos(h) * dx + np.sin(h) * dy, -np.sin(h) * dx + np.cos(h) * dy, lw=0.8,
                       label=f"b = {r['offset']:+g} deg")
    ax[2].set_aspect("equal")
    ax[2].set_xlabel("along the first heading (m)")
    ax[2].set_ylabel("to port (m)")
    ax[2].set_title("head paths, all joints: start at 0, first heading along +x")
    ax[2].legend(fontsize=8)
    ax[2].grid(alpha=0.3)
    write_figure(fig, path)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.turning", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default=str(ROOT / "docs"), help="folder for turning_model.csv and turning.png")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = sweep()
    write_csv(rows, out / "turning_model.csv")
    plot(rows, out / "turning.png")
    print(f"{'mode':16} {'offset':>6} {'turn':>8} {'radius':>8} {'yaw':>7} {'u':>6} {'speed':>6}")
    for r in rows:
        print(f"{r['mode']:16} {r['offset']:6.1f} {r['turn']:>8} {r['radius']:8.3f} {r['yaw_rate_deg']:7.2f} "
              f"{r['mean_u']:6.3f} {r['path_speed']:6.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
