"""`robofish identify servo`: Servo.fmu's parameters of one servo from a bench log.

    robofish identify servo LOG.csv --bench bench.toml --out out/identify
    robofish identify servo --simulate --out out/bench_plan [--bench bench.toml] [--preset standard]

docs/servo_identification.md has the bench protocol, the log and bench file formats
(bench_log.py, bench_file.py), what is fitted and what must be known, and the tolerances the tests hold the fit to.  Stages,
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
equations, the load integrated as on the bench: servo_model.py) and its angle compared with
the log's.  identification_result.py writes what was found.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ...cosim.servo_system import SERVO_PRESETS
from ...errors import InputError
from .bench import ANGLE, COMMAND, CURRENT, TEMPERATURE, TIME, TORQUE, command_rate
from .bench_file import BENCH_STEP, Bench, bench_text, default_bench, read_bench
from .bench_log import read_log
from .fitting import deadzone, linear_fit, lowpass_filter, sigma_of, smoothed, uniform_grid
from .identification_result import Estimate, Identification, servo_start, format_result, report, servo_table
from .servo_model import simulate_loop, thermal_load_of, torque_limit_of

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
SIMULATED = ("bench_log.csv", "bench.toml")


# ---------------------------------------------------------------------- the fit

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
    h, u = uniform_grid(log)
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
    lowpass = lowpass_filter(h)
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
    x, s, rms = linear_fit(A[keep], mech_y[keep], np.array([rig.load_inertia + base["armature"],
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
            sig = sigma_of(sol)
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
    omega = smoothed(theta, h, 1)
    drive = motor + b_e * omega
    err = deadzone(cmd - theta, 0.5 * known["backlash"])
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
        x, s, rms = linear_fit(B[free], drive[free], kpkv)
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
            est["derate_start"] = Estimate(float(sol.x[0]), float(sigma_of(sol)[0]), "1", "fitted")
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


def main(args) -> int:
    """The `robofish identify servo` verb (cli/servo.py)."""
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
        truth = {**SERVO_PRESETS[args.preset], **overrides, "derate_start": servo_start("derate_start")}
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
