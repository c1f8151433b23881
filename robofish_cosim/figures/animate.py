"""The fish swimming, from a trace, for those without Foxglove (`robofish animate`).

Top view that follows the head: the planform of the head and the four links (the
model's bodies, cosim/body.py, at the pike's own joint angles: `drawn_joint_angles`),
the caudal fin, the head's path since the trace began, the water current as an arrow
0.3 m beside the head (3 m per m/s, as in the Foxglove scene) and the simulated time.

Fast: the figure is laid out and its still parts (title, axes) drawn once; a frame
restores them and draws only what moves (`FrameRenderer`; the axis labels and title sit
at fixed places, so nothing is measured again).  An MP4 streamed to the ffmpeg that
imageio-ffmpeg carries (`write_frames`), else (or for a .gif name) a GIF through Pillow;
written under a temporary name and renamed when complete (`outputs.atomic_path`).

Budget (refused up front, one line): MIN_FPS..MAX_FPS frames per second of video,
MIN_DPI dots per inch up to MAX_PIXELS a frame, MAX_FRAMES frames; a GIF also at most
MAX_GIF_BYTES of frames, which Pillow holds (one byte a pixel, palette images) until it
writes the file (an MP4 streams them to ffmpeg).
"""
from __future__ import annotations

import errno
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..cosim.body import BodyGeometry, body_joint_angles
from ..outputs import atomic_path

ARROW_SCALE = 3.0  # m of arrow per m/s of current (io/scene.py draws it the same)
MIN_FPS, MAX_FPS = 1.0, 60.0  # frames per second of video
MIN_DPI, MAX_PIXELS = 20, 3840 * 2160  # a frame: at most 4K UHD's pixel count
MAX_FRAMES = 36_000  # 30 min of video at the default 20 fps
MAX_GIF_BYTES = 2 * 1024 ** 3
FIGSIZE = (6.4, 4.8)  # inches
TICKS_PER_VIEW = 4  # about this many grid steps across the view: few tick labels to draw a frame
BODY_COLOR, FIN_COLOR, PATH_COLOR, CURRENT_COLOR = "#f28c26", "#c0440a", "#3399dd", "#1a5cff"


def ffmpeg_available() -> bool:
    """Whether imageio-ffmpeg is installed and has an ffmpeg (its own, or IMAGEIO_FFMPEG_EXE)."""
    try:
        import imageio_ffmpeg
        imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError):  # not installed; no binary for this platform
        return False
    return True


#: Said once when a .mp4 was asked for and there is no ffmpeg.
NO_FFMPEG = ("ffmpeg is not available (an MP4 needs the package imageio-ffmpeg: pip install imageio-ffmpeg): "
             "a GIF instead, {gif}")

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
        self.path, = ax.plot([], [], lw=1.0, color=PATH_COLOR, label="head path")
        self.parts = [ax.add_patch(Polygon(np.zeros((3, 2)), closed=True, fc=BODY_COLOR, ec="k", lw=0.8, alpha=0.9))
                      for _ in range(5)]
        self.fin, = ax.plot([], [], lw=3.0, color=FIN_COLOR, solid_capstyle="butt", label="caudal fin")
        self.arrow = ax.add_patch(FancyArrow(0, 0, 1, 0, width=0.012, color=CURRENT_COLOR, zorder=5,
                                             length_includes_head=True, visible=False))
        self.label = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=9)

    def update(self, x: float, y: float, psi: float, theta, current=(0.0, 0.0), path_xy=None,
               t: float | None = None, view: float | None = None) -> None:
        outlines, fin = self.body.outlines_world(x, y, psi, theta)
        for patch, xy in zip(self.parts, outlines):
            patch.set_xy(xy)
        self.fin.set_data(fin[:, 0], fin[:, 1])
        if path_xy is not None:
            self.path.set_data(path_xy[:, 0], path_xy[:, 1])
        cx, cy = float(current[0]), float(current[1])
        speed = math.hypot(cx, cy)
        self.arrow.set_visible(speed > 1e-6)
        if speed > 1e-6:  # beside the fish: centred 0.3 m to the +y side of the head
            length = ARROW_SCALE * speed
            self.arrow.set_data(x=x - 0.5 * ARROW_SCALE * cx, y=y + 0.3 - 0.5 * ARROW_SCALE * cy,
                                dx=ARROW_SCALE * cx, dy=ARROW_SCALE * cy, head_width=0.05,
                                head_length=min(0.06, 0.4 * length))
        text = f"current {speed:.2f} m/s" if speed > 1e-6 else "no current"
        self.label.set_text(text if t is None else f"t = {t:6.2f} s    {text}")
        if view is not None:
            self.ax.set_xlim(x - view / 2, x + view / 2)
            self.ax.set_ylim(y - 0.375 * view, y + 0.375 * view)


def frame_pixels(dpi: int) -> tuple[int, int]:
    """(width, height) of a frame at `dpi`: even, as H.264's yuv420p wants."""
    return 2 * round(FIGSIZE[0] * dpi / 2), 2 * round(FIGSIZE[1] * dpi / 2)


def max_dpi() -> int:
    return int(math.sqrt(MAX_PIXELS / (FIGSIZE[0] * FIGSIZE[1])))


class FrameRenderer:
    """The figure of `motion`, laid out once; `frame(k)` is the RGB picture (height x width
    x 3 uint8) at trace message k.  fast=False draws the whole figure again (what each frame
    cost before): the same picture, kept to check that."""

    def __init__(self, motion: "Motion", view: float, dpi: int):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.ticker import MaxNLocator, MultipleLocator
        self.m, self.view = motion, view
        width, height = frame_pixels(dpi)
        self.fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
        self.canvas = FigureCanvasAgg(self.fig)
        ax = self.ax = self.fig.add_subplot()
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        # fixed places: the automatic ones are measured from the tick labels at every draw
        ax.xaxis.set_label_coords(0.5, -0.075)
        ax.yaxis.set_label_coords(-0.1, 0.5)
        ax.set_title(f"{motion.name}: top view following the head", fontsize=10, y=1.0)
        ax.grid(True, lw=0.3, alpha=0.5)
        ticks = MaxNLocator(TICKS_PER_VIEW).tick_values(0.0, view)
        for axis in (ax.xaxis, ax.yaxis):  # one grid step on both axes
            axis.set_major_locator(MultipleLocator(ticks[1] - ticks[0]))
        self.drawing = FishDrawing(ax, motion.body)
        self.path_xy = np.column_stack([motion.x, motion.y])
        keep = {ax.patch, ax.title}
        self.moving = [a for a in ax.get_children() if a not in keep]
        self.axis_labels = (ax.xaxis.label, ax.yaxis.label)  # still, though their axes move
        self._move(0)
        self._set_animated(True)
        self.canvas.draw()  # everything but what moves
        for label in self.axis_labels:
            label.set_visible(True)
            ax.draw_artist(label)
            label.set_visible(False)
        self.background = self.canvas.copy_from_bbox(self.fig.bbox)

    def _set_animated(self, on: bool) -> None:
        """on: the moving artists left to `frame`, the axis labels to the background."""
        for a in self.moving:
            a.set_animated(on)
        for label in self.axis_labels:
            label.set_visible(not on)

    def _move(self, k: int) -> None:
        m = self.m
        self.drawing.update(m.x[k], m.y[k], m.psi[k], m.theta[k], m.current[k], self.path_xy[:k + 1],
                            float(m.t[k]), self.view)

    def frame(self, k: int, fast: bool = True) -> np.ndarray:
        self._move(k)
        if fast:
            self.canvas.restore_region(self.background)
            self.ax.apply_aspect()
            for a in sorted(self.moving, key=lambda a: a.get_zorder()):  # as Axes.draw orders them
                self.ax.draw_artist(a)
        else:
            self._set_animated(False)
            try:
                self.canvas.draw()
            finally:
                self._set_animated(True)
        return np.asarray(self.canvas.buffer_rgba())[:, :, :3]

    def close(self) -> None:
        self.fig.clear()


def frame_count(t0: float, t1: float, fps: float, speed: float) -> int:
    return int(math.floor((t1 - t0) * fps / speed + 1e-9)) + 1


def frame_times(t0: float, t1: float, fps: float, speed: float) -> np.ndarray:
    """Simulated times of the frames: from t0 to t1, `speed` simulated seconds per second of video."""
    return t0 + np.arange(frame_count(t0, t1, fps, speed)) * speed / fps


def check_frame_budget(frames: int, gif: bool, dpi: int) -> None:
    """InputError if `frames` frames exceed the budget (module docstring)."""
    frame_bytes = math.prod(frame_pixels(dpi))
    limit = min(MAX_FRAMES, MAX_GIF_BYTES // frame_bytes) if gif else MAX_FRAMES
    if frames > limit:
        why = (f"a GIF's frames are held in memory, {frame_bytes / 1e6:.1f} MB each, at most "
               f"{MAX_GIF_BYTES / 1024 ** 3:g} GiB" if gif and limit < MAX_FRAMES else "the budget of an animation")
        raise InputError(f"{frames} frames: expected at most {limit} ({why}); lower --fps, raise --speed or "
                         "animate a part of the trace with --start/--end")


def check_arguments(fps, speed, view, dpi) -> None:
    """InputError, one line naming the flag, for an argument out of its range."""
    if not MIN_FPS <= fps <= MAX_FPS:
        raise InputError(f"--fps {fps:g}: expected {MIN_FPS:g} to {MAX_FPS:g} frames per second of video")
    for name, v in (("--speed", speed), ("--view", view)):
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"{name} {v:g}: expected a number > 0")
    if not (MIN_DPI <= dpi <= max_dpi() and dpi == int(dpi)):
        raise InputError(f"--dpi {dpi:g}: expected a whole number from {MIN_DPI} to {max_dpi()} (a frame is "
                         f"{FIGSIZE[0]:g} x {FIGSIZE[1]:g} in, at most {MAX_PIXELS} pixels)")


class _Mp4:
    """Frames streamed to ffmpeg (H.264) by imageio-ffmpeg.  ffmpeg is kept quiet (its lines
    would break the one-line error); a folder it cannot write is found here first."""

    def __init__(self, path: Path, size: tuple[int, int], fps: float):
        import imageio_ffmpeg
        open(path, "wb").close()  # OSError naming the file, before ffmpeg tries
        self.path = path
        self._gen = imageio_ffmpeg.write_frames(str(path), size, fps=fps, codec="libx264", quality=7,
                                                macro_block_size=2, ffmpeg_log_level="quiet",
                                                output_params=["-f", "mp4", "-movflags", "+faststart"])
        self._send(None)

    def _send(self, frame) -> None:
        try:
            self._gen.send(frame)
        except OSError as e:  # imageio-ffmpeg's message holds ffmpeg's whole command line
            raise OSError(e.errno or errno.EPIPE, "ffmpeg stopped taking the frames", str(self.path)) from None

    def add(self, rgb: np.ndarray) -> None:
        self._send(np.ascontiguousarray(rgb))

    def finish(self) -> None:
        try:
            self._gen.close()
        except OSError as e:
            raise OSError(e.errno or errno.EPIPE, "ffmpeg could not finish the video", str(self.path)) from None

    def close(self) -> None:
        """On an error too: ffmpeg is told the input ended, and waited for."""
        try:
            self._gen.close()
        except OSError:  # already failing: the first error is the one told
            pass


class _Gif:
    """Frames mapped as they come to one palette (of `samples`, a few frames spread over the
    animation: the faint grid keeps its grey), written by Pillow at the end."""

    def __init__(self, path: Path, fps: float, samples: list[np.ndarray]):
        from PIL import Image
        self.path, self.duration, self.frames = path, int(round(1000 / fps)), []
        self.palette = Image.fromarray(np.concatenate(samples)).quantize(colors=255)

    def add(self, rgb: np.ndarray) -> None:
        from PIL import Image
        self.frames.append(Image.fromarray(rgb).quantize(palette=self.palette, dither=Image.Dither.NONE))

    def finish(self) -> None:
        self.frames[0].save(self.path, format="GIF", save_all=True, append_images=self.frames[1:],
                            duration=self.duration, loop=0)

    def close(self) -> None:
        self.frames = []


def animate_trace(trace: str | Path, out: str | Path, fps: float = 20.0, speed: float = 1.0,
                  start: float | None = None, end: float | None = None, view: float = 2.0,
                  dpi: int = 100, note=None, on_frame=None) -> Path:
    """Write the animation of `trace` to `out` (.mp4 or .gif, see the module docstring);
    returns the file written (a .gif beside `out` if it asked for .mp4 without ffmpeg).
    `note(text)`: told once what is drawn or written instead (COMMAND_FALLBACK, NO_FFMPEG);
    `on_frame(done, total)`: after each frame."""
    out = Path(out)
    if out.suffix.lower() not in (".mp4", ".gif"):
        raise InputError(f"{out}: expected a .mp4 or .gif file name")
    check_arguments(fps, speed, view, dpi)
    dpi = int(dpi)
    mp4 = out.suffix.lower() == ".mp4" and ffmpeg_available()
    fallback = out.suffix.lower() == ".mp4" and not mp4
    if fallback:
        out = out.with_suffix(".gif")
    m = Motion.of_trace(trace)
    t0 = float(m.t[0]) if start is None else max(float(start), float(m.t[0]))
    t1 = float(m.t[-1]) if end is None else min(float(end), float(m.t[-1]))
    if not t1 >= t0:
        raise InputError(f"--start {start} --end {end}: no part of the trace ({m.t[0]:g} .. {m.t[-1]:g} s) is left")
    check_frame_budget(frame_count(t0, t1, fps, speed), gif=not mp4, dpi=dpi)
    if note is not None:
        if m.joint_source != "pike":
            note(COMMAND_FALLBACK.format(path=trace))
        if fallback:
            note(NO_FFMPEG.format(gif=out))
    times = frame_times(t0, t1, fps, speed)
    idx = np.clip(np.searchsorted(m.t, times - 1e-9), 0, len(m.t) - 1)
    renderer = FrameRenderer(m, view, dpi)
    try:
        with atomic_path(out) as tmp:
            writer = _Mp4(tmp, frame_pixels(dpi), fps) if mp4 else \
                _Gif(tmp, fps, [renderer.frame(int(k)).copy() for k in idx[[0, len(idx) // 2, -1]]])
            try:
                for i, k in enumerate(idx):
                    writer.add(renderer.frame(int(k)))
                    if on_frame is not None:
                        on_frame(i + 1, len(idx))
                writer.finish()
            finally:
                writer.close()
    finally:
        renderer.close()
    return out
