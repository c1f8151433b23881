"""The fish swimming, from a trace, for those without Foxglove (`robofish animate`).

Top view that follows the head: the planform of the head and the four links (the
model's bodies, cosim/body.py, at the pike's own joint angles: `drawn_joint_angles`),
the caudal fin, the head's path since the trace began, the water current as an arrow
0.3 m beside the head (3 m per m/s, as in the Foxglove scene) and the simulated time.  An MP4 through matplotlib's FFMpegWriter where ffmpeg is installed, else (or for a
.gif name) a GIF through its PillowWriter; written under a temporary name and renamed
when complete (`outputs.atomic_path`).

Budget (refused up front, one line): at most MAX_FPS frames per second of video and
MAX_FRAMES frames; a GIF also at most MAX_GIF_BYTES of frames, which PillowWriter holds
in memory until it writes the file (4 bytes a pixel; an MP4 streams them to ffmpeg).
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..cosim.body import BodyGeometry, body_joint_angles
from ..outputs import atomic_path

ARROW_SCALE = 3.0  # m of arrow per m/s of current (io/scene.py draws it the same)
MAX_FPS = 120.0  # frames per second of video
MAX_FRAMES = 36_000  # 30 min of video at the default 20 fps
MAX_GIF_BYTES = 2 * 1024 ** 3
FIGSIZE = (6.4, 4.8)  # inches
BODY_COLOR, FIN_COLOR, PATH_COLOR, CURRENT_COLOR = "#f28c26", "#c0440a", "#3399dd", "#1a5cff"


def ffmpeg_available() -> bool:
    from matplotlib import animation
    return animation.writers.is_available("ffmpeg")


#: Said once when a trace has no joint angles of the pike (an earlier trace, or a user's pike
#: that does not record them): what is drawn instead.
COMMAND_FALLBACK = ("{path}: the trace has no joint angles of the pike (/pike/joints): the body is drawn at "
                    "the N-CPG's command, not at the pike's own joints")


def drawn_joint_angles(tr, n: int) -> tuple[np.ndarray, str]:
    """(n x 4 joint angles, source) that a picture of trace `tr` draws for its first n
    messages: the pike's own (`/pike/joints`, source "pike"), or for a trace without them
    the body's angles from the N-CPG's command (`/joints`, expanded over each step as the
    kinematic pike does, cosim/body.py; source "command")."""
    if "/pike/joints" in tr.topics() and "joint_angle" in tr.views.get("/pike/joints", ("", []))[1]:
        return tr.table("/pike/joints")["joint_angle"][:n], "pike"
    joints = tr.table("/joints")
    run = tr.metadata.get("run", {})
    theta = joints["theta"][:n]
    if "comm_step" in run and run.get("decimation", "1") == "1":
        theta = body_joint_angles(theta, joints["dtheta"][:n], joints["ddtheta"][:n], float(run["comm_step"]))
    return theta, "command"


@dataclass
class Motion:
    """What the animation draws, per trace message: t, head pose, body joint angles (`joint_source`:
    "pike", its own, or "command", the N-CPG's for a trace without them), current."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    psi: np.ndarray
    theta: np.ndarray
    current: np.ndarray
    body: BodyGeometry
    name: str
    joint_source: str = "pike"

    @classmethod
    def of_trace(cls, path: str | Path) -> "Motion":
        from ..io.trace_reader import read_trace
        tr = read_trace(path)
        pose = tr.table("/world/pose")
        joints = "/pike/joints" if "/pike/joints" in tr.topics() else "/joints"
        n = min(len(pose["t"]), tr.count(joints))  # a killed run's last chunk may hold one and not the other
        if n == 0:
            raise InputError(f"{path}: the trace holds no swimming to animate")
        cur = tr.table("/current") if "/current" in tr.topics() else {}
        current = np.column_stack([cur["current_x"][:n], cur["current_y"][:n]]) if len(cur.get("t", [])) >= n \
            else np.zeros((n, 2))
        theta, source = drawn_joint_angles(tr, n)
        return cls(pose["t"][:n], pose["x"][:n], pose["y"][:n], pose["psi"][:n], theta, current,
                   _geometry(tr, path), tr.metadata.get("scenario", {}).get("name", Path(path).stem), source)


def _geometry(tr, path) -> BodyGeometry:
    """The body of the trace's metadata; for a trace written before it had one, the Pike
    FMU it names (or the built one)."""
    if "body" in tr.metadata:
        return BodyGeometry.from_metadata(tr.metadata["body"])
    from ..paths import fmu_path
    try:
        fmu = Path(json.loads(tr.metadata["fmus"]["pike"])["path"])
    except (KeyError, ValueError, TypeError):
        fmu = None
    return BodyGeometry.of_fmu(fmu if fmu is not None and fmu.is_file() else fmu_path("Pike"))


class FishDrawing:
    """The artists of one frame on `ax`, moved by `update` (a top view of the fish)."""

    def __init__(self, ax, body: BodyGeometry):
        from matplotlib.patches import FancyArrow, Polygon
        self.ax, self.body = ax, body
        self._FancyArrow = FancyArrow
        self.path, = ax.plot([], [], lw=1.0, color=PATH_COLOR, label="head path")
        self.parts = [ax.add_patch(Polygon(np.zeros((3, 2)), closed=True, fc=BODY_COLOR, ec="k", lw=0.8, alpha=0.9))
                      for _ in range(5)]
        self.fin, = ax.plot([], [], lw=3.0, color=FIN_COLOR, solid_capstyle="butt", label="caudal fin")
        self.arrow = None
        self.label = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=9)

    def update(self, x: float, y: float, psi: float, theta, current=(0.0, 0.0), path_xy=None,
               t: float | None = None, view: float | None = None) -> None:
        outlines, fin = self.body.outlines_world(x, y, psi, theta)
        for patch, xy in zip(self.parts, outlines):
            patch.set_xy(xy)
        self.fin.set_data(fin[:, 0], fin[:, 1])
        if path_xy is not None:
            self.path.set_data(path_xy[:, 0], path_xy[:, 1])
        if self.arrow is not None:
            self.arrow.remove()
            self.arrow = None
        cx, cy = float(current[0]), float(current[1])
        speed = math.hypot(cx, cy)
        if speed > 1e-6:  # beside the fish: centred 0.3 m to the +y side of the head
            length = ARROW_SCALE * speed
            ox, oy = x - 0.5 * ARROW_SCALE * cx, y + 0.3 - 0.5 * ARROW_SCALE * cy
            self.arrow = self.ax.add_patch(self._FancyArrow(
                ox, oy, ARROW_SCALE * cx, ARROW_SCALE * cy, width=0.012, head_width=0.05,
                head_length=min(0.06, 0.4 * length), length_includes_head=True, color=CURRENT_COLOR, zorder=5))
        text = f"current {speed:.2f} m/s" if speed > 1e-6 else "no current"
        self.label.set_text(text if t is None else f"t = {t:6.2f} s    {text}")
        if view is not None:
            self.ax.set_xlim(x - view / 2, x + view / 2)
            self.ax.set_ylim(y - 0.375 * view, y + 0.375 * view)


def frame_count(t0: float, t1: float, fps: float, speed: float) -> int:
    return int(math.floor((t1 - t0) * fps / speed + 1e-9)) + 1


def frame_times(t0: float, t1: float, fps: float, speed: float) -> np.ndarray:
    """Simulated times of the frames: from t0 to t1, `speed` simulated seconds per second of video."""
    return t0 + np.arange(frame_count(t0, t1, fps, speed)) * speed / fps


def check_frame_budget(frames: int, gif: bool, dpi: int) -> None:
    """InputError if `frames` frames exceed the budget (module docstring)."""
    frame_bytes = 4 * round(FIGSIZE[0] * dpi) * round(FIGSIZE[1] * dpi)
    limit = min(MAX_FRAMES, MAX_GIF_BYTES // frame_bytes) if gif else MAX_FRAMES
    if frames > limit:
        why = (f"a GIF's frames are held in memory, {frame_bytes / 1e6:.1f} MB each, at most "
               f"{MAX_GIF_BYTES / 1024 ** 3:g} GiB" if gif and limit < MAX_FRAMES else "the budget of an animation")
        raise InputError(f"{frames} frames: expected at most {limit} ({why}); lower --fps, raise --speed or "
                         "animate a part of the trace with --start/--end")


def animate_trace(trace: str | Path, out: str | Path, fps: float = 20.0, speed: float = 1.0,
                  start: float | None = None, end: float | None = None, view: float = 2.0,
                  dpi: int = 100, note=None) -> Path:
    """Write the animation of `trace` to `out` (.mp4 or .gif, see the module docstring);
    returns the file written (a .gif beside `out` if it asked for .mp4 without ffmpeg).
    `note(text)`: told once if the trace has no joint angles of the pike (COMMAND_FALLBACK)."""
    out = Path(out)
    if out.suffix.lower() not in (".mp4", ".gif"):
        raise InputError(f"{out}: expected a .mp4 or .gif file name")
    for name, v in (("--fps", fps), ("--speed", speed), ("--view", view)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise InputError(f"{name} {v}: expected a number > 0")
    if fps > MAX_FPS:
        raise InputError(f"--fps {fps:g}: expected at most {MAX_FPS:g} frames per second of video")
    mp4 = out.suffix.lower() == ".mp4" and ffmpeg_available()
    if out.suffix.lower() == ".mp4" and not mp4:
        out = out.with_suffix(".gif")
    m = Motion.of_trace(trace)
    if m.joint_source != "pike" and note is not None:
        note(COMMAND_FALLBACK.format(path=trace))
    t0 = float(m.t[0]) if start is None else max(float(start), float(m.t[0]))
    t1 = float(m.t[-1]) if end is None else min(float(end), float(m.t[-1]))
    if not t1 >= t0:
        raise InputError(f"--start {start} --end {end}: no part of the trace ({m.t[0]:g} .. {m.t[-1]:g} s) is left")
    check_frame_budget(frame_count(t0, t1, fps, speed), gif=not mp4, dpi=dpi)
    times = frame_times(t0, t1, fps, speed)
    idx = np.clip(np.searchsorted(m.t, times - 1e-9), 0, len(m.t) - 1)

    from matplotlib import animation

    from . import pyplot
    plt = pyplot()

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
    writer = animation.FFMpegWriter(fps=fps) if mp4 else animation.PillowWriter(fps=fps)
    anim = animation.FuncAnimation(fig, draw, frames=len(times), blit=False, repeat=False)
    try:
        with atomic_path(out) as tmp:
            named = tmp.with_name(tmp.name + out.suffix)  # the writers take the format from the name
            try:
                anim.save(named, writer=writer, dpi=dpi)
                os.replace(named, tmp)
            finally:
                named.unlink(missing_ok=True)
    finally:
        plt.close(fig)
    return out
