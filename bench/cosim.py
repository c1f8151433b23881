"""Benchmark: the same coupled NCPG + Pike system, the same communication step and
duration, run by (a) robofish_cosim's master with its compiled stepping kernel (the
default), (a') the same master stepping in its Python loop ($ROBOFISH_KERNEL=python, the
master before issue 24), (b) a plain loop over fmpy's FMU2Slave get/set/doStep, (c)
fmpy.ssp.simulate_ssp on the exported SSP, (d) OSP libcosim through libcosimpy, (e) a
native C loop (bench/native_loop.c, built here: the same FMU binaries through dlopen,
started from the master's own initial state, stepped with the master's calls).  All in
one run, the runners taking turns `--repeat` times; each figure is the best of its runs;
ratios are wall time / the master's.  `--only-master`: (a), (a') and (e).

Then the servo system (the default configuration: NCPG, Servo and the torque-driven
pike) by (a), (a') and (e).

    python bench/cosim.py [--duration 20] [--steps 0.001 0.01] [--repeat 3] [--skip-ssp] [--only-master]
"""
from __future__ import annotations

import argparse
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

from robofish_cosim.cosim.plan import JACOBI  # noqa: E402
from robofish_cosim.paths import fmu_path  # noqa: E402
from robofish_cosim.cosim.fish import PikeSystem  # noqa: E402
from robofish_cosim.cosim.system import JOINT_SIGNALS, PIKE_OUTPUTS  # noqa: E402


def servo_system(h):
    from robofish_cosim.scenario import parse_scenario
    sc = parse_scenario({"name": "bench", "duration": 1.0, "configuration": "bounded", "comm_step": h},
                        source="bench")
    return PikeSystem(**sc.system_arguments())


def bench_master(h, T, kernel, make=PikeSystem):
    before = os.environ.get("ROBOFISH_KERNEL")
    os.environ["ROBOFISH_KERNEL"] = kernel
    try:
        fish = make(h)
    finally:
        if before is None:
            del os.environ["ROBOFISH_KERNEL"]
        else:
            os.environ["ROBOFISH_KERNEL"] = before
    with fish:
        assert fish.master.kernel == kernel, fish.master.kernel_reason
        n = fish.steps_for(T)
        t0 = time.perf_counter()
        fish.run(steps=n, record=False)
        el = time.perf_counter() - t0
        return el, fish.master.value("pike.x")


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
    subprocess.run(["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-o", str(exe),
                    str(ROOT / "bench" / "native_loop.c"), f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-ldl"],
                   check=True)
    return exe


def native_plan(fish, steps) -> str:
    """bench/native_loop.c's input: the initialized master's FMUs (library, GUID, resources,
    serialized state), signals and per-step calls (Gauss-Seidel, no input derivatives)."""
    m = fish.master
    assert m.scheme != JACOBI and not any(m._der_active)
    lines = [f"{len(m.fmus)} {len(m.signals)} {len(m.plans)} {steps} {m.step_size!r} {m.time!r}"]
    for name, f in zip(m.names, m.fmus):
        state = f.get_state()
        data = f.serialize_state(state)
        f.free_state(state)
        lines.append(f"{f._slave.dll._name} {f.guid} {Path(f.unzip_dir, 'resources').as_uri()} {name} {len(data)} "
                     f"{data.hex()}")
    lines.append(" ".join(float(x).hex() for x in m.signals))
    for p in m.plans:
        gather = [] if p.gather is None else [int(i) for i in p.gather]
        lines.append(" ".join(map(str, [p.index, int(p.connected), 1, len(gather), *gather, p.n_in, *p.in_vr,
                                        int(p.gather is not None), p.in_offset or 0, p.n_out, *p.out_vr,
                                        p.out_offset])))
    lines.append(str(m.index("pike.x")))
    return "\n".join(lines) + "\n"


def bench_native(exe, h, T, make=PikeSystem):
    with make(h) as fish:
        plan = native_plan(fish, fish.steps_for(T))
        out = subprocess.run([str(exe)], input=plan, capture_output=True, text=True, check=True)
    sec, x = out.stdout.split()
    return float(sec), float.fromhex(x)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--steps", type=float, nargs="+", default=[0.001, 0.01])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--skip-ssp", action="store_true")
    ap.add_argument("--only-master", action="store_true", help="only (a), (a') and (e)")
    a = ap.parse_args(argv)
    T = a.duration
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, Python {platform.python_version()}, "
          f"numpy {np.__version__}; duration {T} s of simulated time; best of {a.repeat}")
    with tempfile.TemporaryDirectory() as tmp:
        exe = build_native(tmp)
        systems = [("NCPG + Pike (the paper's system)", PikeSystem, True),
                   ("NCPG + Servo + Pike (the default configuration)", servo_system, False)]
        for title, make, others in systems:
            for h in a.steps:
                runs = {"(a) robofish master, compiled kernel": lambda: bench_master(h, T, "native", make),
                        "(a') robofish master, Python loop": lambda: bench_master(h, T, "python", make),
                        "(b) plain fmpy FMU2Slave loop": lambda: bench_fmpy_loop(h, T),
                        "(c) fmpy.ssp.simulate_ssp": (lambda: bench_ssp(h, T, tmp)) if not a.skip_ssp else None,
                        "(d) OSP libcosim (libcosimpy)": lambda: bench_libcosim(h, T),
                        "(e) native C loop (dlopen)": lambda: bench_native(exe, h, T, make)}
                runs = {k: v for k, v in runs.items() if v is not None and
                        ((others and not a.only_master) or k[:3] in ("(a)", "(a'", "(e)"))}
                res: dict = {}
                for r in range(a.repeat):  # the runners take turns, so that a busy moment hits all alike
                    for name, fn in runs.items():
                        if "ssp" in name and r > 0:  # it takes long and varies little
                            continue
                        got = fn()
                        if name not in res or got[0] < res[name][0]:
                            res[name] = got
                base = res["(a) robofish master, compiled kernel"][0]
                n = int(round(T / h))
                print(f"\n## {title}, communication step {h * 1e3:g} ms ({n} steps)\n")
                print("| runner | wall time (s) | us / step | time / master's | final x (m) |")
                print("|---|---:|---:|---:|---:|")
                for name, (el, x) in res.items():
                    print(f"| {name} | {el:.4f} | {el / n * 1e6:.2f} | {el / base:.2f} | {x:.6f} |")
                native = res["(e) native C loop (dlopen)"]
                python = res["(a') robofish master, Python loop"]
                print(f"\nmaster / native C loop: {base / native[0]:.3f} (Python loop: {python[0] / native[0]:.3f}); "
                      f"final x {'identical' if native[1] == res['(a) robofish master, compiled kernel'][1] == python[1] else 'DIFFERENT'}")


if __name__ == "__main__":
    main()
