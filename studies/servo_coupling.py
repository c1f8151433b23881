"""The servo coupling study (docs/accuracy.md, "Servo coupling"): Servo.fmu + the
torque-driven Pike.fmu co-simulated at communication steps h against a monolithic
fine-step reference of the same equations (tests/c/monolithic.c: the pike's own
rhs_torque, the servos' law, winding temperature and electrical energy in one RK4 at
dt = 0.1 ms, the command evaluated exactly at every stage).

Both follow the same prescribed command, the paper's gait (A = [10, 15, 20, 25] deg times
the N-CPG's steady 1.053, lags [30, 15, 15] deg, 1 Hz, a 2 s ramp): the N-CPG drives
the servo loop one way (its coupling is the kinematic system's, the upper part of
docs/accuracy.md), so a prescribed command isolates the two-way servo-pike coupling.

Schemes:
  impedance  (the chosen one) the servo hands the pike its law (kp, kv, torque limit,
             damping, friction, armature, dead zone); the pike evaluates it at every
             RK4 stage against the command's quadratic expansion over the step
  explicit   the servo evaluates its law at the joint state of the step's start and
             outputs the torque, which the pike holds over the step (the armature stays
             in the pike: an inertia cannot be coupled explicitly)

Errors, over the two periods after 10 s of swimming: mean forward speed u (sampled every
10 ms), mean mechanical power (from the work integrals), mean electrical power (from the
electrical energy), relative to the reference.

    python -m studies.servo_coupling           # the table (markdown) and docs/servo_coupling.png
"""
from __future__ import annotations

import argparse
import math
import subprocess
import tempfile
import zipfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

from robofish_cosim.cosim.fmu import FMU
from robofish_cosim.cosim.fmu_errors import FMUError
from robofish_cosim.cosim.servo_system import PIKE_TORQUE_DRIVEN, SERVO_PRESETS, servo_parameters
from robofish_cosim.paths import fmu_path

DEG = math.pi / 180
J = range(1, 5)
PAPER = (np.array([10.0, 15.0, 20.0, 25.0]) * 1.053, (30.0, 15.0, 15.0))
SETTLE, MEASURE, SAMPLE = 10.0, 2.0, 0.01
STEPS = (0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1)
LAW = [f"{v}[{i}]" for v in ("kp", "kv", "torque_limit", "joint_damping", "joint_friction", "joint_armature",
                             "deadband") for i in J]
MEANS = [f"{v}[{i}]" for v in ("drive_power", "drive_torque_rms", "speed_rms", "saturation") for i in J]
TARGET = [f"{v}[{i}]" for v in ("theta", "dtheta", "ddtheta") for i in J]


def gait(A_deg=PAPER[0], lags_deg=PAPER[1], f=1.0, ramp=2.0):
    """theta_i = s(t) A_i sin(2 pi f t - phi_i) with a C2 ramp s, and its exact rates
    (the same formula as tests/c/monolithic.c)."""
    A, w = np.asarray(A_deg) * DEG, 2 * math.pi * f
    phi = np.concatenate([[0.0], np.cumsum(lags_deg)]) * DEG

    def at(t):
        x = min(t / ramp, 1.0)
        s = x**3 * (10 - 15 * x + 6 * x * x)
        s1 = 30 * x * x * (1 - x) ** 2 / ramp if t < ramp else 0.0
        s2 = 60 * x * (1 - x) * (1 - 2 * x) / ramp**2 if t < ramp else 0.0
        sn, cs = np.sin(w * t - phi), np.cos(w * t - phi)
        return np.concatenate([A * s * sn, A * (s1 * sn + s * w * cs), A * (s2 * sn + 2 * s1 * w * cs - s * w * w * sn)])
    at.args = {**{f"A{i}": a * DEG for i, a in zip(J, A_deg)},
               **{f"lag{i}": a * DEG for i, a in zip(range(1, 4), lags_deg)}, "f": f, "ramp": ramp}
    return at


def metrics(t, u, v, work, energy):
    """(mean u, range of v over the last period, mean mechanical power, mean electrical
    power) over the samples from SETTLE on."""
    sel = t >= SETTLE - 1e-9
    t, u, v, work, energy = t[sel], u[sel], v[sel], work[sel], energy[sel]
    span = t[-1] - t[0]
    last = t >= t[-1] - 1.0 - 1e-9
    return np.array([u[:-1].mean(), np.ptp(v[last]), (work[-1] - work[0]) / span, (energy[-1] - energy[0]) / span])


# ---------------------------------------------------------------- the reference

def build_monolithic(out_dir: Path) -> Path:
    """Compile tests/c/monolithic.c against the built Pike.fmu's own sources."""
    import fmpy
    src = out_dir / "pike_sources"
    with zipfile.ZipFile(fmu_path("Pike")) as z:
        for name in z.namelist():
            if name.startswith("sources/"):
                z.extract(name, src)
    exe = out_dir / "monolithic"
    cmd = ["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", f"-I{src / 'sources'}",
           f"-I{Path(fmpy.__file__).parent / 'c-code'}", str(ROOT / "tests" / "c" / "monolithic.c"), "-o", str(exe), "-lm"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"building the monolithic reference failed:\n{r.stderr}")
    return exe


def monolithic(exe: Path, preset: str, g=None, dt=1e-4, T=SETTLE + MEASURE) -> np.ndarray:
    g = g or gait()
    params = {**{k: v for k, v in SERVO_PRESETS[preset].items()}, **g.args, "dt": dt, "T": T,
              "from": SETTLE, "every": SAMPLE}
    r = subprocess.run([str(exe)] + [f"{k}={float(v)!r}" for k, v in params.items()], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"monolithic reference failed: {r.stderr}")
    return metrics(*np.loadtxt(r.stdout.splitlines()).T)


# ---------------------------------------------------------------- the co-simulation

def cosim(preset: str, h: float, scheme: str = "impedance", g=None, pike_dt: float = 1e-3,
          T: float = SETTLE + MEASURE) -> np.ndarray:
    """Servo.fmu and Pike.fmu coupled at communication step h, stepped in the order of
    servo_system (impedance: pike, then servo; explicit: servo, then pike)."""
    g = g or gait()
    explicit = scheme == "explicit"
    p, s = FMU(fmu_path("Pike")), FMU(fmu_path("Servo"))
    try:
        target = p.buffer(TARGET)
        target.values[:] = g(0.0)
        p.set_real(target)
        s.initialize(parameters={**servo_parameters(preset), "explicit_torque": explicit})
        if explicit:
            cmd, state = s.buffer([f"command[{i}]" for i in J] + [f"dcommand[{i}]" for i in J]), \
                s.buffer([f"joint_angle[{i}]" for i in J] + [f"joint_speed[{i}]" for i in J])
            law_out = s.buffer([f"torque_ff[{i}]" for i in J] + [f"joint_armature[{i}]" for i in J])
            law_in = p.buffer([f"torque_ff[{i}]" for i in J] + [f"joint_armature[{i}]" for i in J])
            p_state = p.buffer(state.names)
        else:
            law_out, law_in = s.buffer(LAW), p.buffer(LAW)
            mean_out, mean_in = p.buffer(MEANS), s.buffer(MEANS)
        law_in.values[:] = s.get_real(law_out)
        p.set_real(law_in)
        p.initialize(parameters={**PIKE_TORQUE_DRIVEN, "dt": pike_dt})
        out = p.buffer(["u", "v"] + [f"work[{i}]" for i in J])
        energy = s.buffer(["total_electrical_energy"])
        n = int(round(T / h))
        every = max(1, int(round(SAMPLE / h)))
        rows = []
        for k in range(n):
            tk = k * h
            if explicit:
                c = g(tk)
                cmd.values[:] = c[:8]
                state.values[:] = p.get_real(p_state)
                s.set_real(cmd)
                s.set_real(state)
                s.do_step(h)
                law_in.values[:] = s.get_real(law_out)
                p.set_real(law_in)
                p.do_step(h)
            else:
                target.values[:] = g(tk)
                p.set_real(target)
                p.do_step(h)
                mean_in.values[:] = p.get_real(mean_out)
                s.set_real(mean_in)
                s.do_step(h)
                law_in.values[:] = s.get_real(law_out)
                p.set_real(law_in)
            if (k + 1) % every == 0:
                o = p.get_real(out)
                rows.append([(k + 1) * h, o[0], o[1], o[2:].sum(), s.get_real(energy)[0]])
    finally:
        p.close()
        s.close()
    return metrics(*np.array(rows).T)


def chain(preset: str, h: float, T: float = SETTLE + MEASURE) -> np.ndarray:
    """The whole chain, N-CPG -> Servo -> Pike -> Servo (servo_system.SERVO_SYSTEM, the
    N-CPG at the paper's initial command), at communication step h."""
    from robofish_cosim.cosim.servo_system import SERVO_SYSTEM
    m = SERVO_SYSTEM.build(h, parameters={"pike": PIKE_TORQUE_DRIVEN, "servo": servo_parameters(preset)})
    try:
        m.initialize()
        rows = np.empty((int(round(T / h)), len(m.signals)))
        m.step(len(rows), record=rows)
        ix = m.signal_index
    finally:
        m.close()
    every = max(1, int(round(SAMPLE / h)))
    r = rows[every - 1::every]
    t = (np.arange(len(r)) + 1) * every * h
    work = sum(r[:, ix[f"pike.work[{i}]"]] for i in J)
    return metrics(t, r[:, ix["pike.u"]], r[:, ix["pike.v"]], work, r[:, ix["servo.total_electrical_energy"]])


def errors(preset: str, exe: Path, steps=STEPS, schemes=("impedance", "explicit")):
    """{scheme: [(h, relative errors of u, range v, P_mech, P_el) or None where it failed]}"""
    ref = monolithic(exe, preset)
    out = {}
    for scheme in schemes:
        rows = []
        for h in steps:
            try:
                rows.append((h, cosim(preset, h, scheme) / ref - 1))
            except FMUError as e:
                rows.append((h, None if "diverged" in str(e) else e))
        out[scheme] = rows
    return ref, out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m studies.servo_coupling", description=__doc__.split("\n\n")[0])
    ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as d:
        exe = build_monolithic(Path(d))
        results = {p: errors(p, exe) for p in ("standard", "high_torque", "ideal")}
    print("| preset | scheme | " + " | ".join(f"h = {h * 1e3:g} ms" for h in STEPS) + " |")
    print("|---|---|" + "---:|" * len(STEPS))
    for preset, (ref, out) in results.items():
        for scheme, rows in out.items():
            cells = []
            for h, e in rows:
                if e is None:
                    cells.append("unstable")
                elif isinstance(e, Exception):
                    cells.append("error")
                else:
                    cells.append(" / ".join(f"{100 * x:+.2f}" for x in (e[0], e[2], e[3])))
            print(f"| {preset} | {scheme} | " + " | ".join(cells) + " |")
        print(f"reference {preset}: u = {ref[0]:.4f} m/s, range v = {ref[1]:.4f} m/s, P_mech = {ref[2]:.4f} W, "
              f"P_el = {ref[3]:.4f} W")
    print()
    print("| h (ms) | " + " | ".join(f"{h * 1e3:g}" for h in STEPS[1:-1]) + " |")
    print("|---|" + "---:|" * len(STEPS[1:-1]))
    base = chain("standard", STEPS[0])
    cells = [" / ".join(f"{100 * x:+.3f}" for x in (chain("standard", h) / base - 1)[[0, 2, 3]]) for h in STEPS[1:-1]]
    print("| N-CPG -> standard servo -> pike, against h = 1 ms | " + " | ".join(cells) + " |")
    print(f"chain at h = 1 ms: u = {base[0]:.4f} m/s, P_mech = {base[2]:.4f} W, P_el = {base[3]:.4f} W")
    from robofish_cosim.figures import pyplot, write_figure
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13, 4), sharey=True)
    for ax, (preset, (ref, out)) in zip(axes, results.items()):
        for scheme, style in (("impedance", "o-"), ("explicit", "s--")):
            for j, (what, color) in enumerate((("u", "C0"), ("P_mech", "C1"), ("P_el", "C2"))):
                hs = [h for h, e in out[scheme] if isinstance(e, np.ndarray)]
                es = [abs(e[(0, 2, 3)[j]]) for h, e in out[scheme] if isinstance(e, np.ndarray)]
                ax.loglog(np.array(hs) * 1e3, np.maximum(es, 1e-7) * 100, style, color=color,
                          label=f"{scheme}: {what}")
        ax.axhline(1.0, color="grey", lw=0.8)
        ax.axvline(10.0, color="grey", lw=0.8, ls=":")
        ax.set_title(f"{preset} servo")
        ax.set_xlabel("communication step h (ms)")
    axes[0].set_ylabel("|relative error| (%)")
    axes[0].legend(fontsize=7)
    write_figure(fig, ROOT / "docs" / "servo_coupling.png")


if __name__ == "__main__":
    main()
