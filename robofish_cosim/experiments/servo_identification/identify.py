"""`robofish identify servo`: Servo.fmu's parameters of one servo from a bench log.

    robofish identify servo LOG.csv --bench bench.toml --out out/identify
    robofish identify servo --simulate --out out/bench_plan [--bench bench.toml] [--preset standard]

docs/servo_identification.md has the bench protocol, the log and bench file formats, what
is fitted and what must be known, and the tolerances the tests hold the fit to.  Stages,
each a least-squares fit (scipy.optimize.least_squares) of the equations of
fmu_src/servo/doc.md, with the standard deviations from the Jacobian (inflated by the
residuals' correlation time) and the residual:

1. mechanics, the motor torque replayed on the measured angle (linear in the unknowns):
   tau_m - spring theta = (J_load + armature) ddtheta + viscous omega + coulomb sign(omega)
2. winding temperature (with a temperature column), the first-order load driven by the
   measured motor torque: dL/dt = ((tau_m / continuous_torque)^2 - L) / thermal_time_constant
3. position loop, on the samples where the drive gave what the law asks:
   tau_m + b_e omega = kp dz(command - theta) + kv (dcommand - omega)
4. derating (where the drive gave less than the law asks, below stall, while hot): the
   limit tau_s - (tau_s - tau_c) (L - derate_start) / (1 - derate_start).

Then the closed loop is simulated from the command with the fitted values (the same
equations, the load integrated as on the bench) and its angle compared with the log's.
"""
from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ...cosim.servo_system import PRESET_NAMES, SERVO_PRESETS
from ...errors import InputError
from .bench import ANGLE, COMMAND, CURRENT, SIM_UNITS, TEMPERATURE, TIME, TORQUE, BenchRig, command_rate

#: Units a log's columns may be in, each with its factor to SI (temperatures are in degC or C only).
UNITS: Mapping[str, Mapping[str, float]] = {
    TIME: {"s": 1.0, "ms": 1e-3},
    COMMAND: {"rad": 1.0, "deg": math.pi / 180.0},
    ANGLE: {"rad": 1.0, "deg": math.pi / 180.0},
    CURRENT: {"A": 1.0, "mA": 1e-3},
    TORQUE: {"N.m": 1.0, "N m": 1.0, "Nm": 1.0},
    TEMPERATURE: {"degC": 1.0, "C": 1.0, "\u00b0C": 1.0},
}
REQUIRED = (TIME, COMMAND, ANGLE)

#: What a log must hold for the dynamic stages (the protocol's steps and sweep take ~25 s).
MIN_ROWS = 1000
MIN_DURATION = 4.0          # s
MAX_SAMPLE_INTERVAL = 0.005  # s: the loop's dynamics (a few Hz) need 200 Hz at least
MIN_COMMAND_RANGE = 0.02     # rad: below it the command is no excitation
#: Speeds below which the Coulomb term's sign is unknown from the encoder (rad/s).
MIN_SPEED = 0.05
#: Thermal stage only when the winding warmed by at least this fraction of its allowed rise.
MIN_THERMAL_RISE = 0.2
#: A fit whose torque residual (rms) is above this fraction of the stall torque does not
#: describe the log: the good protocol's is about 0.1 % (docs/servo_identification.md).
MAX_RESIDUAL_FRACTION = 0.05
#: How many sigmas a fitted value may lie beyond its physical range (a negative friction,
#: inertia or gain) before the log is refused rather than the value clamped.
MAX_SIGMAS_OUT = 3.0

OUTPUTS = ("servo_table.toml", "identification.json")
#: The simulated bench's sampling interval and servo loop period (s).
BENCH_STEP = 0.001
SIMULATED = ("bench_log.csv", "bench.toml")

_HEADER = re.compile(r"^\s*([A-Za-z_]+)\s*\[([^\]]*)\]\s*$")


# ---------------------------------------------------------------------- the log

def read_log(path: str | Path) -> dict[str, np.ndarray]:
    """The log's columns in SI units (time s, angles rad, current A, torque N m, temperature
    degC), checked: InputError naming the file, the line or column and what was expected."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such bench log")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: not UTF-8 text ({e})") from None
    rows = csv.reader(text.splitlines())
    header = next(rows, None)
    if not header or not any(h.strip() for h in header):
        raise InputError(f"{path}: empty: expected a header line "
                         f"({', '.join(f'{c} [{SIM_UNITS[c]}]' for c in REQUIRED)}, current [A] or torque [N.m], ...)")
    columns: dict[str, tuple[int, float]] = {}
    for i, h in enumerate(header):
        m = _HEADER.match(h)
        name = m.group(1).lower() if m else h.strip().lower()
        if name not in UNITS:
            continue  # other columns are the lab's business
        if not m:
            raise InputError(f"{path}: column '{h.strip()}' has no unit: expected '{name} [unit]' with unit one of "
                             f"{', '.join(UNITS[name])}")
        unit = m.group(2).strip()
        if unit not in UNITS[name]:
            raise InputError(f"{path}: column '{h.strip()}': unknown unit '{unit}' (expected one of "
                             f"{', '.join(UNITS[name])})")
        if name in columns:
            raise InputError(f"{path}: column '{name}' appears twice in the header")
        columns[name] = (i, UNITS[name][unit])
    missing = [c for c in REQUIRED if c not in columns]
    if CURRENT not in columns and TORQUE not in columns:
        missing.append(f"{CURRENT} or {TORQUE}")
    if missing:
        found = ", ".join(h.strip() for h in header if h.strip()) or "nothing"
        raise InputError(f"{path}: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                         f"(found: {found})")
    if CURRENT in columns and TORQUE in columns:
        raise InputError(f"{path}: both a current and a torque column: keep one (the torque is the motor's, "
                         f"current times torque constant)")
    values: dict[str, list[float]] = {name: [] for name in columns}
    for line, row in enumerate(rows, start=2):
        if not row or not any(x.strip() for x in row):
            continue
        if len(row) != len(header):
            raise InputError(f"{path}: line {line}: {len(row)} fields, expected {len(header)} as in the header")
        for name, (i, _) in columns.items():
            cell = row[i].strip()
            try:
                x = float(cell)
            except ValueError:
                raise InputError(f"{path}: line {line}, column '{header[i].strip()}': '{cell}' is not a number") \
                    from None
            if not math.isfinite(x):
                raise InputError(f"{path}: line {line}, column '{header[i].strip()}': {cell} (expected a finite "
                                 f"number)")
            values[name].append(x)
    log = {name: np.asarray(v) * columns[name][1] for name, v in values.items()}
    t = log[TIME]
    n = len(t)
    duration = float(t[-1] - t[0]) if n else 0.0
    if n < MIN_ROWS or duration < MIN_DURATION:
        raise InputError(f"{path}: {n} rows over {duration:.3g} s: too short to identify a servo (expected at least "
                         f"{MIN_ROWS} rows and {MIN_DURATION:g} s: the protocol's steps and sweep)")
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        k = int(back[0]) + 1
        raise InputError(f"{path}: line {_line_of(text, k)}: time {t[k]:.9g} s is not after the previous row's "
                         f"{t[k - 1]:.9g} s (time must increase)")
    h = float(np.median(np.diff(t)))
    if h > MAX_SAMPLE_INTERVAL:
        raise InputError(f"{path}: samples {h * 1e3:.3g} ms apart: too coarse for the servo's dynamics (expected at "
                         f"most {MAX_SAMPLE_INTERVAL * 1e3:g} ms)")
    spread = float(np.ptp(log[COMMAND]))
    if spread < MIN_COMMAND_RANGE:
        raise InputError(f"{path}: the command is constant (it spans {spread:.3g} rad): no excitation (expected the "
                         f"protocol's steps and sine sweep, spanning at least {MIN_COMMAND_RANGE:g} rad)")
    return log


def _line_of(text: str, data_row: int) -> int:
    """The file's line number of data row `data_row` (0: the first after the header),
    blank lines counted."""
    seen = -1
    for line, s in enumerate(text.splitlines(), start=1):
        if line == 1 or not s.strip():
            continue
        seen += 1
        if seen == data_row:
            return line
    return line


# ---------------------------------------------------------------------- the bench file

BENCH_KEYS = {"load": {"inertia": "", "spring": ""},
              "servo": {"preset": "", "stall_torque": "", "no_load_speed": "", "backlash": ""},
              "sensors": {"torque_constant": "", "torque_hold": ""},
              "thermal": {"ambient": "", "allowed_rise": ""}}


@dataclass
class Bench:
    """The bench file: the rig, what is known of the servo, the base preset."""
    rig: BenchRig
    preset: str = "standard"
    known: dict[str, float] = field(default_factory=dict)   # stall_torque, no_load_speed, backlash
    has_thermal: bool = False


def read_bench(path: str | Path) -> Bench:
    from ...scenario.checks import Checker
    from ...scenario.loader import read_toml
    doc, _ = read_toml(path, "bench file")
    ctx = Checker(str(path))
    ctx.table("", doc, BENCH_KEYS)
    tables = {k: ctx.table(k, doc.get(k, {}), keys) for k, keys in BENCH_KEYS.items()}
    load = tables["load"]
    if "inertia" not in load:
        ctx.fail("load.inertia", "(missing)", "the inertia of the arm about the shaft (kg m2)")
    inertia = ctx.number("load.inertia", load["inertia"], 0.0, 10.0, lo_open=True, what=" (kg m2)")
    spring = ctx.number("load.spring", load.get("spring", 0.0), 0.0, 1e4, what=" (N m/rad)")
    servo = tables["servo"]
    preset = ctx.string("servo.preset", servo.get("preset", "standard"), PRESET_NAMES)
    base = SERVO_PRESETS[preset]
    known = {"stall_torque": ctx.number("servo.stall_torque", servo.get("stall_torque", base["stall_torque"]),
                                        0.001, 1e4, what=" (N m)"),
             "no_load_speed": ctx.number("servo.no_load_speed", servo.get("no_load_speed", base["no_load_speed"]),
                                         0.1, 1e4, what=" (rad/s)"),
             "backlash": ctx.number("servo.backlash", servo.get("backlash", base["backlash"]), 0.0, 0.2,
                                    what=" (rad)")}
    kt = tables["sensors"].get("torque_constant")
    kt = None if kt is None else ctx.number("sensors.torque_constant", kt, 0.0, 1e3, lo_open=True,
                                            what=" (N m/A at the output)")
    hold = ctx.number("sensors.torque_hold", tables["sensors"].get("torque_hold", 0.0), 0.0, 0.1,
                      what=" (s: how long the drive holds each logged torque; 0 for a measured current)")
    th = tables["thermal"]
    ambient = ctx.number("thermal.ambient", th.get("ambient", 25.0), -50.0, 100.0, what=" (degC)")
    rise = ctx.number("thermal.allowed_rise", th.get("allowed_rise", 60.0), 1.0, 300.0, lo_open=True,
                      what=" (K: the winding's temperature rise at thermal load 1)")
    rig = BenchRig(load_inertia=inertia, spring=spring, torque_constant=kt, ambient=ambient, allowed_rise=rise,
                   torque_hold=hold)
    return Bench(rig, preset, known, has_thermal=bool(th))


def bench_text(bench: Bench) -> str:
    """The bench file of `bench` (what --simulate writes beside its log)."""
    r = bench.rig
    lines = ["# the bench rig and what is known of the servo (docs/servo_identification.md)",
             "[load]", f"inertia = {r.load_inertia!r}        # kg m2, the arm about the shaft",
             f"spring = {r.spring!r}         # N m/rad, torsion spring to the frame", "",
             "[servo]", f'preset = "{bench.preset}"     # parameters the bench does not identify'] \
        + [f"{k} = {v!r}" for k, v in bench.known.items()]
    lines += ["", "[sensors]"]
    if r.torque_constant:
        lines.append(f"torque_constant = {r.torque_constant!r}   # N m/A at the output")
    lines.append(f"torque_hold = {r.torque_hold!r}   # s: how long the drive holds each logged torque")
    lines += ["", "[thermal]", f"ambient = {r.ambient!r}        # degC",
              f"allowed_rise = {r.allowed_rise!r}   # K at thermal load 1"]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------- the fit

@dataclass
class Estimate:
    value: float
    sigma: float | None
    unit: str
    how: str            # "fitted", "known" (bench file) or "preset" (not identified)

    def as_dict(self) -> dict[str, Any]:
        return {"value": self.value, "sigma": self.sigma, "unit": self.unit, "how": self.how}


def _uniform(log: dict[str, np.ndarray]) -> tuple[float, dict[str, np.ndarray]]:
    """The log on a uniform grid at its median interval (linear interpolation where the
    logger jittered by more than 1 %)."""
    t = log[TIME]
    dt = np.diff(t)
    h = float(np.median(dt))
    if np.max(np.abs(dt - h)) <= 0.01 * h:
        return h, {k: v.copy() for k, v in log.items()}
    grid = t[0] + h * np.arange(int((t[-1] - t[0]) / h) + 1)
    return h, {k: (grid if k == TIME else np.interp(grid, t, v)) for k, v in log.items()}


def _smooth(x: np.ndarray, h: float, deriv: int = 0, width: float = 0.025) -> np.ndarray:
    """Savitzky-Golay (cubic) estimate of x or its derivatives over `width` seconds."""
    from scipy.signal import savgol_filter
    n = max(7, int(round(width / h)) | 1)
    return savgol_filter(x, n, 3, deriv=deriv, delta=h, mode="interp")


def _lowpass(h: float, cutoff: float = 10.0):
    """A zero-phase 4th-order Butterworth low-pass at `cutoff` Hz (a few times the loop's
    bandwidth, far below the sampling rate)."""
    from scipy.signal import butter, sosfiltfilt
    sos = butter(4, min(cutoff, 0.2 / h), fs=1.0 / h, output="sos")
    return lambda x: sosfiltfilt(sos, x)


def _correlation_time(r: np.ndarray) -> float:
    """Integrated autocorrelation time of the residuals (samples), >= 1: the factor by
    which their correlation inflates the variance of a least-squares estimate."""
    r = r - r.mean()
    n = len(r)
    spectrum = np.fft.rfft(r, 2 * n)
    acf = np.fft.irfft(spectrum * np.conj(spectrum))[:n]
    if acf[0] <= 0.0:
        return 1.0
    rho = acf[1:n // 4] / acf[0]
    first_negative = np.flatnonzero(rho <= 0.0)
    rho = rho[:first_negative[0]] if first_negative.size else rho
    return 1.0 + 2.0 * float(rho.sum())


def _linear_fit(A: np.ndarray, y: np.ndarray, x0: np.ndarray, bounds=(-np.inf, np.inf)):
    """least_squares on A x = y: (x, sigma, rms residual)."""
    from scipy.optimize import least_squares
    sol = least_squares(lambda x: A @ x - y, x0, jac=lambda x: A, bounds=bounds, method="trf")
    return sol.x, _sigma(sol), float(np.sqrt(np.mean(sol.fun ** 2)))


def _sigma(sol) -> np.ndarray:
    """Standard deviations of least_squares' solution from its Jacobian, inflated by the
    residuals' correlation time."""
    J, r = sol.jac, sol.fun
    dof = max(1, len(r) - len(sol.x))
    s2 = float(r @ r) / dof * _correlation_time(r)
    try:
        cov = np.linalg.inv(J.T @ J) * s2
    except np.linalg.LinAlgError:
        return np.full(len(sol.x), np.inf)
    return np.sqrt(np.clip(np.diag(cov), 0.0, None))


def _deadzone(e: np.ndarray, half: float) -> np.ndarray:
    return np.sign(e) * np.maximum(np.abs(e) - half, 0.0)


def _check_fit(stage: str, rms: float | None, stall: float, values, remedy: str) -> None:
    """Refuse a fit that does not describe the log: a torque residual (None: not checked)
    above MAX_RESIDUAL_FRACTION of the stall torque, or a value that must be positive (an
    inertia, a friction, a gain) more than MAX_SIGMAS_OUT sigmas below zero."""
    if rms is not None and not rms <= MAX_RESIDUAL_FRACTION * stall:
        raise InputError(f"the {stage} fit leaves {rms:.3g} N m rms of the logged torque unexplained, more than "
                         f"{MAX_RESIDUAL_FRACTION:.0%} of the stall torque ({stall:g} N m): {remedy}")
    for name, e in values:
        if e.value < -MAX_SIGMAS_OUT * e.sigma:
            raise InputError(f"the {stage} fit gives {name} = {e.value:.4g} {e.unit} (sigma {e.sigma:.2g}), "
                             f"below 0: {remedy}")


def thermal_load_of(motor: np.ndarray, h: float, continuous_torque: float, time_constant: float,
                    initial: float) -> np.ndarray:
    """The winding's thermal load at each sample's start, heated by the motor torque held
    over each sample (Servo.fmu's exact update for the step's mean copper loss)."""
    from scipy.signal import lfilter
    decay = math.exp(-h / time_constant)
    heat = (motor / continuous_torque) ** 2
    # L[i+1] = decay L[i] + (1 - decay) heat[i], L[0] = initial (the filter's state is L[0])
    out, _ = lfilter([0.0, 1.0 - decay], [1.0, -decay], heat, zi=[initial])
    return np.asarray(out)


def torque_limit_of(load: np.ndarray, stall: float, continuous: float, derate_start: float) -> np.ndarray:
    x = np.clip((load - derate_start) / (1.0 - derate_start), 0.0, 1.0)
    return stall - (stall - continuous) * x


@dataclass
class Identification:
    parameters: dict[str, Estimate]
    residuals: dict[str, float]
    notes: list[str]
    samples: dict[str, int]


def identify(log: dict[str, np.ndarray], bench: Bench) -> Identification:
    """The four stages of the module docstring on a log of read_log's columns."""
    from scipy.optimize import least_squares
    rig, known = bench.rig, bench.known
    base = SERVO_PRESETS[bench.preset]
    if CURRENT in log and not rig.torque_constant:
        raise InputError("the log has a current column but the bench file gives no [sensors] torque_constant "
                         "(N m/A at the output) to turn it into the motor's torque")
    if TEMPERATURE in log and not bench.has_thermal:
        raise InputError("the log has a temperature column but the bench file has no [thermal] table (ambient "
                         "degC, allowed_rise K) to turn it into the winding's thermal load")
    h, u = _uniform(log)
    motor = u[CURRENT] * rig.torque_constant if CURRENT in u else u[TORQUE]
    theta, cmd = u[ANGLE], u[COMMAND]
    dcmd = command_rate(u[TIME], cmd)
    stall, b_e = known["stall_torque"], known["stall_torque"] / known["no_load_speed"]
    est: dict[str, Estimate] = {k: Estimate(v, None, unit, "known") for (k, v), unit in
                                zip(known.items(), ("N.m", "rad/s", "rad"))}
    notes: list[str] = []
    residuals: dict[str, float] = {}
    samples: dict[str, int] = {}

    # 1. mechanics: one zero-phase low-pass on every term of the replayed equation (it
    # commutes with the derivatives), so the encoder's quantisation leaves the acceleration
    # and the fit is not biased by a noisy regressor
    lowpass = _lowpass(h)
    theta_f = lowpass(theta)
    omega_f = np.gradient(theta_f, h)
    moving = np.abs(omega_f) > MIN_SPEED
    # a torque logged at its sample and held after it for `torque_hold` (a digital drive's
    # step, as on the simulated bench) accelerates the load half a hold later: the torque
    # side at each sample is the torque half a hold before it
    grid = u[TIME]
    held = lambda x: np.interp(grid - 0.5 * rig.torque_hold, grid, x)   # noqa: E731
    mech_y = held(lowpass(motor) - rig.spring * theta_f)
    A = np.column_stack([np.gradient(omega_f, h), held(omega_f), held(lowpass(np.sign(omega_f) * moving))])
    keep = moving & (np.abs(lowpass(moving.astype(float)) - 1.0) < 0.01)   # moving all through the filter
    if keep.sum() < 200:
        raise InputError(f"the angle moves faster than {MIN_SPEED} rad/s in only {int(keep.sum())} samples: no "
                         "excitation of the load (is the servo powered, the angle column the servo's?)")
    x, s, rms = _linear_fit(A[keep], mech_y[keep], np.array([rig.load_inertia + base["armature"],
                                                             base["viscous_friction"], base["coulomb_friction"]]))
    est["armature"] = Estimate(float(x[0] - rig.load_inertia), float(s[0]), "kg.m2", "fitted")
    est["viscous_friction"] = Estimate(float(x[1]), float(s[1]), "N.m.s/rad", "fitted")
    est["coulomb_friction"] = Estimate(float(x[2]), float(s[2]), "N.m", "fitted")
    residuals["mechanics_rms_torque [N.m]"] = rms
    samples["mechanics"] = int(keep.sum())
    _check_fit("mechanics", rms, stall, [(name, est[name]) for name in ("armature", "viscous_friction",
                                                                         "coulomb_friction")],
               "the logged torque does not drive the logged angle (check the sign of the current or torque column "
               "and of the angle, the torque constant and the load's inertia and spring in the bench file)")

    # 2. winding temperature, from the measured motor torque alone
    load_model = None
    if TEMPERATURE in u:
        measured = (u[TEMPERATURE] - rig.ambient) / rig.allowed_rise
        rise = float(np.max(measured) - measured[0])
        if rise < MIN_THERMAL_RISE:
            notes.append(f"thermal: the winding warmed by {rise:.2f} of its allowed rise (less than "
                         f"{MIN_THERMAL_RISE}): continuous_torque and thermal_time_constant not identified (the "
                         "preset's); run the protocol's hold against the spring")
        else:
            def thermal_residual(p):
                return thermal_load_of(motor, h, math.exp(p[0]), math.exp(p[1]), p[2]) - measured
            p0 = [math.log(base["continuous_torque"] / base["stall_torque"] * stall),
                  math.log(base["thermal_time_constant"]), float(measured[0])]
            # within Servo.fmu's ranges: continuous torque 1e-3 N m .. stall, time constant 1 .. 1e5 s
            lo, hi = [math.log(1e-3), 0.0, -1.0], [math.log(stall), math.log(1e5), 3.0]
            p0 = list(np.clip(p0, np.add(lo, 1e-9), np.subtract(hi, 1e-9)))
            sol = least_squares(thermal_residual, p0, x_scale=[0.1, 0.1, 0.01], bounds=(lo, hi), method="trf")
            sig = _sigma(sol)
            tau_c, tau_th = math.exp(sol.x[0]), math.exp(sol.x[1])
            est["continuous_torque"] = Estimate(tau_c, tau_c * float(sig[0]), "N.m", "fitted")
            est["thermal_time_constant"] = Estimate(tau_th, tau_th * float(sig[1]), "s", "fitted")
            residuals["thermal_rms_load [1]"] = float(np.sqrt(np.mean(sol.fun ** 2)))
            samples["thermal"] = len(measured)
            load_model = thermal_load_of(motor, h, tau_c, tau_th, float(sol.x[2]))
    else:
        notes.append("thermal: no temperature column: continuous_torque and thermal_time_constant not identified "
                     "(the preset's)")

    # 3. position loop, on the samples where the drive gave what the law asks
    omega = _smooth(theta, h, 1)
    drive = motor + b_e * omega
    err = _deadzone(cmd - theta, 0.5 * known["backlash"])
    B = np.column_stack([err, dcmd - omega])
    free = np.abs(drive) < 0.9 * stall
    if load_model is not None:
        free &= load_model < 0.8   # not derated yet, whatever derate_start is above it
    kpkv = np.array([stall / base["saturation_error"], stall / base["saturation_error"] * base["derivative_time"]])
    for _ in range(4):   # drop the samples where the law asks more than the drive gave
        if free.sum() < 100:
            raise InputError(f"the drive is at its torque limit (or derated) in all but {int(free.sum())} samples: "
                             "no unsaturated response to fit the position loop to (expected the protocol's small "
                             "steps and sweep)")
        x, s, rms = _linear_fit(B[free], drive[free], kpkv)
        kpkv = x
        demand = B @ x
        free = (np.abs(demand) < 0.9 * stall) & (np.abs(demand - drive) < 4.0 * rms + 0.01 * stall)
    kp, kv = kpkv
    residuals["loop_rms_torque [N.m]"] = rms
    # the loop's residual is not checked: without a temperature column the derated samples stay in
    _check_fit("position loop", None, stall, [("kp", Estimate(float(kp), float(s[0]), "N.m/rad", "fitted"))],
               "the drive's torque does not follow the position error (check the signs of the command and angle "
               "columns)")
    samples["loop"] = int(free.sum())
    est["saturation_error"] = Estimate(float(stall / kp), float(stall * s[0] / kp ** 2), "rad", "fitted")
    dt_sigma = float(math.hypot(s[1] / kp, kv * s[0] / kp ** 2))
    est["derivative_time"] = Estimate(float(kv / kp), dt_sigma, "s", "fitted")

    # 4. derating: the samples where the drive gave less than the law asks, below stall
    if load_model is not None:
        tau_c = est["continuous_torque"].value
        margin = 4.0 * rms + 0.02 * stall
        limited = (np.abs(demand) > np.abs(drive) + margin) & (np.abs(drive) < 0.97 * stall - margin) \
            & (np.abs(drive) > tau_c + margin) & (load_model < 1.0)
        if limited.sum() >= 20:
            def derating_residual(p):
                return torque_limit_of(load_model[limited], stall, tau_c, p[0]) - np.abs(drive[limited])
            sol = least_squares(derating_residual, [0.8], bounds=([0.0], [0.999]), method="trf")
            est["derate_start"] = Estimate(float(sol.x[0]), float(_sigma(sol)[0]), "1", "fitted")
            residuals["derating_rms_torque [N.m]"] = float(np.sqrt(np.mean(sol.fun ** 2)))
            samples["derating"] = int(limited.sum())
        else:
            notes.append("derating: the drive was not seen at a torque limit between its continuous and its stall "
                         "torque: derate_start not identified (the FMU's default)")

    for name in ("armature", "viscous_friction", "coulomb_friction", "continuous_torque", "thermal_time_constant",
                 "saturation_error", "derivative_time"):
        if name not in est:
            est[name] = Estimate(float(base[name]), None, _UNIT[name], "preset")
    check = simulate_loop(u[TIME], cmd, rig, {k: e.value for k, e in est.items()}, b_e, load_model,
                          loop_period=rig.torque_hold or 0.001)
    residuals["closed_loop_rms_angle [rad]"] = float(np.sqrt(np.mean((check - theta) ** 2)))
    return Identification(est, residuals, notes, samples)


_UNIT = {"armature": "kg.m2", "viscous_friction": "N.m.s/rad", "coulomb_friction": "N.m", "continuous_torque": "N.m",
         "thermal_time_constant": "s", "saturation_error": "rad", "derivative_time": "s"}


def simulate_loop(t: np.ndarray, command: np.ndarray, rig: BenchRig, p: Mapping[str, float], b_e: float,
                  load: np.ndarray | None, friction_velocity: float = 0.01, loop_period: float = 0.001) -> np.ndarray:
    """The angle at the log's samples of the servo with parameters `p` on the rig, from the
    command (Servo.fmu's law sampled every `loop_period`, at most the log's interval, and
    held; the command and its rate interpolated between samples; the load integrated as
    servo_bench does); the torque limit follows `load` (the thermal load per sample)."""
    h_log = float(t[1] - t[0])
    sub = max(1, int(round(h_log / loop_period)))
    h = h_log / sub
    kp = p["stall_torque"] / p["saturation_error"]
    kv = kp * max(0.0, p["derivative_time"])
    half = 0.5 * p["backlash"]
    damping, coulomb = b_e + p["viscous_friction"], p["coulomb_friction"]
    inertia = rig.load_inertia + p["armature"]
    if load is None:
        limit = np.full(len(t), p["stall_torque"])
    else:
        limit = torque_limit_of(load, p["stall_torque"], p["continuous_torque"], p.get("derate_start", 0.9))
    rate = command_rate(t, command)
    fine = np.arange(len(t) * sub) / sub   # in samples
    cmd_fine = np.interp(fine, np.arange(len(t)), command)
    rate_fine = np.interp(fine, np.arange(len(t)), rate)
    out = np.empty(len(t))
    th = om = 0.0
    for j in range(len(fine)):
        i = j // sub
        if j % sub == 0:
            out[i] = th
        e = cmd_fine[j] - th
        e = e - half if e > half else (e + half if e < -half else 0.0)
        a = kp * e + kv * (rate_fine[j] - om)
        lim = limit[i]
        a = lim if a > lim else (-lim if a < -lim else a)
        acc = (a - damping * om - coulomb * math.tanh(om / friction_velocity) - rig.spring * th) / inertia
        th, om = th + om * h + 0.5 * acc * h * h, om + acc * h
    return out


# ---------------------------------------------------------------------- outputs

def _servo_ranges() -> dict[str, tuple[float, float]]:
    """Servo.fmu's declared range of each per-joint parameter (of servo 1) and derate_start."""
    from ...cosim.model_description import read_fmu
    from ...paths import fmu_path
    md = read_fmu(fmu_path("Servo"), test_members=False)
    out = {}
    for v in md.modelVariables:
        name = v.name.replace("[1]", "")
        if v.causality == "parameter" and v.min is not None and ("[" not in v.name or v.name.endswith("[1]")):
            out[name] = (float(v.min), float(v.max))
    return out


def _servo_start(name: str) -> float:
    """Servo.fmu's start value of a parameter (its default)."""
    from ...cosim.model_description import read_fmu
    from ...paths import fmu_path
    md = read_fmu(fmu_path("Servo"), test_members=False)
    return float(next(v.start for v in md.modelVariables if v.name == name))


TABLE_ORDER = ("stall_torque", "no_load_speed", "saturation_error", "derivative_time", "viscous_friction",
               "coulomb_friction", "armature", "backlash", "continuous_torque", "thermal_time_constant", "derate_start")


def servo_table(result: Identification, preset: str, source: str) -> tuple[str, list[str]]:
    """The scenario's `servo` table (docs/scenarios.md, "servo") as TOML text, each value
    inside Servo.fmu's declared range (a value the fit put outside is clipped and said so)."""
    ranges = _servo_ranges()
    lines = [f"# Servo.fmu parameters identified from {source} by `robofish identify servo`;",
             "# paste into a scenario (it is its top-level `servo` table) or append this file to one.",
             "# identification.json beside it has each value's standard deviation and how it was obtained.",
             "[servo]", f'preset = "{preset}"   # every parameter not listed']
    clipped = []
    for name in TABLE_ORDER:
        e = result.parameters.get(name)
        if e is None:
            continue
        value = e.value
        lo, hi = ranges[name]
        if name == "continuous_torque":
            hi = min(hi, result.parameters["stall_torque"].value)
        if not lo <= value <= hi and abs(min(max(value, lo), hi) - value) > 2.0 * (e.sigma or 0.0):
            clipped.append(f"{name}: the fit gave {value:.6g} {e.unit}, outside Servo.fmu's range [{lo:g}, {hi:g}]: "
                           f"written as {min(max(value, lo), hi):.6g}")
        value = min(max(value, lo), hi)
        sigma = f" +- {e.sigma:.2g}" if e.sigma is not None else ""
        lines.append(f"{name} = {value!r}   # {e.unit}, {e.how}{sigma}")
    return "\n".join(lines) + "\n", clipped


def report(result: Identification, source: str, bench: Bench, truth: Mapping[str, float] | None = None) -> dict:
    p = result.parameters
    b_e = p["stall_torque"].value / p["no_load_speed"].value
    p_cont = p["continuous_torque"].value ** 2 / b_e
    derived = {"kp [N.m/rad]": p["stall_torque"].value / p["saturation_error"].value,
               "back_emf_damping [N.m.s/rad]": b_e,
               "continuous_copper_loss [W]": p_cont,   # P_cont: the copper loss at thermal load 1
               "thermal_resistance [K/W]": bench.rig.allowed_rise / p_cont if bench.has_thermal else None}
    out = {"log": source, "preset": bench.preset, "rig": bench.rig.__dict__,
           "parameters": {k: e.as_dict() for k, e in result.parameters.items()}, "derived": derived,
           "residuals": result.residuals, "samples": result.samples, "notes": result.notes}
    if truth is not None:
        out["truth"] = dict(truth)
        out["relative_error"] = {k: (e.value - truth[k]) / truth[k] for k, e in result.parameters.items()
                                 if e.how == "fitted" and truth.get(k)}
    return out


def main(args) -> int:
    """The `robofish identify servo` verb (cli.py)."""
    from ...outputs import OutputFolder, write_json, write_text
    out = Path(args.out)
    truth = None
    if args.simulate:
        if args.log is not None:
            raise InputError(f"--simulate writes its own log: give no LOG (got {args.log})")
        from .bench import bench_protocol, simulate_bench, write_log
        from ...cosim.servo_system import servo_parameters
        tc = args.thermal_time_constant
        if tc is not None and not (math.isfinite(tc) and 1.0 <= tc <= 1e5):
            raise InputError(f"--thermal-time-constant {tc:g}: expected a number of seconds in [1, 1e5] "
                             f"(Servo.fmu's range)")
        bench = read_bench(args.bench) if args.bench else default_bench(args.preset)
        overrides = {} if args.thermal_time_constant is None else {"thermal_time_constant": args.thermal_time_constant}
        truth = {**SERVO_PRESETS[args.preset], **overrides, "derate_start": _servo_start("derate_start")}
        params = {k: v for k, v in servo_parameters(args.preset, **overrides).items() if k.endswith("[1]")}
        servo = {k[:-3]: v for k, v in params.items()}
        stiffness = math.sqrt(servo["stall_torque"] / servo["saturation_error"]
                              / (bench.rig.load_inertia + servo["armature"]))
        if stiffness * BENCH_STEP > 0.3:
            raise InputError(f"--preset {args.preset}: its loop (natural frequency {stiffness:.3g} rad/s on this rig) "
                             f"is too stiff for the bench's {BENCH_STEP * 1e3:g} ms servo loop: no servo to put on a "
                             f"bench")
        t, command = bench_protocol(servo, bench.rig, rate=1.0 / BENCH_STEP)
        with OutputFolder(out, SIMULATED + OUTPUTS):
            print(f"simulating {t[-1]:.0f} s of the bench protocol (Servo.fmu, preset {args.preset}) ...")
            sim = simulate_bench(t, command, bench.rig, args.preset, seed=args.seed, **overrides)
            log_path = write_log(out / "bench_log.csv", sim)
            write_text(out / "bench.toml", bench_text(bench))
            print(f"wrote {log_path} and {out / 'bench.toml'}")
        args.log, args.bench = log_path, out / "bench.toml"
    if args.log is None:
        raise InputError("a bench log is required: robofish identify servo LOG.csv --bench bench.toml "
                         "(or --simulate)")
    if args.bench is None:
        raise InputError("--bench FILE is required with a log: the rig's load inertia, the servo's datasheet "
                         "figures, the torque constant and the thermal reference (docs/servo_identification.md)")
    bench = read_bench(args.bench)
    log = read_log(args.log)
    try:
        result = identify(log, bench)
    except InputError as e:
        raise InputError(f"{args.log}: {e}") from None
    table, clipped = servo_table(result, bench.preset, Path(args.log).name)
    result.notes.extend(clipped)
    with OutputFolder(out, OUTPUTS):
        write_text(out / "servo_table.toml", table)
        write_json(out / "identification.json", report(result, str(args.log), bench, truth))
    print(format_result(result, truth))
    for n in result.notes:
        print(f"note: {n}")
    print(f"wrote {out / 'servo_table.toml'} and {out / 'identification.json'}")
    return 0


def default_bench(preset: str) -> Bench:
    """The simulated bench's rig for a preset: an arm of the servo's own reflected inertia,
    a spring that takes the protocol's hold (0.8x stall) at 0.6 rad, current sensed
    at a 12 V supply's torque constant (V / no-load speed), winding limit 60 K above 25 degC."""
    p = SERVO_PRESETS[preset]
    rig = BenchRig(load_inertia=round(max(p["armature"], 0.005), 4), spring=round(0.8 * p["stall_torque"] / 0.6, 3),
                   torque_constant=12.0 / p["no_load_speed"], ambient=25.0, allowed_rise=60.0,
                   torque_hold=BENCH_STEP)
    known = {k: p[k] for k in ("stall_torque", "no_load_speed", "backlash")}
    return Bench(rig, preset, known, has_thermal=True)


def format_result(result: Identification, truth: Mapping[str, float] | None = None) -> str:
    rows = [f"{'parameter':<24}{'value':>12}{'sigma':>11}  {'unit':<10}how" + ("       true   error" if truth else "")]
    for name in TABLE_ORDER:
        e = result.parameters.get(name)
        if e is None:
            continue
        sigma = f"{e.sigma:11.3g}" if e.sigma is not None else " " * 11
        row = f"{name:<24}{e.value:12.5g}{sigma}  {e.unit:<10}{e.how:<7}"
        if truth and name in truth:
            row += f"{truth[name]:10.4g}" + (f" {100 * (e.value - truth[name]) / truth[name]:+6.1f} %"
                                             if e.how == "fitted" and truth[name] else "")
        rows.append(row)
    rows += [f"residual {k}: {v:.3g}" for k, v in result.residuals.items()]
    return "\n".join(rows)
