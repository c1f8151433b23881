"""The pike model against published measurements of robotic fish and fish (docs/validation.md).

    python -m studies.validation [--out docs]

Runs the coupled NCPG + Pike system (the FMUs' default parameters, ideal joints) in steady
swimming and writes

    docs/validation_model.csv   the model's numbers (one row per run)
    docs/validation.png         the model against the transcribed data of docs/data/*.csv

Two sweeps: frequency 0.5 .. 3 Hz at the paper's gait (A = [10, 15, 20, 25] deg, lags
[30, 15, 15] deg), and a common scale 0.25 .. 2.4 on those amplitudes at 1 Hz (2.4 puts
joint 4 at the N-CPG's 60 deg bound).  Each run settles for max(10 periods, 10 s) and
measures 4 whole periods.  Metrics (all over the measured whole periods):

    mean_u          mean of the head-frame surge u (the paper's "forward speed"), m/s
    net_speed       |displacement of the head origin| / time, m/s
    tail_ptp        peak-to-peak lateral excursion of the tail tip (trailing edge of the
                    caudal fin), perpendicular to the net direction of travel, in the world
                    frame, averaged over the periods, m
    strouhal        tail_ptp * f / net_speed
    stride          net_speed / (f L): body lengths travelled per tail beat
    head_yaw        half the peak-to-peak heading per period, deg
    servo_load      max over time and joints of |tau| / tau_stall + |omega| / omega_0, the
                    torque-speed envelope of the standard servo preset (SERVO_PRESETS["standard"]
                    stall_torque and no_load_speed; fmu_src/servo/doc.md, "Presets"); > 1: a
                    servo of that class cannot make the motion

The tail tip is computed from the head pose and the joint angles with the link lengths
and the fin chord sqrt(S / AR) read from the Pike FMU's parameters.

"Servo-limited" (the dashed curves) is not a servo model: at each frequency where the
ideal-joint gait needs servo_load > 1, the amplitude pattern is scaled down (bisection)
until servo_load = 1, i.e. the largest copy of the paper's gait that the standard servo's
torque-speed envelope admits.  A real servo would rather distort the waveform and lag; the
servo FMU (fmu_src/servo/) is the model for that.
"""
from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from robofish_cosim.cosim.body import BodyGeometry, chain_points
from robofish_cosim.cosim.fish import PikeSystem
from robofish_cosim.cosim.servo_system import SERVO_PRESETS
from robofish_cosim.paths import fmu_path
from robofish_cosim.task.command import CPGCommand
from robofish_cosim.task.paper import PAPER_AMPLITUDES_DEG, PAPER_PHASE_LAGS_DEG

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "docs" / "data"

FREQUENCIES = (0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0)
SCALES = (0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0, 2.2, 2.4)
SETTLE_PERIODS, SETTLE_MIN_S, MEASURE_PERIODS = 10, 10.0, 4
#: the servo preset whose torque-speed envelope bounds the gait: stall torque (N m), no-load speed (rad/s)
SERVO_PRESET = "standard"
SERVO_STALL_NM = float(SERVO_PRESETS[SERVO_PRESET]["stall_torque"])
SERVO_OMEGA0 = float(SERVO_PRESETS[SERVO_PRESET]["no_load_speed"])


# ---------------------------------------------------------------------------- geometry

def pike_geometry(path: Path | None = None) -> dict:
    """Head length, link lengths, fin chord and body length (m) from the Pike FMU's parameter
    start values (the values every run here uses), with the geometry itself for `tail_tip`."""
    g = BodyGeometry.of_fmu(path or fmu_path("Pike"))
    return {"head_length": g.head_length, "links": list(g.link_length), "chord": g.fin_chord,
            "body_length": g.length, "geometry": g}


def tail_tip(x, y, psi, theta, geom: dict) -> np.ndarray:
    """World position (n x 2) of the trailing edge of the caudal fin (cosim/body.py's chain)."""
    theta = np.atleast_2d(theta)
    return chain_points(np.atleast_1d(x), np.atleast_1d(y), np.atleast_1d(psi), theta, geom["geometry"])[:, -1]


# ---------------------------------------------------------------------------- metrics

def steady_metrics(swim, frequency: float, geom: dict) -> dict:
    """Metrics of a recorded window of whole periods (see the module docstring)."""
    t = swim.t
    T = t[-1] - t[0] + (t[1] - t[0])
    n_per = int(round(T * frequency))
    disp = np.array([swim.x[-1] - swim.x[0], swim.y[-1] - swim.y[0]])
    # the first sample is one step into the window: add that step's displacement back
    disp += np.array([swim.vx[0], swim.vy[0]]) * (t[1] - t[0])
    net = float(np.hypot(*disp) / T)
    normal = np.array([-disp[1], disp[0]]) / max(np.hypot(*disp), 1e-12)
    tip = tail_tip(swim.x, swim.y, swim.psi, swim.theta, geom)
    lateral = tip @ normal
    per = np.array_split(np.arange(len(t)), n_per)
    ptp = float(np.mean([np.ptp(lateral[i]) for i in per]))
    yaw = float(np.mean([np.ptp(swim.psi[i]) for i in per]) / 2.0)
    load = np.abs(swim.torque) / SERVO_STALL_NM + np.abs(swim.dtheta) / SERVO_OMEGA0
    L = geom["body_length"]
    return {"mean_u": float(np.mean(swim.u)), "net_speed": net, "tail_ptp": ptp,
            "tail_ptp_bl": ptp / L, "strouhal": ptp * frequency / net if net > 1e-9 else float("nan"),
            "stride": net / (frequency * L), "net_speed_bl": net / L, "head_yaw_deg": float(np.rad2deg(yaw)),
            "servo_load": float(load.max()), "max_joint_speed": float(np.abs(swim.dtheta).max()),
            "max_torque": float(np.abs(swim.torque).max())}


def run_gait(fish: PikeSystem, amplitudes_deg, frequency: float, geom: dict,
             lags_deg=PAPER_PHASE_LAGS_DEG, offsets_deg=(0.0, 0.0, 0.0, 0.0)) -> dict:
    """Steady swimming from rest at one gait: settle, then measure whole periods."""
    fish.reset(CPGCommand(tuple(float(a) for a in amplitudes_deg), tuple(float(a) for a in lags_deg),
                          float(frequency), tuple(float(b) for b in offsets_deg)))
    settle = max(SETTLE_PERIODS, np.ceil(SETTLE_MIN_S * frequency))
    fish.run_periods(settle, record=False)
    return steady_metrics(fish.run_periods(MEASURE_PERIODS), frequency, geom)


def servo_limited(fish: PikeSystem, frequency: float, geom: dict, ideal: dict, iterations: int = 8) -> dict:
    """The largest scale s <= 1 of the paper's amplitudes with servo_load <= 1 at `frequency`
    (bisection), and its metrics; the ideal run itself when it already fits."""
    if ideal["servo_load"] <= 1.0:
        return dict(ideal, scale=1.0)
    lo, hi, best = 0.0, 1.0, None
    for _ in range(iterations):
        s = 0.5 * (lo + hi)
        m = run_gait(fish, np.asarray(PAPER_AMPLITUDES_DEG) * s, frequency, geom)
        if m["servo_load"] <= 1.0:
            lo, best = s, dict(m, scale=s)
        else:
            hi = s
    return best if best is not None else {"scale": 0.0}


# ---------------------------------------------------------------------------- data

def read_data(name: str) -> list[dict]:
    with open(DATA / name, newline="") as f:
        return list(csv.DictReader(f))


def datum(rows: list[dict], source_id: str, quantity: str) -> dict:
    for r in rows:
        if r["source_id"] == source_id and r["quantity"] == quantity:
            return r
    raise KeyError(f"{source_id}/{quantity} not in docs/data")


def num(r: dict, key: str = "value") -> float:
    return float(r[key]) if r.get(key, "") not in ("", None) else float("nan")


# ---------------------------------------------------------------------------- main

def sweep(geom: dict) -> list[dict]:
    rows = []
    with PikeSystem() as fish:
        for f in FREQUENCIES:
            ideal = run_gait(fish, PAPER_AMPLITUDES_DEG, f, geom)
            rows.append(dict(ideal, sweep="frequency", frequency=f, scale=1.0, joints="ideal"))
            lim = servo_limited(fish, f, geom, ideal)
            rows.append(dict(lim, sweep="frequency", frequency=f, joints="servo-limited scale"))
        for s in SCALES:
            m = run_gait(fish, np.asarray(PAPER_AMPLITUDES_DEG) * s, 1.0, geom)
            rows.append(dict(m, sweep="amplitude", frequency=1.0, scale=s, joints="ideal"))
    return rows


COLUMNS = ["sweep", "joints", "frequency", "scale", "mean_u", "net_speed", "net_speed_bl", "stride", "tail_ptp",
           "tail_ptp_bl", "strouhal", "head_yaw_deg", "servo_load", "max_joint_speed", "max_torque"]
UNITS = ["", "", "Hz", "1", "m/s", "m/s", "BL/s", "BL per beat", "m", "BL", "1", "deg", "1", "rad/s", "N m"]


def write_model_csv(rows: list[dict], path: Path) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        w.writerow([f"({u})" if u else "" for u in UNITS])
        for r in rows:
            w.writerow([r.get(c, "") if isinstance(r.get(c, ""), str) else f"{r[c]:.4g}" for c in COLUMNS])


def plot(rows: list[dict], geom: dict, path: Path) -> None:
    from robofish_cosim.figures import pyplot, write_figure
    plt = pyplot()
    speeds, strouhal, sources = read_data("robot_speeds.csv"), read_data("strouhal.csv"), read_data("fish_kinematics.csv")
    L = geom["body_length"]
    fr = [r for r in rows if r["sweep"] == "frequency" and r["joints"] == "ideal"]
    fl = [r for r in rows if r["sweep"] == "frequency" and r["joints"] != "ideal" and "net_speed" in r]
    am = [r for r in rows if r["sweep"] == "amplitude"]
    f = np.array([r["frequency"] for r in fr])
    fig, ax = plt.subplots(2, 3, figsize=(16, 9))

    a = ax[0, 0]
    a.plot(f, [r["mean_u"] / L for r in fr], "o-", label="model: mean surge u (ideal joints)")
    a.plot(f, [r["net_speed"] / L for r in fr], "s-", label="model: net speed (ideal joints)")
    a.plot([r["frequency"] for r in fl], [r["net_speed"] / L for r in fl], "s--",
           label=f"model: net speed, amplitude cut to the {SERVO_PRESET} servo's envelope")
    for sid, q, lab in (("berlinger2021", "top_speed_bl", "Finbot top speed (Berlinger 2021; f not in abstract)"),
                        ("li2013", "max_speed_bl", "wire-driven robot fish max (Li 2013)")):
        r = datum(speeds, sid, q)
        a.axhline(num(r), ls=":", color="grey")
        a.text(0.52, num(r) * 1.03, lab, fontsize=7, color="grey")
    a.set_xlabel("tail-beat frequency f (Hz)")
    a.set_ylabel("speed (body lengths / s)")
    a.set_title(f"speed vs frequency, paper's gait (L = {L:.2f} m)")
    a.legend(fontsize=7, loc="lower right")
    a.grid(alpha=0.3)

    a = ax[0, 1]
    a.plot(f, [r["stride"] for r in fr], "s-", label="model: net stride (ideal joints)")
    a.plot([r["frequency"] for r in fl], [r["stride"] for r in fl], "s--", label="model: servo-limited")
    b = datum(sources, "bainbridge1958", "stride_slope_bl_per_beat")
    a.axhline(num(b), color="C3", ls="-.", label="fish, f > 5 Hz: dV/df = 0.75 L (Bainbridge 1958)")
    tb = datum(speeds, "zhu2019", "stride_bl_per_beat_at_fmax")
    a.plot([3.0], [num(tb)], "^", color="C4", label="Tunabot at 15 Hz: 4.0/15 BL per beat (Zhu 2019)")
    a.annotate("(at 15 Hz)", (3.0, num(tb)), textcoords="offset points", xytext=(-40, -12), fontsize=7)
    a.set_ylim(0, 0.9)
    a.set_xlabel("f (Hz)")
    a.set_ylabel("body lengths per tail beat")
    a.set_title("stride length: is speed proportional to frequency?")
    a.legend(fontsize=7)
    a.grid(alpha=0.3)

    a = ax[0, 2]
    a.plot(f, [r["servo_load"] for r in fr], "o-", label="ideal joints, paper's gait")
    a.plot([r["frequency"] for r in fl], [r["scale"] for r in fl], "s--", label="amplitude scale that fits (servo-limited)")
    a.axhline(1.0, color="k", lw=0.8)
    a.set_xlabel("f (Hz)")
    a.set_ylabel(f"{SERVO_PRESET}-servo envelope used  /  scale")
    a.set_title(f"{SERVO_PRESET} servo: max |tau|/{SERVO_STALL_NM:g} N m + |omega|/{SERVO_OMEGA0:.2f} rad/s")
    a.legend(fontsize=7)
    a.grid(alpha=0.3)

    def bands(a):
        tn = datum(strouhal, "floryan2018", "cruising_strouhal_range")
        a.axhspan(num(tn, "low"), num(tn, "high"), color="C2", alpha=0.15,
                  label="animals cruise 0.2-0.4 (Taylor 2003; Floryan 2018)")
        el = datum(strouhal, "eloy2012", "foil_peak_efficiency_range")
        a.axhspan(num(el, "low"), num(el, "high"), color="C2", alpha=0.25,
                  label="flapping-foil peak efficiency 0.25-0.35 (Eloy 2012)")
        x = datum(strouhal, "xiong2022", "strouhal")
        a.axhline(num(x), color="C4", ls=":", label="compliant robot fish, 2.03 BL/s: 0.28 (Xiong 2022)")
        fb = datum(strouhal, "berlinger2021", "min_strouhal")
        a.axhline(num(fb), color="C5", ls=":", label="Finbot, lowest: 0.53 (Berlinger 2021)")

    a = ax[1, 0]
    bands(a)
    a.plot(f, [r["strouhal"] for r in fr], "o-", color="C0", label="model, ideal joints")
    a.plot([r["frequency"] for r in fl], [r["strouhal"] for r in fl], "s--", color="C2", label="model, servo-limited")
    a.set_xlabel("f (Hz)")
    a.set_ylabel("Strouhal number  A_pp f / U_net")
    a.set_title("Strouhal number vs frequency (paper's gait)")
    a.set_ylim(0, 1.6)
    a.legend(fontsize=7)
    a.grid(alpha=0.3)

    s = np.array([r["scale"] for r in am])
    a = ax[1, 1]
    a.plot(s, [r["mean_u"] for r in am], "o-", label="model: mean surge u")
    a.plot(s, [r["net_speed"] for r in am], "s-", label="model: net speed")
    a2 = a.twinx()
    a2.plot(s, [r["tail_ptp_bl"] for r in am], "^-", color="C3", label="model: tail excursion A_pp / L")
    ba = datum(sources, "bainbridge1958", "max_tail_amplitude_bl")
    a2.axhline(num(ba), color="C3", ls="-.", label="fish: max tail amplitude ~L/5 (Bainbridge 1958)")
    a2.set_ylabel("tail excursion (body lengths)", color="C3")
    a.set_xlabel("scale on the paper's amplitudes [10, 15, 20, 25] deg (1 Hz)")
    a.set_ylabel("speed (m/s)")
    a.set_title("speed vs amplitude at 1 Hz")
    h1, l1 = a.get_legend_handles_labels()
    h2, l2 = a2.get_legend_handles_labels()
    a.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper left")
    a.grid(alpha=0.3)

    a = ax[1, 2]
    bands(a)
    a.plot(s, [r["strouhal"] for r in am], "o-", color="C0", label="model, 1 Hz")
    a.set_xlabel("amplitude scale (1 Hz)")
    a.set_ylabel("Strouhal number")
    a.set_title("Strouhal number vs amplitude")
    a.set_ylim(0, 1.6)
    a.legend(fontsize=7)
    a.grid(alpha=0.3)
    write_figure(fig, path)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.validation", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default=str(ROOT / "docs"), help="folder for validation_model.csv and validation.png")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    geom = pike_geometry()
    rows = sweep(geom)
    write_model_csv(rows, out / "validation_model.csv")
    plot(rows, geom, out / "validation.png")
    print(f"body length {geom['body_length']:.3f} m (head {geom['head_length']}, links {geom['links']}, "
          f"fin chord {geom['chord']:.3f})")
    print(f"{'sweep':9} {'joints':20} {'f':>5} {'scale':>5} {'u':>6} {'net':>6} {'BL/s':>5} {'stride':>6} "
          f"{'App/L':>6} {'St':>5} {'yaw':>5} {'servo':>5}")
    for r in rows:
        if "net_speed" not in r:
            continue
        print(f"{r['sweep']:9} {r['joints']:20} {r['frequency']:5.2f} {r['scale']:5.2f} {r['mean_u']:6.3f} "
              f"{r['net_speed']:6.3f} {r['net_speed_bl']:5.2f} {r['stride']:6.3f} {r['tail_ptp_bl']:6.3f} "
              f"{r['strouhal']:5.2f} {r['head_yaw_deg']:5.1f} {r['servo_load']:5.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
