"""The fish in 3D for Foxglove: frame transforms, joint states and scene entities in
Foxglove's well-known schemas: the frequent ones (/tf, /joint_states) in their ROS 2
encoding, `foxglove_msgs/msg/...` as CDR laid out once and encoded for a chunk of the
trace at a time with numpy (io/cdr.py); the rest as protobuf, encoded by foxglove-sdk.

Topics (docs/foxglove.md shows them in a layout):

    /tf             foxglove_msgs/msg/FrameTransforms, 20 Hz: world -> head (x, y, psi), head ->
                    link1 .. link3 -> link4 (the joints, cosim/body.py), world -> fish (a
                    frame at the head's origin that keeps the world's orientation).  The
                    joint angles are the pike's own (`pike.joint_angle`: with servos its
                    integrated joint state, which lags or, with a fault, leaves the
                    command; kinematic: the prescribed motion), not the N-CPG's
    /joint_states   foxglove_msgs/msg/JointStates, 10 Hz: joint1..joint4 of the pike: angle
                    (joint_angle, rad), rate (joint_speed, rad/s), acceleration (the
                    mean over the step before, from the rates, rad/s2; NaN at the
                    start) and the joint torque (N m)
    /joint_command  foxglove_msgs/msg/JointStates, 10 Hz, at the same times: the N-CPG's
                    command (theta, dtheta, ddtheta; effort NaN), so that a servo's
                    tracking error shows beside /joint_states
    /scene/body     foxglove.SceneUpdate, once at the start: the head (an ellipsoid), the
                    four links (elliptic cylinders, the model's bodies), the caudal fin
                    (a vertical plate) and the outline of each body's planform, each
                    entity locked to its frame, so that /tf alone moves them
    /scene/trail    foxglove.SceneUpdate, 1 Hz: the path of the head over the last 20 s, a
                    line in the world frame (points 0.2 s apart, the newest at the
                    message time: under the body, which follows the same path)
    /scene/current  foxglove.SceneUpdate: the water current as an arrow above the head
                    (3 m per m/s, in the `fish` frame) with its speed as a label, sent
                    again (at most at 20 Hz) whenever the current changes

With `repeat_every` (a live view, io/live.py) /scene/body and /scene/current are sent again
every so many steps, for a viewer that subscribes after the start.

A system whose pike records no joint_angle (a user's; every system of the project records
it) gets the body at the N-CPG's command instead (`body_joint_angles`, the expansion over
each step that a kinematic pike makes) and /joint_states with the command's values, and
the trace says so once on /log (`COMMAND_FALLBACK`).

The scene need not come at the communication rate, and each message of it costs the
run more than a signal message (BENCHMARKS.md, "Trace"): 20 Hz is what a viewer needs,
and Foxglove's 3D panel interpolates the transforms between messages; the numeric
signals stay at the full rate on /signals.  Message times are simulation times, as on
every channel of the trace.  The body's entities are drawn in io/scene_body.py, the
messages' schemas are in io/scene_schemas.py.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Mapping

import foxglove
import numpy as np
from foxglove.channels import SceneUpdateChannel
from foxglove.messages import (ArrowPrimitive, Color, LinePrimitive, LinePrimitiveLineType, Pose, Quaternion,
                               SceneEntity, SceneUpdate, TextPrimitive, Timestamp, Vector3)

from ..task.paper import JOINTS
from ..cosim.body import BodyGeometry
from .cdr import CdrLayout
from .scene_body import IDENTITY, body_entities
from .scene_schemas import FRAME_TRANSFORMS_SCHEMA, JOINT_STATES_SCHEMA, protobuf_class

SCENE_RATE = 20.0       # Hz: /tf, /scene/current
JOINT_STATES_RATE = 10.0  # Hz: /joint_states
TRAIL_RATE = 1.0        # Hz: /scene/trail
TRAIL_SPACING = 0.2     # s between the trail's points
TRAIL_SECONDS = 20.0    # how much of the path the trail shows
ARROW_SCALE = 3.0       # m of arrow per m/s of current
ARROW_HEIGHT = 0.12     # m above the head

TRAIL_COLOR = Color(r=0.2, g=0.7, b=1.0, a=1.0)
CURRENT_COLOR = Color(r=0.1, g=0.35, b=1.0, a=1.0)
LABEL_COLOR = Color(r=1.0, g=1.0, b=1.0, a=1.0)


@dataclass(frozen=True)
class SceneSpec:
    """What to draw and how often, in communication steps."""

    body: BodyGeometry
    every: int = 5            # steps between frames of /tf, /joint_states, /scene/current
    trail_every: int = 100    # steps between /scene/trail messages
    trail_spacing: int = 20   # steps between the trail's points
    trail_points: int = 100   # the most points the trail keeps
    joint_every: int = 2      # frames between /joint_states messages
    comm_step: float | None = None  # s: for the joints' accelerations (and a command-drawn body's angles)
    repeat_every: int = 0     # steps between repeats of /scene/body and /scene/current (0: none; io/live.py)

    @classmethod
    def at_rates(cls, body: BodyGeometry, comm_step: float, rate: float = SCENE_RATE,
                 trail_rate: float = TRAIL_RATE) -> "SceneSpec":
        steps = lambda dt: max(1, int(round(dt / comm_step)))  # noqa: E731
        spacing, every = steps(TRAIL_SPACING), steps(1.0 / rate)
        return cls(body, every, steps(1.0 / trail_rate), spacing,
                   max(2, int(round(TRAIL_SECONDS / (spacing * comm_step)))),
                   max(1, int(round(rate / JOINT_STATES_RATE))), comm_step)



def needed_signals() -> list[str]:
    return (["pike.x", "pike.y", "pike.psi", "pike.current_x", "pike.current_y"]
            + [f"ncpg.{v}[{i}]" for v in ("theta", "dtheta", "ddtheta") for i in range(1, JOINTS + 1)])


#: The pike's own joint signals the scene draws when the system records them (every system
#: of the project does: cosim/system.py PIKE_JOINT_ANGLES, servo_system.SERVO_RECORD).
PIKE_JOINTS = {v: tuple(f"pike.{v}[{i}]" for i in range(1, JOINTS + 1)) for v in ("joint_angle", "joint_speed")}
#: Said once on the trace's /log when the pike records no joint angles (a user's system).
COMMAND_FALLBACK = ("the pike records no joint_angle[1..4]: /tf, /joint_states and the 3D scene show the body "
                    "at the N-CPG's command (expanded over each step), not the pike's own joints")


def joint_source(index: Mapping[str, int]) -> str:
    """What the scene draws the joints from: "pike" (the pike's joint_angle, joint_speed)
    or "command" (the N-CPG's theta, dtheta, ddtheta, for a pike that records no angles)."""
    return "pike" if all(n in index for n in PIKE_JOINTS["joint_angle"]) else "command"


def _stamp(ns: int) -> Timestamp:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return Timestamp(sec, nsec)


def _z_rotation(angle: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * angle), w=math.cos(0.5 * angle))



class SceneWriter:
    """Writes the scene topics (module docstring) from the master's rows into the
    foxglove-sdk `context` the trace's MCAP writer records."""

    def __init__(self, context, index: Mapping[str, int], spec: SceneSpec):
        self.spec = spec
        body = spec.body
        torque = [f"pike.torque[{i}]" for i in range(1, JOINTS + 1)]
        self.joint_source = joint_source(index)
        pike = [n for v in ("joint_angle", "joint_speed") for n in PIKE_JOINTS[v]
                if self.joint_source == "pike" and all(m in index for m in PIKE_JOINTS[v])]
        # the columns the scene reads, in this order
        kept = needed_signals() + (torque if all(n in index for n in torque) else []) + pike
        self._columns = np.array([index[n] for n in kept])
        col = lambda names: np.array([kept.index(n) for n in names])  # noqa: E731
        self._pose = col(["pike.x", "pike.y", "pike.psi"])
        self._current = col(["pike.current_x", "pike.current_y"])
        self._joints = {v: col([f"ncpg.{v}[{i}]" for i in range(1, JOINTS + 1)]) for v in ("theta", "dtheta", "ddtheta")}
        self._pike = {v: col(PIKE_JOINTS[v]) for v in PIKE_JOINTS if PIKE_JOINTS[v][0] in pike}
        self._torque = col(torque) if torque[0] in kept else None
        meta = lambda d: {"description": d}  # noqa: E731
        self.tf = foxglove.Channel("/tf", schema=FRAME_TRANSFORMS_SCHEMA, message_encoding="cdr", context=context,
                                   metadata=meta("world -> head (x, y, psi), head -> link1 .. link3 -> link4 (joints), "
                                                 "world -> fish (head origin, world axes)"))
        drawn = ("the pike's joints: angle (rad), rate (rad/s), acceleration (rad/s2, over the step before), "
                 "torque (N m)") if self.joint_source == "pike" else \
            "the N-CPG's command (the pike records no joint angles): angle (rad), rate (rad/s), acceleration " \
            "(rad/s2), torque (N m)"
        self.joint_states = foxglove.Channel("/joint_states", schema=JOINT_STATES_SCHEMA, message_encoding="cdr",
                                             context=context, metadata=meta(drawn))
        self.joint_command = foxglove.Channel("/joint_command", schema=JOINT_STATES_SCHEMA, message_encoding="cdr",
                                              context=context, metadata=meta(
            "the N-CPG's joint command (the servos' target): angle (rad), rate (rad/s), acceleration (rad/s2); "
            "effort NaN"))
        self.body = SceneUpdateChannel("/scene/body", context=context, metadata=meta(
            "head, links, caudal fin and planform outlines, locked to their frames (sent once)"))
        su_class, su_schema = protobuf_class(SceneUpdate)
        self.trail = foxglove.Channel("/scene/trail", schema=su_schema, message_encoding="protobuf", context=context,
                                      metadata=meta(f"path of the head over the last {TRAIL_SECONDS:g} s (world frame)"))
        self.current = SceneUpdateChannel("/scene/current", context=context, metadata=meta(
            f"water current: arrow of {ARROW_SCALE:g} m per m/s above the head, speed label"))
        # the layouts of /tf and /joint_states: what stays the same is set once, each message fills the rest
        self._tf = CdrLayout()
        self._tf.constant("<u4", 2 + JOINTS)  # transforms
        frames = [("world", "head"), ("world", "fish")] + \
            [("head" if b == 1 else f"link{b - 1}", f"link{b}") for b in range(1, JOINTS + 1)]
        for parent, child in frames:
            self._tf.field("<i4", "sec")
            self._tf.field("<u4", "nanosec")
            self._tf.string(parent)
            self._tf.string(child)
            if child in ("head", "fish"):  # at the head's (x, y)
                self._tf.field("<f8", "x")
                self._tf.field("<f8", "y")
            else:  # joint b in the frame ahead of it
                b = int(child[4:])
                self._tf.constant("<f8", -0.5 * body.head_length if b == 1 else -body.link_length[b - 2])
                self._tf.constant("<f8", 0.0)
            for _ in range(3):  # translation z, rotation x, y
                self._tf.constant("<f8", 0.0)
            if child == "fish":  # the world's axes
                self._tf.constant("<f8", 0.0)
                self._tf.constant("<f8", 1.0)
            else:  # head and links: turned about z
                self._tf.field("<f8", f"qz_{child}")
                self._tf.field("<f8", f"qw_{child}")
        self._turning = ["head"] + [f"link{b}" for b in range(1, JOINTS + 1)]
        self._js = CdrLayout()
        self._js.field("<i4", "sec")
        self._js.field("<u4", "nanosec")
        self._js.constant("<u4", JOINTS)  # joints
        for j in range(1, JOINTS + 1):
            self._js.string(f"joint{j}")
            for v in ("position", "velocity", "acceleration", "effort"):
                self._js.field("<f8", f"{v}{j}")
        self._frames_done = 0
        self._motion = np.concatenate([self._joints[v] for v in ("theta", "dtheta", "ddtheta")])
        self._before = None  # (step, its row of the scene's columns) of the last row written
        self._body_sent = False
        self._trail = su_class.FromString(SceneUpdate(entities=[SceneEntity(  # its points kept in the message
            frame_id="world", id="trail", lines=[LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=0.01,
                                                               color=TRAIL_COLOR)])]).encode())
        self._trail_points = self._trail.entities[0].lines[0].points
        self._trail_end: tuple[float, float] | None = None
        self._last_current: tuple[float, float] | None = None

    def bytes_per_step(self) -> float:
        """About how many bytes of messages the scene makes per communication step (the
        trace's chunk size counts them before they are written)."""
        spec = self.spec
        return (self._tf.size / spec.every + 2 * self._js.size / (spec.every * spec.joint_every)
                + 30 * spec.trail_points / spec.trail_every)

    def channels(self) -> list:
        return [self.tf, self.joint_states, self.joint_command, self.body, self.trail, self.current]

    def write(self, step_index: np.ndarray, ns: np.ndarray, rows: np.ndarray) -> None:
        """The master's rows of steps `step_index` at log times `ns` (simulation time, ns),
        consecutive with the ones before (the trace hands over a chunk's rows at a time)."""
        spec = self.spec
        step_index = np.asarray(step_index)
        if not self._body_sent and len(ns):
            self.body.log(SceneUpdate(entities=body_entities(spec.body, _stamp(ns[0]))), log_time=int(ns[0]))
            self._body_sent = True
        rows = rows[:, self._columns]
        if spec.repeat_every:
            for k in np.flatnonzero((step_index % spec.repeat_every == 0) & (step_index > 0)).tolist():
                self.body.log(SceneUpdate(entities=body_entities(spec.body, _stamp(ns[k]))), log_time=int(ns[k]))
                cx, cy = rows[k, self._current].tolist()
                self.current.log(self._current_update(_stamp(ns[k]), cx, cy), log_time=int(ns[k]))
        frames = np.flatnonzero(step_index % spec.every == 0)
        if len(frames):
            fr = rows[frames]
            self._frames(ns[frames].tolist(), fr, self._previous(step_index, rows, frames))
        if len(rows):
            self._before = (int(step_index[-1]), rows[-1].copy())
        trail = np.flatnonzero((step_index % spec.trail_spacing == 0) | (step_index % spec.trail_every == 0))
        if len(trail):
            self._write_trail(step_index[trail].tolist(), ns[trail].tolist(), rows[trail][:, self._pose[:2]].tolist())

    def _write_trail(self, steps: list[int], ns: list[int], xy: list[list[float]]) -> None:
        """Points every `trail_spacing` steps, a message (ending at the head) every `trail_every`."""
        spec, points, stamp = self.spec, self._trail_points, self._trail.entities[0].timestamp
        for step, t_ns, (x, y) in zip(steps, ns, xy):
            if step % spec.trail_spacing == 0:
                points.add(x=x, y=y)
                if len(points) > spec.trail_points:
                    del points[0]
                self._trail_end = (x, y)
            if step % spec.trail_every == 0:
                head = self._trail_end != (x, y)
                if head:  # the newest point: the head now
                    points.add(x=x, y=y)
                stamp.seconds, stamp.nanos = divmod(t_ns, 1_000_000_000)
                self.trail.base.log(self._trail.SerializeToString(), t_ns)
                if head:
                    del points[-1]

    def _previous(self, step_index, rows, frames) -> np.ndarray | None:
        """The rows of the steps before the frames' (the last of the previous call for a
        frame that is a call's first row); a row of NaN where that step is not known (the
        start of a run).  None without the communication step (no rates from them)."""
        if self.spec.comm_step is None:
            return None
        prev = rows[np.maximum(frames - 1, 0)]
        if frames[0] == 0:
            before = self._before
            prev[0] = before[1] if before is not None and before[0] == step_index[0] - 1 else np.nan
        return prev

    def _drawn(self, rows: np.ndarray, prev: np.ndarray | None) -> dict[str, np.ndarray]:
        """position, velocity, acceleration (n x 4) of the joints as drawn at `rows`: the
        pike's joint angles and speeds with the mean acceleration over the step before
        (from the speeds), or, for a pike that records no angles, the body's angles from
        the N-CPG's command (cosim/body.py, `body_joint_angles`: the expansion of the step
        before's command; the command itself at a run's start) and the command's rates."""
        h, nan = self.spec.comm_step, np.full((len(rows), JOINTS), np.nan)
        if self.joint_source == "pike":
            speed = rows[:, self._pike["joint_speed"]] if "joint_speed" in self._pike else nan
            accel = nan if prev is None or "joint_speed" not in self._pike else \
                (speed - prev[:, self._pike["joint_speed"]]) / h
            return {"position": rows[:, self._pike["joint_angle"]], "velocity": speed, "acceleration": accel}
        theta = rows[:, self._joints["theta"]]
        if prev is not None:
            m = prev[:, self._motion]
            body = m[:, :JOINTS] + h * m[:, JOINTS:2 * JOINTS] + (0.5 * h * h) * m[:, 2 * JOINTS:]
            theta = np.where(np.isnan(body), theta, body)
        return {"position": theta, "velocity": rows[:, self._joints["dtheta"]],
                "acceleration": rows[:, self._joints["ddtheta"]]}

    def _frames(self, ns: list[int], rows: np.ndarray, prev: np.ndarray | None) -> None:
        """/tf (the body at the drawn joint angles), /joint_states and /joint_command
        (every `joint_every`-th frame) and /scene/current at the frames' rows (`prev`: the
        rows of the steps before them, `_previous`)."""
        n = len(ns)
        drawn = self._drawn(rows, prev)
        sec, nsec = np.divmod(np.asarray(ns, np.int64), 1_000_000_000)
        half = 0.5 * np.concatenate([rows[:, self._pose[2:3]], drawn["position"]], axis=1)  # head, link1 .. link4
        columns = {"sec": sec, "nanosec": nsec, "x": rows[:, self._pose[0]], "y": rows[:, self._pose[1]]}
        for k, frame in enumerate(self._turning):
            columns[f"qz_{frame}"], columns[f"qw_{frame}"] = np.sin(half[:, k]), np.cos(half[:, k])
        deque(map(self.tf.base.log, self._tf.encode(columns), ns), maxlen=0)
        js = np.flatnonzero(self._frame_index(n) % self.spec.joint_every == 0)
        if len(js):
            jr, js_ns = rows[js], [ns[k] for k in js.tolist()]
            effort = jr[:, self._torque] if self._torque is not None else np.full((len(js), JOINTS), np.nan)
            command = {"position": jr[:, self._joints["theta"]], "velocity": jr[:, self._joints["dtheta"]],
                       "acceleration": jr[:, self._joints["ddtheta"]], "effort": np.full((len(js), JOINTS), np.nan)}
            for channel, values in ((self.joint_states, {**{k: v[js] for k, v in drawn.items()}, "effort": effort}),
                                    (self.joint_command, command)):
                columns = {"sec": sec[js], "nanosec": nsec[js]}
                for v, a in values.items():
                    for j in range(JOINTS):
                        columns[f"{v}{j + 1}"] = a[:, j]
                deque(map(channel.base.log, self._js.encode(columns), js_ns), maxlen=0)
        current = rows[:, self._current]
        last = self._last_current
        if last is not None and np.all(np.abs(current - last).sum(axis=1) <= 1e-4):
            return  # the arrow stands (a steady current, or none)
        for k, (cx, cy) in enumerate(current.tolist()):
            last = self._last_current
            if last is None or abs(cx - last[0]) + abs(cy - last[1]) > 1e-4:
                self.current.log(self._current_update(_stamp(ns[k]), cx, cy), log_time=ns[k])
                self._last_current = (cx, cy)

    def _frame_index(self, n: int) -> np.ndarray:
        """Running numbers of the next n frames (for the joint states' rate)."""
        out = self._frames_done + np.arange(n)
        self._frames_done += n
        return out

    @staticmethod
    def _current_update(stamp: Timestamp, cx: float, cy: float) -> SceneUpdate:
        speed = math.hypot(cx, cy)
        arrows = []
        if speed > 1e-6:
            length = ARROW_SCALE * speed
            arrows.append(ArrowPrimitive(
                pose=Pose(position=Vector3(x=0.0, y=0.0, z=ARROW_HEIGHT), orientation=_z_rotation(math.atan2(cy, cx))),
                shaft_length=0.75 * length, head_length=0.25 * length, shaft_diameter=0.015, head_diameter=0.04,
                color=CURRENT_COLOR))
        label = TextPrimitive(pose=Pose(position=Vector3(x=0.0, y=0.0, z=ARROW_HEIGHT + 0.08), orientation=IDENTITY),
                              billboard=True, font_size=14.0, scale_invariant=True, color=LABEL_COLOR,
                              text=f"current {speed:.2f} m/s" if speed > 1e-6 else "no current")
        return SceneUpdate(entities=[SceneEntity(timestamp=stamp, frame_id="fish", id="current", frame_locked=True,
                                                 arrows=arrows, texts=[label])])

    def close(self) -> None:
        for ch in self.channels():
            ch.close()
