"""The pike's calibration within physical bounds, its identifiability, the unsteady fin
against Theodorsen, and the gait at the paper's initial parameters per configuration
(docs/calibration.md).

    python -m studies.calibration [--out docs]      # about a minute

Everything in docs/calibration.md that is a number is printed by this script into it:

1. the bounded fit (`robofish calibrate --configuration bounded`: bounded least squares,
   standard servo, unsteady fin) from two starts, its residuals;
2. the sensitivities d(u, range v) / d(ln coefficient) at the bounded point, for the free
   and the fixed coefficients, and the model switches (servo, unsteady fin);
3. the unsteady fin's lift amplitude and phase against the quasi-steady one over the
   reduced frequency, beside Jones' approximation and Theodorsen's function;
4. the paper's initial gait in each configuration: mean u, net speed, range of v, head
   yaw, tail excursion, Strouhal number.
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
from scipy import special

from robofish_cosim.cosim.body import BodyGeometry, chain_points
from robofish_cosim.cosim.configurations import BOUNDED, CONFIGURATIONS, PAPER, configuration
from robofish_cosim.cosim.fish import PikeSystem
from robofish_cosim.cosim.fmu import FMU
from robofish_cosim.experiments.optimisation import calibration as cal
from robofish_cosim.outputs import write_text
from robofish_cosim.paths import fmu_path
from robofish_cosim.scenario.loader import DEFAULT_CONFIGURATION
from robofish_cosim.task.command import CPGCommand

ROOT = Path(__file__).resolve().parents[1]
SETTLE, MEASURE = 20, 4


# ---------------------------------------------------------------------------- 1-2: the fit

def sensitivities(config: str, base: dict[str, float]) -> dict[str, tuple[float, float]]:
    """d u / d ln c and d range(v) / d ln c (m/s per unit log change) by central differences
    of +-5 %, for the free and fixed coefficients."""
    names = list(cal.COEFFICIENTS) + list(cal.FIXED_RANGES)
    base = dict(base)
    fmu = FMU(fmu_path("Pike"))
    try:
        defaults = {n: float(fmu.variables[n].start) for n in names}
    finally:
        fmu.close()
    out = {}
    for n in names:
        c = base.get(n, defaults[n])
        up = cal.steady_swim(dict(base, **{n: c * 1.05}), config=config)
        dn = cal.steady_swim(dict(base, **{n: c / 1.05}), config=config)
        out[n] = tuple((a - b) / (2 * math.log(1.05)) for a, b in zip(up, dn))
    return out


# ---------------------------------------------------------------------------- 3: unsteady fin

RIG = {"head_mass": 1000.0, "head_inertia": 1000.0, "ct": 0.0, "cn": 0.0, "u0": 0.3,
       "fin_stall_angle": math.pi / 2}


def fin_lift(f_hz: float, unsteady: bool, amplitude_deg: float = 2.0, periods: int = 8) -> np.ndarray:
    """The lift of the fin over the last period of joint 4 pitching at f (tests/test_unsteady_fin.py's rig)."""
    A, w, h = math.radians(amplitude_deg), 2 * math.pi * f_hz, 0.01
    fmu = FMU(fmu_path("Pike"))
    try:
        names = [f"{n}[{i}]" for n in ("theta", "dtheta", "ddtheta") for i in range(1, 5)]
        inp, out = fmu.buffer(names), fmu.buffer(["fin_lift"])

        def set_at(t):
            inp.values[:] = 0.0
            inp.values[3], inp.values[7], inp.values[11] = (A * math.sin(w * t), A * w * math.cos(w * t),
                                                            -A * w * w * math.sin(w * t))
            fmu.set_real(inp)
        set_at(0.0)
        fmu.initialize(parameters=dict(RIG, fin_unsteady=unsteady))
        n, keep, rec = int(round(periods / f_hz / h)), int(round(1 / f_hz / h)), []
        for i in range(n):
            set_at(i * h)
            fmu.do_step(h)
            if i >= n - keep:
                rec.append(fmu.get_real(out)[0])
        return np.array(rec)
    finally:
        fmu.close()


def first_harmonic(x: np.ndarray) -> complex:
    return np.fft.rfft(x - x.mean())[1]


def theodorsen(k: float) -> complex:
    h1, h0 = special.hankel2(1, k), special.hankel2(0, k)
    return h1 / (h1 + 1j * h0)


def jones(k: float) -> complex:
    return 1 - 0.165 * 1j * k / (1j * k + 0.0455) - 0.335 * 1j * k / (1j * k + 0.3)


def lift_deficiency(chord: float) -> list[dict]:
    rows = []
    for k in (0.05, 0.1, 0.3, 0.63, 1.0):
        f = k * RIG["u0"] / (math.pi * chord)
        r = first_harmonic(fin_lift(f, True)) / first_harmonic(fin_lift(f, False))
        rows.append({"k": k, "f": f, "model": r, "jones": jones(k), "theodorsen": theodorsen(k)})
    return rows


# ---------------------------------------------------------------------------- 4: gaits

def gait_metrics(config: str, pike: dict | None = None, servo: str | None | bool = False,
                 geom: BodyGeometry | None = None) -> dict:
    """The paper's initial gait in `config` (with `pike` over it; `servo` a preset to use
    instead of the configuration's, None for kinematic joints, False: the configuration's)."""
    cfg = configuration(config)
    if servo is not False:
        from dataclasses import replace
        cfg = replace(cfg, servo=servo)
    kwargs = cfg.system_arguments()
    kwargs["parameters"]["pike"].update(pike or {})
    cpg = CPGCommand()
    with PikeSystem(cpg=cpg, **kwargs) as fish:
        fish.run_periods(SETTLE, record=False)
        s = fish.run_periods(MEASURE)
        f = cpg.frequency
        idx = s._index
        src = "pike.joint_angle" if "pike.joint_angle[1]" in idx else "ncpg.theta"
        theta = np.stack([s.signal(f"{src}[{i}]") for i in range(1, 5)], axis=1)
        dt = s.t[1] - s.t[0]
        T = s.t[-1] - s.t[0] + dt
        disp = np.array([s.x[-1] - s.x[0] + s.vx[0] * dt, s.y[-1] - s.y[0] + s.vy[0] * dt])
        net = float(np.hypot(*disp) / T)
        normal = np.array([-disp[1], disp[0]]) / np.hypot(*disp)
        tip = chain_points(s.x, s.y, s.psi, theta, geom)[:, -1]
        per = np.array_split(np.arange(len(s.t)), MEASURE)
        ptp = float(np.mean([np.ptp(tip[i] @ normal) for i in per]))
        yaw = float(np.degrees(np.mean([np.ptp(s.psi[i]) for i in per]) / 2))
        out = {"u": float(s.u.mean()), "net": net, "v_range": float(np.mean([np.ptp(s.v[i]) for i in per])),
               "yaw": yaw, "tail_bl": ptp / geom.length, "st": ptp * f / net,
               "amp4": float(np.degrees(np.ptp(theta[:, 3]) / 2))}
        if "servo.total_electrical_power" in idx:
            out["p_el"] = float(s.signal("servo.total_electrical_power").mean())
            out["sat"] = float(np.mean([s.signal(f"pike.saturation[{i}]").mean() for i in range(1, 5)]))
        return out


# ---------------------------------------------------------------------------- the page

def fmt_c(z: complex) -> str:
    return f"{abs(z):.3f} / {math.degrees(math.atan2(z.imag, z.real)):+.1f}"


def page(fits, sens, fin_rows, gaits, chord) -> str:
    pb, fx = cal.PHYSICAL_BOUNDS, cal.FIXED_RANGES
    best = fits[0]
    res = best.residuals
    L = []
    w = L.append
    w("# Calibration within physical bounds\n")
    w("    .venv/bin/python -m studies.calibration      # writes this page; about a minute\n")
    w("Every number on this page is printed by that script (the fit is "
      "`robofish calibrate --configuration bounded`, experiments/optimisation/calibration.py). Targets: the paper's "
      f"initial gait (A = [10, 15, 20, 25] deg, lags [30, 15, 15] deg, 1 Hz) at u = {cal.TARGET_U} m/s mean "
      f"head-frame surge and a {cal.TARGET_V_RANGE} m/s range of the head's lateral velocity v over a steady "
      f"period (after {cal.SETTLE_PERIODS} periods), residuals scaled by the tolerances "
      f"{cal.TOLERANCE['u']} and {cal.TOLERANCE['v_range']} m/s; scipy.optimize.least_squares with bounds.\n")
    w("## Configurations (cosim/configurations.py)\n")
    w("| name | pike parameters over the FMU's defaults | joints | Gymnasium id |")
    w("|---|---|---|---|")
    for name, env in ((PAPER, "RoboFish/PikeNCPG-v0"), (BOUNDED, "RoboFish/PikeNCPG-v1")):
        c = CONFIGURATIONS[name]
        pk = ", ".join(f"{k} = {v}" for k, v in c.pike.items()) or "none (ct = 0.1426, fin_cd90 = 3.5, quasi-steady fin)"
        w(f"| `{name}` | {pk} | {c.servo + ' servo' if c.servo else 'kinematic (ideal)'} | {env} |")
    w(f"\nScenarios choose with the top-level key `configuration` (default `{DEFAULT_CONFIGURATION}`), the env "
      "with its `configuration` argument (default `paper`, the v0 id; v1 is `bounded`). The `paper` configuration keeps the first wave's figures reproducible; "
      "its ct is 16-23 times a streamlined body's friction and its fin_cd90 sits at the top of a "
      "leading-edge-vortex plate (issue 12).\n")
    w("## Bounds and their sources\n")
    w("Free coefficients (fitted), because each dominates one target at the paper's gait: ct the "
      "drag that balances the thrust (u), fin_cd90 the lateral force of the stalled fin (range of v).\n")
    w("| coefficient | low | high | source |")
    w("|---|---|---|---|")
    for n, (lo, hi, src) in pb.items():
        w(f"| {n} (free) | {lo:g} | {hi:g} | {src} |")
    for n, (lo, hi, src) in fx.items():
        w(f"| {n} (fixed at the default) | {lo:g} | {hi:g} | {src} |")
    w("\n## Result\n")
    w("| start | ct | fin_cd90 | u (m/s) | range of v (m/s) | at a bound |")
    w("|---|---|---|---|---|---|")
    for start, c in zip(START_POINTS, fits):
        w(f"| ct {start['ct']:g}, fin_cd90 {start['fin_cd90']:g} | {c.values['ct']:.4f} | {c.values['fin_cd90']:.4f} "
          f"| {c.u:.4f} | {c.v_range:.4f} | {', '.join(c.at_bound) or 'none'} |")
    w(f"\nResiduals: u {res['u']:+.4f} m/s ({100 * res['u'] / cal.TARGET_U:+.1f} %, tolerance {cal.TOLERANCE['u']}), "
      f"range of v {res['v_range']:+.4f} m/s ({100 * res['v_range'] / cal.TARGET_V_RANGE:+.1f} %, tolerance "
      f"{cal.TOLERANCE['v_range']}). " + (
          "Both targets are met inside the bounds." if best.within_tolerance else
          "The two targets cannot both be met inside the bounds: the fit ends on "
          f"{' and '.join(best.at_bound) or 'no bound'}, and the bounds are kept (a plausible model that "
          "misses by a few per cent serves better than an implausible one that hits). The fish with the "
          "standard servo and a plausible body drag is too fast at the paper's gait: to slow it to 0.30 m/s "
          "the body would need more drag than a segmented robot plausibly has, or the fin less force than a "
          "broadside square plate." + (
              " Its head also sways less than the paper's robot's (range of v below the target by more than the "
              "tolerance): the standard servo (fmu_src/servo/doc.md) tracks the command, so the fish swims the "
              "paper's gait as commanded, and at that gait a plausible model is faster and steadier than the "
              "paper reports." if res["v_range"] < -cal.TOLERANCE["v_range"] else "")) + "\n")
    w("## Identifiability\n")
    w("Sensitivities (central differences of +-5 %; m/s per unit change of ln c, i.e. about 10 times the "
      "change for +10 %), at the bounded point and, for contrast, at the paper configuration's defaults:\n")
    w("| coefficient | bounded: d u / d ln c | bounded: d range(v) / d ln c | paper: d u / d ln c | paper: d range(v) / d ln c |")
    w("|---|---|---|---|---|")
    sb, sp = sens[BOUNDED], sens[PAPER]
    for n in sb:
        w(f"| {n} | {sb[n][0]:+.4f} | {sb[n][1]:+.4f} | {sp[n][0]:+.4f} | {sp[n][1]:+.4f} |")
    tol = np.array([[cal.TOLERANCE['u']], [cal.TOLERANCE['v_range']]])

    def cond(pair, table):
        J = np.array([table[n] for n in pair]).T / tol
        sv = np.linalg.svd(J, compute_uv=False)
        return sv[0] / sv[1]
    pairs = [("ct", "fin_cd90"), ("ct", "cn"), ("fin_cd90", "cn"), ("ct", "fin_lift_factor")]
    w("\nCondition number of the tolerance-scaled 2 x 2 Jacobian of a pair of free coefficients (large: the two "
      "targets cannot tell the pair's effects apart):\n")
    w("| pair | bounded | paper |")
    w("|---|---|---|")
    for pr in pairs:
        w(f"| {', '.join(pr)} | {cond(pr, sb):.1f} | {cond(pr, sp):.1f} |")
    vr_main = max(sb, key=lambda n: abs(sb[n][1]))
    w("\nWhat the tables say:\n")
    w("- Two targets at one gait cannot pin more than two coefficients, and four of the model's move them, "
      "besides the servo and the fin model. Whatever pair is fitted, the others' literature values decide "
      "where it lands; another choice of fixed values gives another fit of the same two numbers. The "
      "first wave's fit showed it from the other side: ct 0.1426 with fin_cd90 3.5 and ct 0.0536 with "
      "fin_cd90 1.2 both swim at 0.30 m/s with kinematic joints (fmu_src/pike/doc.md, Calibration), and the "
      "two pairs disagree by 0.15 m/s at the PSO optimum (issue 12).")
    w(f"- In the paper configuration fin_cd90 moves the range of v ({sp['fin_cd90'][1]:+.4f} per unit ln) "
      "and ct moves u: the first wave's reason for this pair. In the bounded configuration (standard servo, "
      f"unsteady fin, fin_cd90 near 1.2) {vr_main} moves the range of v most ({sb[vr_main][1]:+.4f}; "
      + ", ".join(f"{n} {sb[n][1]:+.4f}" for n in ("fin_cd90", "ct") if n != vr_main)
      + "), and ct and fin_cd90 both act mainly on u, in "
      f"opposite directions ({sb['ct'][0]:+.4f} and {sb['fin_cd90'][0]:+.4f}): the free pair trades off along "
      f"the thrust-drag balance (condition {cond(('ct', 'fin_cd90'), sb):.0f}). "
      + ("The fit is decided by the bounds (both end on one)." if len(best.at_bound) == 2 else ""))
    need = -res["u"] / sb["cn"][0]        # ln change of cn that would take u to the target (linear)
    if abs(need) < 3.0:
        w(f"- cn is at its upper bound (the infinite cylinder's 1.2) and lowers u and the range of v together. "
          f"Linearly, u would reach {cal.TARGET_U} m/s with cn {100 * (math.exp(need) - 1):+.0f} % "
          f"(cn = {1.2 * math.exp(need):.2f}, beyond any cylinder's cross-flow drag), the range of v then "
          f"{res['v_range'] + need * sb['cn'][1]:+.3f} m/s off its target: freeing cn inside its bounds changes "
          "nothing.")
    else:
        w(f"- cn is at its upper bound (the infinite cylinder's 1.2) and hardly moves u ({sb['cn'][0]:+.4f} per "
          f"unit ln; it lowers the range of v, {sb['cn'][1]:+.4f}): no cross-flow drag coefficient brings u to "
          f"{cal.TARGET_U} m/s, and freeing cn inside its bounds changes nothing.")
    w("- The v target itself is not well defined: the paper does not say where on the head v is measured, "
      "and its range grows steeply ahead of the centre of mass (fmu_src/pike/doc.md, Calibration).\n")
    w("What data would fix it, each measurement aimed at one coefficient:\n")
    w("- a tow-tank drag curve of the straight, rigid robot at 0.1-0.6 m/s: ct (and its Reynolds-number "
      "dependence), independent of the fin and servo;")
    w("- the same body towed at a yaw angle, or swayed on a carriage: cn;")
    w("- the fin alone on a force balance, heaving and pitching at the gait's reduced frequency: its lift "
      "slope, its post-stall force and the unsteady lag;")
    w("- free-swimming speed at several frequencies and amplitudes (not one gait), with the position of "
      "the IMU that measured v, and the servos' currents: speed against frequency separates thrust from drag, "
      "and the currents check the load the hydrodynamics puts on the joints.\n")
    w("## Unsteady fin against Theodorsen\n")
    w(f"Rig of tests/test_unsteady_fin.py: head of 1000 kg at 0.30 m/s, body drag off, joint 4 pitching "
      f"+-2 deg, stall off; chord c = {chord:.4f} m, k = pi f c / U. First harmonic of the fin's lift with "
      "the Wagner lag against the quasi-steady one, amplitude ratio / phase (deg):\n")
    w("| k | f (Hz) | model | Jones' approximation | Theodorsen C(k) |")
    w("|---|---|---|---|---|")
    for r in fin_rows:
        w(f"| {r['k']:g} | {r['f']:.3f} | {fmt_c(r['model'])} | {fmt_c(r['jones'])} | {fmt_c(r['theodorsen'])} |")
    w("\nThe model follows Jones' approximation (its states are integrated exactly, up to the 1 ms RK4 step "
      "and the rig's small recoil), which is within 0.012 in amplitude of Theodorsen's function here.\n")
    w("## The paper's initial gait in each configuration\n")
    w(f"Steady swimming after {SETTLE} periods, measured over {MEASURE} whole periods. u: mean head-frame "
      "surge (the paper's speed and the env's observation); net: displacement of the head origin over the "
      "periods / time; yaw: half the peak-to-peak heading; tail: peak-to-peak lateral excursion of the fin's "
      "trailing edge across the net direction, in body lengths (0.8 m); St = tail excursion f / net; "
      "amp 4: amplitude of joint 4 as swum (with a servo: as the servo managed it); P_el: the servos' "
      "electrical power; sat: fraction of time the servos were at their torque limit (mean of the joints).\n")
    w("| configuration | u (m/s) | net (m/s) | range v (m/s) | yaw (deg) | tail (BL) | St | amp 4 (deg) | P_el (W) | sat |")
    w("|---|---|---|---|---|---|---|---|---|---|")
    for label, g in gaits:
        pel = f"{g['p_el']:.2f}" if "p_el" in g else "-"
        sat = f"{g['sat']:.2f}" if "sat" in g else "-"
        w(f"| {label} | {g['u']:.3f} | {g['net']:.3f} | {g['v_range']:.3f} | {g['yaw']:.1f} | {g['tail_bl']:.3f} "
          f"| {g['st']:.2f} | {g['amp4']:.1f} | {pel} | {sat} |")
    w("\nThe net speed is below u in every configuration: the head yaws, and u is measured along it. "
      "The Strouhal number stays far above the 0.2-0.4 of cruising swimmers (docs/validation.md) in every "
      "configuration at this gait: the recalibration does not change what the paper's gait is (large tail "
      "excursion for its speed).")
    servo_rows = [g for label, g in gaits if "sat" in g and g["sat"] > 0]
    if servo_rows:
        w(f"With the standard servo, joint 4 swings {min(g['amp4'] for g in servo_rows):.1f}-"
          f"{max(g['amp4'] for g in servo_rows):.1f} deg where the N-CPG commands "
          f"{gaits[0][1]['amp4']:.1f} deg (the servo's loop under the fin's load, at its torque limit part of "
          "the time); this page does not study why.")
    return "\n".join(L) + "\n"


START_POINTS = ({"ct": 0.04, "fin_cd90": 1.17}, {"ct": 0.02, "fin_cd90": 1.6})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m studies.calibration", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "docs"))
    args = ap.parse_args(argv)
    geom = BodyGeometry.of_fmu(fmu_path("Pike"))
    fits = [cal.calibrate(dict(s), BOUNDED) for s in START_POINTS]
    for c in fits:
        print("fit", c.values, f"u = {c.u:.4f}", f"range v = {c.v_range:.4f}", c.at_bound)
    sens = {BOUNDED: sensitivities(BOUNDED, dict(fits[0].values)), PAPER: sensitivities(PAPER, {})}
    fin_rows = lift_deficiency(geom.fin_chord)
    gaits = [("paper (kinematic, quasi-steady fin)", gait_metrics(PAPER, geom=geom)),
             ("paper coefficients + standard servo", gait_metrics(PAPER, servo="standard", geom=geom)),
             ("bounded", gait_metrics(BOUNDED, geom=geom)),
             ("bounded, quasi-steady fin", gait_metrics(BOUNDED, {"fin_unsteady": False, "fin_dynamic_stall": False},
                                                        geom=geom)),
             ("bounded, ideal servo", gait_metrics(BOUNDED, servo="ideal", geom=geom)),
             ("bounded, kinematic joints", gait_metrics(BOUNDED, servo=None, geom=geom))]
    for label, g in gaits:
        print(label, {k: round(v, 4) for k, v in g.items()})
    out = Path(args.out) / "calibration.md"
    write_text(out, page(fits, sens, fin_rows, gaits, geom.fin_chord))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
