"""The verbs that read an MCAP trace: trace (info, csv, plot) and animate."""
from __future__ import annotations

from pathlib import Path


def _trace(args) -> int:
    from ..io import trace_text as trace
    if args.action == "info":
        print(trace.info(args.file))
        return 0
    if args.action == "csv":
        if not args.topic:
            from ..errors import InputError
            raise InputError(f"--topic is required (one of {', '.join(trace.signal_topics())})")
        if args.out:
            from ..outputs import atomic_path
            with atomic_path(args.out) as tmp, open(tmp, "w", newline="") as f:
                n = trace.to_csv(args.file, args.topic, f)
            print(f"wrote {n} rows to {args.out}")
        else:
            trace.to_csv(args.file, args.topic)
        return 0
    from ..figures.run_plots import plot_trace
    for p in plot_trace(args.file, args.out or Path(args.file).parent, note=print):
        print(f"wrote {p}")
    return 0


def _animate(args) -> int:
    from ..figures.animate import animate_trace, ffmpeg_available
    out = Path(args.out) if args.out else Path(args.file).parent / ("animation.mp4" if ffmpeg_available()
                                                                     else "animation.gif")
    written = animate_trace(args.file, out, fps=args.fps, speed=args.speed, start=args.start, end=args.end,
                            view=args.view, note=print)
    if written != out:
        print(f"ffmpeg is not installed: a GIF instead of {out.name}")
    print(f"wrote {written}")
    return 0


def add_parsers(sub) -> None:
    """trace and animate, in `robofish --help`'s order."""
    p = sub.add_parser("trace", help="MCAP traces: info, csv (one topic), plot")
    p.add_argument("action", choices=["info", "csv", "plot"])
    p.add_argument("file", help="trace.mcap")
    p.add_argument("--topic", default=None, help="csv: the topic, e.g. /head/state")
    p.add_argument("--out", default=None, help="csv: output file (default stdout); plot: folder")
    p.set_defaults(func=_trace)

    p = sub.add_parser("animate", help="an MP4 (with ffmpeg) or GIF of a trace: the fish from above, its path, "
                                        "the current")
    p.add_argument("file", help="trace.mcap (or a killed run's trace.mcap.part)")
    p.add_argument("--out", default=None, help="the .mp4 or .gif to write (default: animation.mp4, or "
                                               "animation.gif without ffmpeg, beside the trace)")
    p.add_argument("--fps", type=float, default=20.0, help="frames per second of video (default %(default)s)")
    p.add_argument("--speed", type=float, default=1.0, help="simulated seconds per second of video (default %(default)s)")
    p.add_argument("--start", type=float, default=None, help="from this simulated time (s)")
    p.add_argument("--end", type=float, default=None, help="to this simulated time (s)")
    p.add_argument("--view", type=float, default=2.0, help="width of the view that follows the head (m)")
    p.set_defaults(func=_animate)
