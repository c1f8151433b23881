"""One frame of the swimming pike as an RGB array (`body_frame`, the env's
`render_mode="rgb_array"`), drawn from the body geometry of cosim/body.py:
a top view centred on the body with the body outline and the head's path, drawn on
matplotlib's Agg canvas (no pyplot, no display).  Over it: the simulated time, the mean
forward speed and the reward of the last measured period (top left, `LABEL_CORNER`) and
a scale bar with its length in cm (bottom right, `SCALE_BAR_CORNER`)."""
from __future__ import annotations

import numpy as np

from ..cosim.body import BodyGeometry, chain_points


#: (height, width) of a frame in pixels.
RENDER_SIZE = (300, 400)
#: Half the width of the view, in body lengths (nose to fin tip, stretched).
VIEW_HALF_WIDTH = 0.8
#: Where the labels (time, speed, reward) and the scale bar are drawn: matplotlib's
#: `loc` names, the labels growing down from the top left, the bar up from the bottom right.
LABEL_CORNER = "upper left"
SCALE_BAR_CORNER = "lower right"
#: The scale bar is the longest round length (1, 2 or 5 x 10^k m) within this fraction
#: of the view's width.
SCALE_BAR_MAX_FRACTION = 0.25


def scale_bar_length(view_width: float) -> float:
    """The scale bar's length (m) for a view `view_width` m wide: the longest of
    1, 2, 5 x 10^k m within SCALE_BAR_MAX_FRACTION of it."""
    limit = SCALE_BAR_MAX_FRACTION * view_width
    decade = 10.0 ** np.floor(np.log10(limit))
    return float(max(m for m in (1.0, 2.0, 5.0) if m * decade <= limit * (1 + 1e-9)) * decade)


def frame_labels(t: float | None, speed: float | None, reward: float | None) -> list[str]:
    """The label lines drawn on a frame, those given: time (s), mean forward speed u
    (m/s) and reward of the last measured period."""
    lines = []
    if t is not None:
        lines.append(f"t = {t:.1f} s")
    if speed is not None:
        lines.append(f"mean u = {speed:.3f} m/s")
    if reward is not None:
        lines.append(f"reward = {reward:.2f}")
    return lines


def body_frame(x: float, y: float, psi: float, theta, geometry: BodyGeometry, path: np.ndarray | None = None,
               t: float | None = None, speed: float | None = None, reward: float | None = None,
               scale_bar: bool = True) -> np.ndarray:
    """(height, width, 3) uint8: the body (`chain_points`) at head position
    (x, y), heading psi, joint angles theta (rad), and `path` (n x 2 head positions);
    the labels of `frame_labels` (those not None) and, with `scale_bar`, the scale bar."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    h, w = RENDER_SIZE
    fig = Figure(figsize=(w / 100, h / 100), dpi=100)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0, 0, 1, 1))
    p = chain_points([x], [y], [psi], np.asarray(theta, float)[None, :], geometry)[0]
    length = geometry.length
    cx, cy = p.mean(axis=0)  # centred on the body
    half_w = VIEW_HALF_WIDTH * length
    half_h = half_w * h / w
    ax.set_xlim(cx - half_w, cx + half_w)
    ax.set_ylim(cy - half_h, cy + half_h)
    ax.set_aspect("equal")
    ax.set_facecolor("#dceefb")
    ax.set_xticks([])
    ax.set_yticks([])
    if path is not None and len(path):
        ax.plot(path[:, 0], path[:, 1], color="0.35", lw=1.0)
    ax.plot(p[:-1, 0], p[:-1, 1], "-o", ms=3, lw=3, color="tab:blue")
    ax.plot(p[-2:, 0], p[-2:, 1], "-", lw=4, color="tab:orange")
    lines = frame_labels(t, speed, reward)
    if lines:
        from matplotlib.offsetbox import AnchoredText
        ax.add_artist(AnchoredText("\n".join(lines), loc=LABEL_CORNER, prop={"size": 8}, frameon=True,
                                   pad=0.3, borderpad=0.4))
    if scale_bar:
        from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar
        bar = scale_bar_length(2 * half_w)
        ax.add_artist(AnchoredSizeBar(ax.transData, bar, f"{bar * 100:g} cm", SCALE_BAR_CORNER, pad=0.4,
                                      borderpad=0.4, sep=3, frameon=False, size_vertical=0.012 * half_h,
                                      fontproperties={"size": 8}))
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()
