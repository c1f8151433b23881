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


def _frame_bar(name: str, quiet: bool):
    """`on_frame(done, total)` drawing a tqdm bar over the frames on stderr (None when quiet),
    and the bar's closer: `close(erase)`."""
    if quiet:
        return None, lambda erase: None
    bar = None

    def on_frame(done: int, total: int) -> None:
        nonlocal bar
        if bar is None:
            from tqdm import tqdm
            bar = tqdm(total=total, unit="frame", desc=name)
        bar.update(done - bar.n)

    def close(erase: bool) -> None:
        if bar is not None:
            bar.leave = not erase
            bar.close()
    return on_frame, close


def _animate(args) -> int:
    from ..figures.animate import animate_trace
    out = Path(args.out) if args.out else Path(args.file).parent / "animation.mp4"
    on_frame, close_bar = _frame_bar(out.name, args.quiet)
    try:
        written = animate_trace(args.file, out, fps=args.fps, speed=args.speed, start=args.start, end=args.end,
                                view=args.view, dpi=args.dpi, note=print, on_frame=on_frame)
    except BaseException:
        close_bar(erase=True)  # so that the error line stands alone
        raise
    close_bar(erase=False)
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

    p = sub.add_parser("animate", help="an MP4 (ffmpeg through imageio-ffmpeg) or GIF of a trace: the fish from "
                                        "above, its path, the current")
    p.add_argument("file", help="trace.mcap (or a killed run's trace.mcap.part)")
    p.add_argument("--out", default=None, help="the .mp4 or .gif to write, its suffix picks the format (default: "
                                               "animation.mp4 beside the trace; a GIF, said so, without ffmpeg)")
    p.add_argument("--fps", type=float, default=20.0, help="frames per second of video, 1 to 60 (default %(default)s)")
    p.add_argument("--speed", type=float, default=1.0, help="simulated seconds per second of video (default %(default)s)")
    p.add_argument("--start", type=float, default=None, help="from this simulated time (s)")
    p.add_argument("--end", type=float, default=None, help="to this simulated time (s)")
    p.add_argument("--view", type=float, default=2.0, help="width of the view that follows the head (m)")
    p.add_argument("--dpi", type=float, default=100, help="pixels per inch of the 6.4 x 4.8 in frame, 20 to 519 "
                                                          "(default %(default)s: 640 x 480)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_animate)
