"""The trace's 3D scene and the layout's plots drawn off-screen (matplotlib's Agg), from the
trace's own messages: what a Foxglove-like viewer shows for docs/foxglove_layout.json, so that
the picture can be checked by its pixels where no browser is at hand (tests/test_scene_render.py).

The scene: every entity of the trace's SceneUpdate channels shown at time t, at the poses its
/tf gives (io/scene_playback.py), its primitives projected orthographically from above (x
right, y up) and from the side (x right, z up, seen from -y), centred on the followed frame
(the layout's `followTf`).  Spheres, cylinders, cubes and arrows are convex solids: each is
drawn as the filled outline of its projected surface points (their Delaunay triangles, one
path, so that a translucent colour is laid on once); triangle lists as their triangles, lines
as lines of their thickness, texts at their position.  Primitives are laid on from the farthest
to the nearest (the painter's order of their nearest points), so that a line inside a solid
is hidden by it, as a depth buffer would hide it.  The
layout's grid layer (size, divisions, colour, in its frame) is drawn under them.

The plots: each Plot panel of the layout, its series (`/topic.field` or `/topic.field[i]`)
read from the trace's messages (decoded by their schemas) against their log time from the
trace's start, with a cursor at t, as a Plot panel following the playback shows them.
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.scene_playback import Rigid, ScenePlayback, read_scene

BACKGROUND = "#202029"   # the 3D panel's dark background, so that white labels show
PLOT_BACKGROUND = "#ffffff"
DEFAULT_SERIES_COLORS = ("#4e98e2", "#f5774d", "#f7df71", "#61cbff", "#b8c0ff", "#7ad3a6")
PATH = re.compile(r"^(/[^.\s]+)\.([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")
VIEWS = {"top": (0, 1, 2, +1.0), "side": (0, 2, 1, -1.0)}  # view -> (horizontal, vertical, depth axis, near sign)
SPHERE_SAMPLES = (24, 12)
RING_SAMPLES = 32


def _rgba(c) -> tuple[float, float, float, float]:
    return (float(c.r), float(c.g), float(c.b), float(c.a))


def _unit_sphere(n_lon: int, n_lat: int) -> np.ndarray:
    lon = np.linspace(0.0, 2 * np.pi, n_lon, endpoint=False)
    lat = np.linspace(-0.5 * np.pi, 0.5 * np.pi, n_lat)
    lo, la = np.meshgrid(lon, lat)
    return np.column_stack([(np.cos(la) * np.cos(lo)).ravel(), (np.cos(la) * np.sin(lo)).ravel(), np.sin(la).ravel()])


def _ring(rx: float, ry: float, z: float) -> np.ndarray:
    a = np.linspace(0.0, 2 * np.pi, RING_SAMPLES, endpoint=False)
    return np.column_stack([rx * np.cos(a), ry * np.sin(a), np.full_like(a, z)])


@dataclass
class Solid:
    """A convex primitive as points of its surface in the fixed frame."""

    points: np.ndarray
    color: tuple
    entity: str


@dataclass
class Mark:
    """A flat or thin primitive: triangles ((k, 3, 3)), a polyline ((n, 3)) or a text."""

    kind: str
    points: np.ndarray
    color: tuple
    entity: str
    width: float = 0.0   # m, a line's thickness
    text: str = ""


@dataclass
class SceneGeometry:
    """Every primitive shown at one time, in the fixed frame."""

    solids: list[Solid] = field(default_factory=list)
    marks: list[Mark] = field(default_factory=list)


def scene_geometry(playback: ScenePlayback, t_ns: int, fixed_frame: str = "world") -> SceneGeometry:
    """The primitives of every entity shown at t_ns, placed by its frame and its own pose."""
    out = SceneGeometry()
    sphere = _unit_sphere(*SPHERE_SAMPLES)
    for shown in playback.shown(t_ns, fixed_frame):
        e, frame, name = shown.entity, shown.frame_pose, f"{shown.topic}:{shown.entity.id}"
        place = lambda prim: frame @ Rigid.of_pose(prim.pose)  # noqa: E731
        for s in e.spheres:
            out.solids.append(Solid(place(s).apply(0.5 * sphere * [s.size.x, s.size.y, s.size.z]), _rgba(s.color), name))
        for c in e.cylinders:  # axis along its z, bottom at -z/2
            sx, sy, sz = 0.5 * c.size.x, 0.5 * c.size.y, 0.5 * c.size.z
            pts = np.vstack([_ring(sx * c.bottom_scale, sy * c.bottom_scale, -sz), _ring(sx * c.top_scale, sy * c.top_scale, sz)])
            out.solids.append(Solid(place(c).apply(pts), _rgba(c.color), name))
        for b in e.cubes:
            corners = np.array([[i, j, k] for i in (-0.5, 0.5) for j in (-0.5, 0.5) for k in (-0.5, 0.5)])
            out.solids.append(Solid(place(b).apply(corners * [b.size.x, b.size.y, b.size.z]), _rgba(b.color), name))
        for a in e.arrows:  # along its x: the shaft, then the head's cone
            r, rh = 0.5 * a.shaft_diameter, 0.5 * a.head_diameter
            ring = lambda rad, x: _ring(rad, rad, 0.0)[:, [2, 0, 1]] + [x, 0.0, 0.0]  # noqa: E731
            pose = place(a)
            out.solids.append(Solid(pose.apply(np.vstack([ring(r, 0.0), ring(r, a.shaft_length)])), _rgba(a.color), name))
            out.solids.append(Solid(pose.apply(np.vstack([ring(rh, a.shaft_length),
                                                          [[a.shaft_length + a.head_length, 0.0, 0.0]]])),
                                    _rgba(a.color), name))
        for tri in e.triangles:
            pts = np.array([[p.x, p.y, p.z] for p in tri.points], float).reshape(-1, 3)
            if len(tri.indices):
                pts = pts[np.asarray(tri.indices, int)]
            pts = place(tri).apply(pts)
            out.marks.append(Mark("triangles", pts[: len(pts) // 3 * 3].reshape(-1, 3, 3), _rgba(tri.color), name))
        for ln in e.lines:
            pts = np.array([[p.x, p.y, p.z] for p in ln.points], float).reshape(-1, 3)
            if len(ln.indices):
                pts = pts[np.asarray(ln.indices, int)]
            pts = place(ln).apply(pts)
            if ln.type == 1 and len(pts):  # LINE_LOOP: closed
                pts = np.vstack([pts, pts[:1]])
            if ln.type == 2:  # LINE_LIST: segments, each its own polyline
                for k in range(0, len(pts) - 1, 2):
                    out.marks.append(Mark("line", pts[k:k + 2], _rgba(ln.color), name, float(ln.thickness)))
            elif len(pts) >= 2:
                out.marks.append(Mark("line", pts, _rgba(ln.color), name, float(ln.thickness)))
        for tx in e.texts:
            out.marks.append(Mark("text", place(tx).apply(np.zeros((1, 3))), _rgba(tx.color), name, text=tx.text))
    return out


def _triangles_path(tris: np.ndarray):
    """(k, 3, 2) triangles as one path, each turned counter-clockwise (so that the nonzero
    rule fills every one of them, once)."""
    from matplotlib.path import Path as MplPath
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    cw = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]) < 0
    tris = np.where(cw[:, None, None], tris[:, ::-1], tris)
    verts = np.concatenate([tris, tris[:, :1]], axis=1).reshape(-1, 2)
    codes = np.tile([MplPath.MOVETO, MplPath.LINETO, MplPath.LINETO, MplPath.CLOSEPOLY], len(tris))
    return MplPath(verts, codes)


def _hull_path(xy: np.ndarray):
    """The outline of a convex solid's projected points as one filled path (its Delaunay
    triangles, all counter-clockwise); None where they are too few or on a line."""
    from matplotlib.tri import Triangulation
    xy = np.unique(np.round(xy, 9), axis=0)
    if len(xy) < 3:
        return None
    try:
        tri = Triangulation(xy[:, 0], xy[:, 1])
    except (RuntimeError, ValueError):  # all on a line (qhull refuses them)
        return None
    return _triangles_path(xy[tri.triangles])


def draw_view(ax, geometry: SceneGeometry, view: str, centre: np.ndarray, width: float, height: float,
              grid: dict | None = None) -> None:
    """The scene projected on `ax` (`view`: "top" or "side"), `width` x `height` m about `centre`."""
    from matplotlib.patches import PathPatch
    h, v, d, near = VIEWS[view]
    ax.set_facecolor(BACKGROUND)
    ax.set_xlim(centre[h] - 0.5 * width, centre[h] + 0.5 * width)
    ax.set_ylim(centre[v] - 0.5 * height, centre[v] + 0.5 * height)
    ax.set_aspect("equal", adjustable="box")
    if grid is not None:
        _draw_grid(ax, grid, view)
    ax.apply_aspect()  # the axes' final box, for the lines' widths in m
    points_per_m = ax.get_window_extent().width / width * 72.0 / ax.figure.dpi
    # the painter's order, by each primitive's nearest point: a line inside a solid goes under it
    # (a line by its segments: a long path passes under some solids and over others)
    layers = [(float(np.max(near * s.points[:, d])), "solid", s) for s in geometry.solids]
    for m in geometry.marks:
        if m.kind == "line":
            layers += [(float(np.max(near * m.points[k:k + 2, d])), "mark",
                        Mark("line", m.points[k:k + 2], m.color, m.entity, m.width)) for k in range(len(m.points) - 1)]
        else:
            layers.append((float(np.max(near * m.points[..., d])), "mark", m))
    for _depth, kind, item in sorted(layers, key=lambda x: x[0]):
        if kind == "solid":
            path = _hull_path(item.points[:, [h, v]])
            if path is not None:
                ax.add_patch(PathPatch(path, facecolor=item.color, edgecolor="none", lw=0, zorder=2))
        elif item.kind == "triangles":  # one path, so that no seam shows between them
            path = _triangles_path(item.points[:, :, [h, v]])
            ax.add_patch(PathPatch(path, facecolor=item.color, edgecolor="none", lw=0, zorder=2))
        elif item.kind == "line":
            ax.plot(item.points[:, h], item.points[:, v], color=item.color, zorder=2,
                    lw=max(0.5, item.width * points_per_m), solid_capstyle="butt")
        elif item.kind == "text" and view == "top":
            ax.annotate(item.text, (item.points[0, h], item.points[0, v]), xytext=(8, 8), textcoords="offset points",
                        color=item.color, fontsize=8, zorder=3, ha="left", va="bottom")
    ax.set_xticks([])
    ax.set_yticks([])


def _draw_grid(ax, grid: dict, view: str) -> None:
    """The layout's grid layer: `divisions` squares over `size` m about its frame's origin (in the
    x-y plane: lines from above, its edge from the side)."""
    size, n = float(grid.get("size", 10.0)), int(grid.get("divisions", 10))
    color = grid.get("color", "#248eff66")
    rgba = _hex_rgba(color)
    ticks = np.linspace(-0.5 * size, 0.5 * size, n + 1)
    if view == "top":
        for c in ticks:
            ax.plot([c, c], [-0.5 * size, 0.5 * size], color=rgba, lw=0.6, zorder=1)
            ax.plot([-0.5 * size, 0.5 * size], [c, c], color=rgba, lw=0.6, zorder=1)
    else:
        ax.plot([-0.5 * size, 0.5 * size], [0.0, 0.0], color=rgba, lw=0.6, zorder=1)


def _hex_rgba(color: str) -> tuple[float, float, float, float]:
    s = color.lstrip("#")
    if not re.fullmatch(r"[0-9a-fA-F]{6}([0-9a-fA-F]{2})?", s):
        raise InputError(f"layout: colour '{color}' is not #rrggbb or #rrggbbaa")
    vals = [int(s[k:k + 2], 16) / 255.0 for k in range(0, len(s), 2)]
    return tuple(vals + [1.0] * (4 - len(vals)))


# ---------------------------------------------------------------------------- the layout's plots

@dataclass(frozen=True)
class PlotSeries:
    path: str
    label: str
    color: str | None
    dashed: bool


@dataclass(frozen=True)
class PlotPanel:
    title: str
    y_label: str
    series: tuple[PlotSeries, ...]


@dataclass(frozen=True)
class Layout:
    """What of a Foxglove layout the picture draws: the 3D panel's followed and fixed frames and
    grid, and the Plot panels in the order of the layout's tree."""

    follow: str
    fixed: str
    grid: dict | None
    plots: tuple[PlotPanel, ...]


def _panel_order(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    if isinstance(node, dict) and "first" in node:
        return _panel_order(node["first"]) + _panel_order(node.get("second"))
    return []


def read_layout(path: str | Path) -> Layout:
    path = Path(path)
    try:
        data = json.loads(path.read_text())
        panels = data["configById"]
        order = _panel_order(data["layout"])
    except FileNotFoundError as e:
        raise InputError(f"{path}: no such layout") from e
    except (ValueError, KeyError, TypeError) as e:
        raise InputError(f"{path}: not a Foxglove layout (configById and layout expected): {e}") from e
    three_d = [panels[p] for p in order if p.startswith("3D!")]
    if not three_d:
        raise InputError(f"{path}: the layout has no 3D panel")
    grid = next((g for g in three_d[0].get("layers", {}).values()
                 if g.get("layerId") == "foxglove.Grid" and g.get("visible", True)), None)
    plots = []
    for pid in (p for p in order if p.startswith("Plot!")):
        cfg = panels[pid]
        plots.append(PlotPanel(cfg.get("foxglovePanelTitle", pid), cfg.get("yAxisLabel", ""), tuple(
            PlotSeries(s["value"], s.get("label", s["value"]), s.get("color"), s.get("lineStyle") == "dashed")
            for s in cfg.get("paths", []) if s.get("enabled", True))))
    return Layout(three_d[0].get("followTf", ""), three_d[0].get("fixedFrame", "world"), grid, tuple(plots))


def series_values(path: str | Path, series: list[str]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """message path -> (log times in s from the trace's first message, values), each read from
    the messages of its topic as decoded by their schemas."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory as Ros2Decoders
    parsed = {}
    for s in series:
        m = PATH.match(s)
        if m is None:
            raise InputError(f"layout: plot path '{s}' is not /topic.field or /topic.field[index]")
        parsed[s] = (m.group(1), m.group(2), None if m.group(3) is None else int(m.group(3)))
    topics = sorted({p[0] for p in parsed.values()})
    times: dict[str, list[int]] = {t: [] for t in topics}
    values: dict[str, list[float]] = {s: [] for s in series}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[Ros2Decoders()])
        start = reader.get_summary().statistics.message_start_time
        for _s, channel, message, msg in reader.iter_decoded_messages(topics=topics, log_time_order=True):
            times[channel.topic].append(message.log_time)
            for s, (topic, name, index) in parsed.items():
                if topic == channel.topic:
                    v = getattr(msg, name, None)
                    if v is None:
                        raise InputError(f"{path}: {topic} has no field '{name}' (plot path '{s}')")
                    values[s].append(float(v if index is None else v[index]))
    return {s: ((np.array(times[parsed[s][0]]) - start) * 1e-9, np.array(values[s])) for s in series}


def draw_plot(ax, panel: PlotPanel, data: dict, cursor: float) -> list:
    """One Plot panel: its series against time, a cursor at `cursor` s.  Returns the lines."""
    lines = []
    for k, s in enumerate(panel.series):
        t, y = data[s.path]
        line, = ax.plot(t, y, lw=1.2, color=s.color or DEFAULT_SERIES_COLORS[k % len(DEFAULT_SERIES_COLORS)],
                        ls="--" if s.dashed else "-", label=s.label)
        lines.append(line)
    ax.axvline(cursor, color="#888888", lw=0.8)
    ax.set_title(panel.title, fontsize=9)
    ax.set_ylabel(panel.y_label, fontsize=8)
    ax.tick_params(labelsize=7)
    ax.set_facecolor(PLOT_BACKGROUND)
    if lines:
        ax.legend(fontsize=6, loc="upper right", ncol=2 if len(lines) > 4 else 1)
    return lines


# ---------------------------------------------------------------------------- the whole picture

@dataclass
class ScenePicture:
    """The drawn figure and its axes: "top", "side" and one per Plot panel ("plot0", ...), with
    the time drawn and the followed frame's position then."""

    figure: object
    axes: dict
    t: float
    centre: np.ndarray
    lines: dict = field(default_factory=dict)

    def pixels(self) -> np.ndarray:
        """(height, width, 4) uint8 RGBA of the drawn figure."""
        self.figure.canvas.draw()
        return np.asarray(self.figure.canvas.buffer_rgba()).copy()

    def to_pixel(self, axes: str, xy) -> np.ndarray:
        """(column, row) of the image of a point of `axes`' data (row 0 at the top)."""
        self.figure.canvas.draw()
        px = self.axes[axes].transData.transform(np.atleast_2d(np.asarray(xy, float)))
        height = self.figure.canvas.get_width_height()[1]
        return np.column_stack([px[:, 0], height - px[:, 1]])


def render_scene(trace: str | Path, layout: str | Path, t: float | None = None, view_width: float = 1.8,
                 size: tuple[float, float] = (12.8, 7.2), dpi: int = 100,
                 playback: ScenePlayback | None = None) -> ScenePicture:
    """The scene at `t` s from the trace's start (default: its last /tf message) from above
    and from the side, `view_width` m wide about the layout's followed frame, beside the
    layout's plots."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    lay = read_layout(layout)
    sc = playback if playback is not None else read_scene(trace)
    if not sc.tf_times:
        raise InputError(f"{trace}: no /tf messages: the scene has no poses to draw")
    start = min(min(sc.tf_times), min(m[0][0] for m in sc.updates.values()))
    t_ns = sc.tf_times[-1] if t is None else start + int(round(t * 1e9))
    follow = sc.frame_pose(lay.follow, t_ns, lay.fixed) if lay.follow else None
    centre = follow.t if follow is not None else np.zeros(3)
    geometry = scene_geometry(sc, t_ns, lay.fixed)
    fig = Figure(figsize=size, dpi=dpi)
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(len(lay.plots) or 1, 2, width_ratios=[3, 2], left=0.02, right=0.98, top=0.95,
                            bottom=0.07, wspace=0.12, hspace=0.45)
    left = grid[:, 0].subgridspec(2, 1, height_ratios=[3, 1], hspace=0.12)
    axes = {"top": fig.add_subplot(left[0]), "side": fig.add_subplot(left[1])}
    draw_view(axes["top"], geometry, "top", centre, view_width, 0.5 * view_width, lay.grid)
    draw_view(axes["side"], geometry, "side", centre, view_width, view_width / 6.0, lay.grid)
    t_shown = (t_ns - start) * 1e-9
    axes["top"].set_title(f"scene at t = {t_shown:.2f} s, from above (following {lay.follow or lay.fixed})", fontsize=9)
    axes["side"].set_title("from the side (x right, z up)", fontsize=9)
    data = series_values(trace, [s.path for p in lay.plots for s in p.series]) if lay.plots else {}
    lines = {}
    for k, panel in enumerate(lay.plots):
        ax = fig.add_subplot(grid[k, 1])
        axes[f"plot{k}"] = ax
        lines[f"plot{k}"] = draw_plot(ax, panel, data, t_shown)
    if lay.plots:
        axes[f"plot{len(lay.plots) - 1}"].set_xlabel("time from the start (s)", fontsize=8)
    return ScenePicture(fig, axes, t_shown, centre, lines)


def write_scene_picture(trace, layout, out, **kwargs) -> Path:
    """render_scene, written as a PNG atomically."""
    from ..outputs import save_figure
    pic = render_scene(trace, layout, **kwargs)
    return save_figure(pic.figure, out, dpi=pic.figure.dpi)
