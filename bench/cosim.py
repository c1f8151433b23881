"""Benchmark: the same coupled NCPG + Pike system, the same communication step and
duration, run by (a) robofish_cosim's master (its plain loop over the plans), (a') the
same master with the stepping loop generated as Python source instead (the kernel the
master used to have, kept here for this comparison), (b) a plain loop over fmpy's
FMU2Slave get/set/doStep, (c) fmpy.ssp.simulate_ssp on the exported SSP, (d) OSP
libcosim through libcosimpy, (e) a native C loop (bench/native_loop.c, built here,
calling the same FMU binaries through dlopen).  All in one run, the runners taking
turns `--repeat` times; each figure is the best of its runs; ratios are wall time / the
master's.  `--only-master`: (a) and (a') only.

Then the two kernels alone, as the decision between them needs it on a busy machine:
many short runs (`--chunk` steps each) taking turns, `--rounds` times: the minimum per
step of each and the median of the ratios of consecutive turns; on the pike system at each step and on two connected test FMUs that
compute nothing (tests/testfmus/flagcheck, built here), where the master's own cost per
step is all there is.

    python bench/cosim.py [--duration 20] [--steps 0.001 0.01] [--repeat 3] [--skip-ssp] [--only-master]
                          [--rounds 300] [--chunk 200]
"""
from __future__ import annotations

import argparse
import itertools
import linecache
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from robofish_cosim.cosim.master import Master  # noqa: E402
from robofish_cosim.cosim.plan import JACOBI, StepFailed  # noqa: E402
from robofish_cosim.paths import fmu_path  # noqa: E402
from robofish_cosim.cosim.fish import PikeSystem  # noqa: E402
from robofish_cosim.cosim.system import JOINT_SIGNALS, NCPG_OUTPUTS, PIKE_OUTPUTS  # noqa: E402


_SERIAL = itertools.count(1)


def generated_kernel(master: Master, record: bool = False):
    """The master's stepping loop written out as Python source for its plans, every call
    spelled out with its arguments bound to globals (no loop over FMUs, no attribute
    look-ups), compiled and registered in linecache (tracebacks show its lines).  The
    same calls, in the same order, as the master's own loop; `record` bakes the copy of
    `signals` into `rec` after each step in (the master's loop checks `rec` instead).
    Returns (kernel, source); `use_generated_kernel` puts it in the master."""
    plans = master.plans
    env: dict = {"StepFailed": StepFailed, "signals": master.signals, "take": np.take,
                 "dact": master._der_active, "progress": master._progress}
    set_lines: list[list[str]] = []
    der_lines: list[list[str]] = []
    step_lines: list[list[str]] = []
    get_lines: list[list[str]] = []
    for i, p in enumerate(plans):
        c = p.calls
        env.update({f"c{i}": c.component, f"set{i}": c.setReal, f"get{i}": c.getReal,
                    f"do{i}": c.doStep, f"setder{i}": c.setRealInputDerivatives})
        s: list[str] = []
        if p.connected:
            if p.gather is not None:
                env[f"gidx{i}"], env[f"gbuf{i}"] = p.gather, p.gather_buf
                s.append(f"take(signals, gidx{i}, out=gbuf{i})")
            env[f"invr{i}"], env[f"inp{i}"] = p.in_vr, p.in_ptr
            s.append(f"st = set{i}(c{i}, invr{i}, {p.n_in}, inp{i})")
            s.append(f"if st > 1: raise StepFailed(k, {i}, 'fmi2SetReal', st)")
        set_lines.append(s)
        d: list[str] = []
        if p.der is not None:
            env[f"dvr{i}"], env[f"dord{i}"], env[f"dval{i}"] = p.der.vr, p.der.order, p.der.ptr
            d.append(f"if dact[{i}]:")
            d.append(f"    st = setder{i}(c{i}, dvr{i}, {p.der.n}, dord{i}, dval{i})")
            d.append(f"    if st > 1: raise StepFailed(k, {i}, 'fmi2SetRealInputDerivatives', st)")
        der_lines.append(d)
        step_lines.append([f"st = do{i}(c{i}, t, h, no_set_prior)",
                           f"if st > 1: raise StepFailed(k, {i}, 'fmi2DoStep', st)"])
        env[f"outvr{i}"], env[f"outp{i}"] = p.out_vr, p.out_ptr
        get_lines.append([f"st = get{i}(c{i}, outvr{i}, {p.n_out}, outp{i})",
                          f"if st > 1: raise StepFailed(k, {i}, 'fmi2GetReal', st)"])
    body: list[str] = []
    n = len(plans)
    if master.scheme == JACOBI:
        for i in range(n):
            body += set_lines[i] + der_lines[i]
        for i in range(n):
            body += step_lines[i]
        for i in range(n):
            body += get_lines[i]
    else:
        for i in range(n):
            body += set_lines[i] + der_lines[i] + step_lines[i] + get_lines[i]
    if record:
        body.append("rec[k] = signals")
    lines = ["def kernel(k0, n, t0, h, rec, no_set_prior):",
             "    k = 0",
             "    try:",
             "        for k in range(n):",
             "            t = t0 + (k0 + k) * h"]
    lines += ["            " + b for b in body]
    lines += ["    except BaseException:",
              "        progress[0] = k",
              "        raise",
              "    return n"]
    src = "\n".join(lines) + "\n"
    filename = f"<generated master kernel {next(_SERIAL)}: {master.scheme}{', record' if record else ''}>"
    linecache.cache[filename] = (len(src), None, src.splitlines(True), filename)
    exec(compile(src, filename, "exec"), env)
    return env["kernel"], src


def use_generated_kernel(master: Master, record: bool = False) -> str:
    """Make `master` step with the generated kernel; returns its source."""
    kernel, src = generated_kernel(master, record)
    master._kernel = kernel
    return src


def bench_master(h, T, generated=False):
    with PikeSystem(h) as fish:
        if generated:
            use_generated_kernel(fish.master)
        n = fish.steps_for(T)
        t0 = time.perf_counter()
        fish.run(steps=n, record=False)
        el = time.perf_counter() - t0
        return el, fish.master.value("pike.x")


def compare_kernels(make, rounds, chunk):
    """make(generated) -> (master, step(n)); short runs taking turns; us per step, each kernel."""
    made = {g: make(g) for g in (False, True)}
    times: dict[bool, list[float]] = {False: [], True: []}
    try:
        for _ in range(rounds):
            for g, (m, step) in made.items():
                t0 = time.perf_counter()
                step(chunk)
                times[g].append((time.perf_counter() - t0) / chunk * 1e6)
        same = np.array_equal(made[False][0].signals, made[True][0].signals)
    finally:
        for m, _ in made.values():
            m.close()
    return {g: np.array(t) for g, t in times.items()}, same


def pike_for_kernels(h, generated):
    fish = PikeSystem(h)
    if generated:
        use_generated_kernel(fish.master)

    def step(n):
        if fish.master.step_index + n > fish.steps_for(60.0):  # keep both in the same stretch of the swim
            fish.reset()
        fish.run(steps=n, record=False)
    return fish.master, step


def idle_pair_for_kernels(path, generated):
    from robofish_cosim.cosim.fmu import FMU
    m = Master({"a": FMU(path, "a"), "b": FMU(path, "b")}, [("a.y", "b.u")], 0.001, parameters={"a": {"u": 1.0}})
    if generated:
        use_generated_kernel(m)
    m.initialize()
    return m, m.step


def print_kernel_comparison(name, times, same):
    """Minimum per step of each, and the median of the ratios of turns run one after the
    other (the fairer figure while other processes come and go)."""
    lo, gen = times[False], times[True]
    print(f"| {name} | {lo.min():.2f} | {gen.min():.2f} | {lo.min() / gen.min():.3f} | "
          f"{np.median(lo / gen):.3f} | {'yes' if same else 'NO'} |")


def bench_fmpy_loop(h, T):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    out = {}
    for name, model in (("ncpg", "NCPG"), ("pike", "Pike")):
        path = str(fmu_path(model))
        md = read_model_description(path)
        s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName=name)
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        out[name] = (s, {v.name: v.valueReference for v in md.modelVariables})
    (n_, nv), (p_, pv) = out["ncpg"], out["pike"]
    j_out = [nv[s] for s in JOINT_SIGNALS]
    j_in = [pv[s] for s in JOINT_SIGNALS]
    p_out = [pv[s] for s in PIKE_OUTPUTS]
    vals = n_.getReal(j_out)
    steps = int(round(T / h))
    t0 = time.perf_counter()
    for k in range(steps):
        t = k * h
        p_.setReal(j_in, vals)
        p_.doStep(t, h)
        po = p_.getReal(p_out)
        n_.doStep(t, h)
        vals = n_.getReal(j_out)
    el = time.perf_counter() - t0
    for s in (n_, p_):
        s.terminate()
        s.freeInstance()
    return el, po[0]


def bench_ssp(h, T, tmp):
    from fmpy.ssp.simulation import simulate_ssp
    from robofish_cosim.io.ssp import export_ssp
    path = export_ssp(Path(tmp) / "bench.ssp")
    t0 = time.perf_counter()
    res = simulate_ssp(str(path), stop_time=T, step_size=h)  # includes extraction + instantiation
    return time.perf_counter() - t0, float(res["pike.x"][-1])


def bench_libcosim(h, T):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimSlave import CosimLocalSlave
    log_output_level(CosimLogLevel.ERROR)  # its debug log would dominate the timing
    ex = CosimExecution.from_step_size(int(round(h * 1e9)))
    ni = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmu_path("NCPG")), instance_name="ncpg"))
    pi = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmu_path("Pike")), instance_name="pike"))
    vr = lambda idx: {v.name.decode() if isinstance(v.name, bytes) else v.name: v.reference  # noqa: E731
                      for v in ex.slave_variables(idx)}
    nv, pv = vr(ni), vr(pi)
    for s in JOINT_SIGNALS:
        ex.connect_real_variables(ni, nv[s], pi, pv[s])
    from libcosimpy.CosimObserver import CosimObserver
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    ex.step(1)  # initialization happens on the first step: keep it out of the timing
    n = int(round(T / h)) - 1
    t0 = time.perf_counter()
    ex.step(n)
    el = time.perf_counter() - t0
    x = obs.last_real_values(pi, [pv["x"]])[0]
    return el * (n + 1) / n, float(x)


def build_native(tmp):
    import fmpy
    exe = Path(tmp) / "native_loop"
    subprocess.run(["gcc", "-O2", "-o", str(exe), str(ROOT / "bench" / "native_loop.c"),
                    f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-ldl"], check=True)
    return exe


def bench_native(exe, h, T, tmp):
    from fmpy import extract, read_model_description
    args, vrs = [], []
    mds = {}
    for model in ("NCPG", "Pike"):
        path = str(fmu_path(model))
        md = read_model_description(path)
        d = extract(path, unzipdir=str(Path(tmp) / model))
        so = Path(d) / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
        mds[model] = {v.name: v.valueReference for v in md.modelVariables}
        args += [str(so), md.guid]
    args += [Path(Path(tmp) / "NCPG" / "resources").as_uri(), Path(Path(tmp) / "Pike" / "resources").as_uri()]
    ncpg_block = [s for s in NCPG_OUTPUTS if s not in JOINT_SIGNALS] + list(JOINT_SIGNALS)  # as the master lays it out
    vrs += [mds["NCPG"][s] for s in JOINT_SIGNALS] + [mds["NCPG"][s] for s in ncpg_block]
    vrs += [mds["Pike"][s] for s in [*JOINT_SIGNALS, "current_x", "current_y"]] + [mds["Pike"][s] for s in PIKE_OUTPUTS]
    out = subprocess.run([str(exe), args[0], args[1], args[2], args[3], args[4], args[5], repr(h), repr(T)],
                         input=" ".join(map(str, vrs)), capture_output=True, text=True, check=True)
    steps, sec, x, u = out.stdout.split()
    return float(sec), float(x)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--steps", type=float, nargs="+", default=[0.001, 0.01])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--skip-ssp", action="store_true")
    ap.add_argument("--only-master", action="store_true", help="only (a) and (a'): the two kernels")
    ap.add_argument("--rounds", type=int, default=300, help="kernel comparison: turns of each kernel")
    ap.add_argument("--chunk", type=int, default=200, help="kernel comparison: steps per turn")
    a = ap.parse_args(argv)
    T = a.duration
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, Python {platform.python_version()}, "
          f"numpy {np.__version__}; duration {T} s of simulated time; best of {a.repeat}")
    with tempfile.TemporaryDirectory() as tmp:
        exe = build_native(tmp) if not a.only_master else None
        for h in a.steps:
            runs = {"(a) robofish master": lambda: bench_master(h, T),
                    "(a') robofish master, generated kernel": lambda: bench_master(h, T, generated=True),
                    "(b) plain fmpy FMU2Slave loop": lambda: bench_fmpy_loop(h, T),
                    "(c) fmpy.ssp.simulate_ssp": (lambda: bench_ssp(h, T, tmp)) if not a.skip_ssp else None,
                    "(d) OSP libcosim (libcosimpy)": lambda: bench_libcosim(h, T),
                    "(e) native C loop (dlopen)": lambda: bench_native(exe, h, T, tmp)}
            runs = {k: v for k, v in runs.items() if v is not None and (not a.only_master or k.startswith("(a"))}
            res: dict = {}
            for r in range(a.repeat):  # the runners take turns, so that a busy moment hits all alike
                for name, fn in runs.items():
                    if "ssp" in name and r > 0:  # it takes long and varies little
                        continue
                    got = fn()
                    if name not in res or got[0] < res[name][0]:
                        res[name] = got
            base = res["(a) robofish master"][0]
            n = int(round(T / h))
            print(f"\n## communication step {h * 1e3:g} ms ({n} steps)\n")
            print("| runner | wall time (s) | us / step | time / master's | final x (m) |")
            print("|---|---:|---:|---:|---:|")
            for name, (el, x) in res.items():
                print(f"| {name} | {el:.4f} | {el / n * 1e6:.2f} | {el / base:.2f} | {x:.6f} |")
            gen = res["(a') robofish master, generated kernel"]
            print(f"\nplain loop / generated kernel: {base / gen[0]:.3f} (wall time), "
                  f"final x {'identical' if gen[1] == res['(a) robofish master'][1] else 'DIFFERENT'}")

        sys.path.insert(0, str(ROOT / "tests"))
        from testfmus import flagcheck_fmu
        idle = flagcheck_fmu(Path(tmp) / "flagcheck")
        print(f"\n## the two kernels alone: {a.rounds} turns of {a.chunk} steps each, us / step\n")
        print("| system | loop, min | generated, min | loop / generated (min) | loop / generated (median of turns) "
              "| signals identical |")
        print("|---|---:|---:|---:|---:|---|")
        for h in a.steps:
            times, same = compare_kernels(lambda g: pike_for_kernels(h, g), a.rounds, a.chunk)
            print_kernel_comparison(f"NCPG + Pike, {h * 1e3:g} ms", times, same)
        times, same = compare_kernels(lambda g: idle_pair_for_kernels(idle, g), a.rounds, a.chunk)
        print_kernel_comparison("two idle test FMUs (flagcheck), 1 ms", times, same)


if __name__ == "__main__":
    main()
