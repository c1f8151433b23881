"""The verbs of the console link (docs/console_link.md): console drives a robot over it; pil runs the
firmware under QEMU as the co-simulated pike's controller over it (processor in the loop)."""
from __future__ import annotations


def _console(args) -> int:
    from ..experiments.console.session import Plan, run_session
    run_session(Plan(port=args.port, baudrate=args.baud, timeout=args.timeout, log=args.log,
                     telemetry_every=args.telemetry_every, set_cpg=args.set_cpg, load_weights=args.load_weights,
                     start=args.start, duration=args.duration, read_layer=args.read_layer, stop=args.stop))
    return 0


def _pil(args) -> int:
    import tempfile
    from pathlib import Path
    import numpy as np
    from ..errors import InputError
    from ..experiments.console.pil import build_pil_image, decision_table, run_fmu, run_pil
    fw = Path(args.firmware)
    if args.duration is not None and not (0 < args.duration <= 3600):
        raise InputError(f"--duration {args.duration:g}: expected seconds in (0, 3600]")
    with tempfile.TemporaryDirectory() as tmp:
        elf = build_pil_image(fw, Path(tmp) / "pil.elf")
        r = run_pil(args.scenario, elf, duration=args.duration)
    pil = decision_table(r.decisions)
    for k, t in enumerate(pil["t"]):
        print(f"decision {k + 1} at {t:.2f} s: action {pil['action'][k]}, mean u {pil['mean_u'][k]:.6f} m/s, "
              f"v range {pil['v_range'][k]:.6f} m/s, reward {pil['reward'][k]:.4f}, "
              f"{pil['online_updates'][k]} gradient steps")
    print(f"{r.steps} steps in {r.wall_s:.1f} s (QEMU {r.qemu_cpu_s:.1f} s of CPU), SIM_STEP round trip median "
          f"{1e3 * np.median(r.round_trip_s):.2f} ms, max {1e3 * max(r.round_trip_s):.0f} ms")
    if args.compare_fmu:
        fmu = fw / "Controller.fmu"
        if not fmu.is_file():
            raise InputError(f"--compare-fmu: no {fmu} (export with `robofish export-firmware --fmu`)")
        sil = decision_table(run_fmu(args.scenario, fmu, duration=args.duration).decisions)
        same = len(sil["t"]) == len(pil["t"]) and bool(np.all(sil["action"] == pil["action"])) and \
            bool(np.all(sil["online_updates"] == pil["online_updates"]))
        diffs = ", ".join(f"{k} {np.abs(pil[k] - sil[k]).max():.2g}" for k in ("mean_u", "v_range", "reward")) \
            if len(sil["t"]) == len(pil["t"]) and len(pil["t"]) else "-"
        print(f"Controller.fmu in the same loop: {len(sil['t'])} decisions, "
              f"{'the same actions and updates' if same else 'NOT the same decisions'}; max differences: {diffs}")
        return 0 if same else 1
    return 0


def add_parsers(sub) -> None:
    p = sub.add_parser("console", help="drive a robot (or `firmware/host/console_emulator`) over the console link: "
                                       "start, stop, CPG parameters, weights, telemetry to MCAP (docs/console_link.md)")
    p.add_argument("--port", required=True, help="serial device (e.g. /dev/ttyUSB0) or a pyserial URL")
    p.add_argument("--baud", type=int, default=115200, help="baud rate (default: %(default)s)")
    p.add_argument("--timeout", type=float, default=2.0, metavar="S", help="wait for each reply (default: %(default)s s)")
    p.add_argument("--log", default=None, metavar="TRACE.mcap", help="log the telemetry to this MCAP file")
    p.add_argument("--telemetry-every", type=int, default=None, metavar="TICKS",
                   help="a joint-command frame every TICKS servo ticks (0: none; the robot's default: 20)")
    p.add_argument("--set-cpg", type=float, nargs=7, default=None, metavar=("A1", "A2", "A3", "A4", "L1", "L2", "L3"),
                   help="the agent's amplitudes and phase lags, deg (prior knowledge: 0..60, amplitudes non-decreasing)")
    p.add_argument("--load-weights", default=None, metavar="FILE",
                   help="upload the output layer of an agent.pt, or a layer .npz of --read-layer")
    p.add_argument("--start", action="store_true", help="swim: the N-CPG on the agent's parameters, decisions on")
    p.add_argument("--duration", type=float, default=0.0, metavar="S", help="listen to the telemetry for S seconds")
    p.add_argument("--read-layer", nargs="?", const="-", default=None, metavar="OUT.npz",
                   help="read the learned output layer (and write it to OUT.npz)")
    p.add_argument("--stop", action="store_true", help="rest at the end: amplitudes ramp to 0, decisions off")
    p.set_defaults(func=_console)

    p = sub.add_parser("pil", help="processor in the loop: an export's firmware on the Cortex-M4F under QEMU "
                                   "(mps2-an386, UART on a pty) as the pike's controller (docs/console_link.md)")
    p.add_argument("scenario", help="scenario TOML: the paper's kinematic system or a servo one, no [controller] "
                                    "or [[schedule]]")
    p.add_argument("--firmware", required=True, metavar="DIR", help="the folder of `robofish export-firmware`")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="simulated seconds (default: the scenario's)")
    p.add_argument("--compare-fmu", action="store_true",
                   help="also run DIR/Controller.fmu (--fmu) in the same loop; exit status 1 if a decision differs")
    p.set_defaults(func=_pil)
