"""What a frame of `robofish animate` costs (issue 25 item 6): the drawing loop as it
was (a pyplot figure, matplotlib's FuncAnimation, the writer's savefig drawing the whole
figure for each frame, and draw_idle drawing it once more) beside the new one
(figures/animate.py FrameRenderer: laid out once, the still parts restored, only what
moves drawn), in one process on the same frames; then the whole animation both ways.

    .venv/bin/python bench/animate.py TRACE [--end 5] [--repeat 3] [--whole]

The old code path lives here only, for this comparison.  Drawing loop: frames/s over
wall time and over the process's CPU time (robust to other jobs on the machine), best
of --repeat, old and new taking turns; "new, full redraw" is the new figure drawn whole
each frame (FrameRenderer.frame(fast=False)), to show what drawing once and blitting
buys beyond drawing once per frame.  --whole: also the whole command's work, old (its
default without a system ffmpeg: a GIF through PillowWriter) and new (MP4 through
imageio-ffmpeg; GIF through Pillow), wall time (ffmpeg runs in a process of its own).
"""
from __future__ import annotations

import argparse
import io
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from robofish_cosim.figures.animate import (FIGSIZE, FishDrawing, FrameRenderer, Motion,  # noqa: E402
                                            animate_trace, frame_times)


def old_animation(m: Motion, idx: np.ndarray, view: float):
    """(figure, FuncAnimation) as animate_trace built them before issue 25."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib import animation, pyplot as plt
    fig, ax = plt.subplots(figsize=FIGSIZE)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{m.name}: top view following the head", fontsize=10)
    ax.grid(True, lw=0.3, alpha=0.5)
    drawing = FishDrawing(ax, m.body)
    path_xy = np.column_stack([m.x, m.y])

    def draw(i: int):
        k = int(idx[i])
        drawing.update(m.x[k], m.y[k], m.psi[k], m.theta[k], m.current[k], path_xy[:k + 1], float(m.t[k]), view)
        return []
    return fig, animation.FuncAnimation(fig, draw, frames=len(idx), blit=False, repeat=False)


def grab_only_writer():
    """PillowWriter's grab_frame (savefig to RGBA) without keeping or encoding the frame."""
    from matplotlib import animation

    class GrabOnly(animation.AbstractMovieWriter):
        def setup(self, fig, outfile, dpi=None):
            super().setup(fig, outfile, dpi)

        def grab_frame(self, **savefig_kwargs):
            self.fig.savefig(io.BytesIO(), **{**savefig_kwargs, "format": "rgba", "dpi": self.dpi})

        def finish(self):
            pass
    return GrabOnly(fps=20)


def old_loop(m, idx, view, dpi, writer=None, out="unused.gif"):
    from matplotlib import pyplot as plt
    fig, anim = old_animation(m, idx, view)
    try:
        anim.save(out, writer=writer or grab_only_writer(), dpi=dpi)
    finally:
        plt.close(fig)


def new_loop(m, idx, view, dpi, fast=True):
    r = FrameRenderer(m, view, dpi)
    for k in idx:
        r.frame(int(k), fast=fast)
    r.close()


def timed(fn) -> tuple[float, float]:
    w0, c0 = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w0, time.process_time() - c0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trace")
    ap.add_argument("--end", type=float, default=5.0, help="animate 0..END s of the trace (default %(default)s)")
    ap.add_argument("--fps", type=float, default=20.0)
    ap.add_argument("--view", type=float, default=2.0)
    ap.add_argument("--dpi", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--whole", action="store_true", help="also the whole animation, old and new")
    a = ap.parse_args()
    import matplotlib
    m = Motion.of_trace(a.trace)
    times = frame_times(float(m.t[0]), min(a.end, float(m.t[-1])), a.fps, 1.0)
    idx = np.clip(np.searchsorted(m.t, times - 1e-9), 0, len(m.t) - 1)
    print(f"{platform.machine()}, {platform.processor() or '?'}; Python {platform.python_version()}, "
          f"matplotlib {matplotlib.__version__}; {a.trace}, {len(idx)} frames of {FIGSIZE[0] * a.dpi:.0f} x "
          f"{FIGSIZE[1] * a.dpi:.0f} px")
    variants = {"old (FuncAnimation + savefig)": lambda: old_loop(m, idx, a.view, a.dpi),
                "new, full redraw": lambda: new_loop(m, idx, a.view, a.dpi, fast=False),
                "new (blitted)": lambda: new_loop(m, idx, a.view, a.dpi)}
    best = {name: (float("inf"), float("inf")) for name in variants}
    for _ in range(a.repeat):
        for name, fn in variants.items():
            w, c = timed(fn)
            best[name] = (min(best[name][0], w), min(best[name][1], c))
    old_w, old_c = best["old (FuncAnimation + savefig)"]
    print("\ndrawing loop (best of %d)\n| variant | frames/s (wall) | frames/s (CPU) | x old (wall) | x old (CPU) |"
          "\n|---|---:|---:|---:|---:|" % a.repeat)
    for name, (w, c) in best.items():
        print(f"| {name} | {len(idx) / w:.1f} | {len(idx) / c:.1f} | {old_w / w:.1f} | {old_c / c:.1f} |")
    if not a.whole:
        return
    from matplotlib import animation
    print("\nwhole animation (once each)\n| variant | wall (s) | file (MB) |\n|---|---:|---:|")
    with tempfile.TemporaryDirectory() as tmp:
        end = min(a.end, float(m.t[-1]))
        for name, fn, out in (
                ("old: GIF, PillowWriter", lambda o: old_loop(m, idx, a.view, a.dpi, animation.PillowWriter(fps=a.fps),
                                                               o), Path(tmp) / "old.gif"),
                ("new: MP4, imageio-ffmpeg", lambda o: animate_trace(a.trace, o, fps=a.fps, end=end, view=a.view,
                                                                     dpi=a.dpi), Path(tmp) / "new.mp4"),
                ("new: GIF, Pillow", lambda o: animate_trace(a.trace, o, fps=a.fps, end=end, view=a.view, dpi=a.dpi),
                 Path(tmp) / "new.gif")):
            w, _ = timed(lambda: fn(out))
            print(f"| {name} | {w:.1f} | {out.stat().st_size / 1e6:.2f} |")


if __name__ == "__main__":
    main()
