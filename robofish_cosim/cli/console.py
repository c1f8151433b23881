"""The verb that drives a robot over its console link: console (docs/console_link.md)."""
from __future__ import annotations


def _console(args) -> int:
    from ..experiments.console.session import Plan, run_session
    run_session(Plan(port=args.port, baudrate=args.baud, timeout=args.timeout, log=args.log,
                     telemetry_every=args.telemetry_every, set_cpg=args.set_cpg, load_weights=args.load_weights,
                     start=args.start, duration=args.duration, read_layer=args.read_layer, stop=args.stop))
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
