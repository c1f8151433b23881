"""A trace's 3D scene as a viewer plays it back: the scene entities (foxglove.SceneUpdate) and
the frame transforms (/tf) decoded from the MCAP file by the generic decoders any MCAP reader
uses (mcap-protobuf-support, mcap-ros2-support, which read each channel's own schema), and, at a
time t, every entity that is shown then with its pose in the fixed frame.

Nothing here knows the fish: the entities are whatever the trace's SceneUpdate channels hold,
so that a picture drawn from them (figures/scene_render.py) shows what Foxglove would draw,
mistakes included.  What a viewer does and this does too:

- an entity replaces the one of the same topic and id sent before it (SceneUpdate's
  contract), a deletion removes one (by id) or all of a topic's, and an entity with a
  lifetime is gone once it has passed;
- an entity is drawn in its `frame_id`: a `frame_locked` one at the transforms of the time
  shown, any other at the transforms of its own timestamp;
- a transform is the newest of its child frame at or before the time asked (Foxglove
  interpolates between two; the test pictures are drawn at times of /tf messages, where the
  two agree).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError

SCENE_SCHEMA = "foxglove.SceneUpdate"
TRANSFORMS_SCHEMAS = ("foxglove_msgs/msg/FrameTransforms", "foxglove.FrameTransforms")
DELETE_MATCHING_ID, DELETE_ALL = 0, 1


def _ns(stamp) -> int:
    """Nanoseconds of a decoded time: protobuf's (seconds, nanos) or ROS 2's (sec, nanosec)."""
    if hasattr(stamp, "seconds"):
        return int(stamp.seconds) * 1_000_000_000 + int(stamp.nanos)
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def rotation_matrix(q) -> np.ndarray:
    """3 x 3 rotation of a quaternion with fields x, y, z, w (normalised first, as viewers do)."""
    x, y, z, w = float(q.x), float(q.y), float(q.z), float(q.w)
    n = x * x + y * y + z * z + w * w
    if n == 0.0:
        return np.eye(3)
    s = 2.0 / n
    return np.array([[1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
                     [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
                     [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)]])


@dataclass(frozen=True)
class Rigid:
    """A pose: p' = R p + t."""

    R: np.ndarray
    t: np.ndarray

    @classmethod
    def identity(cls) -> "Rigid":
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def of_pose(cls, pose) -> "Rigid":
        """A protobuf Pose (position, orientation); an unset pose is the identity."""
        p = pose.position
        return cls(rotation_matrix(pose.orientation) if pose.HasField("orientation") else np.eye(3),
                   np.array([p.x, p.y, p.z], float))

    def __matmul__(self, other: "Rigid") -> "Rigid":
        return Rigid(self.R @ other.R, self.R @ other.t + self.t)

    def apply(self, points: np.ndarray) -> np.ndarray:
        """(n, 3) points mapped by this pose."""
        return np.asarray(points, float) @ self.R.T + self.t


@dataclass
class TransformTree:
    """Each child frame's transforms in time order: child -> (times ns, parents, poses)."""

    edges: dict[str, tuple[list[int], list[str], list[Rigid]]] = field(default_factory=dict)

    def add(self, t_ns: int, parent: str, child: str, pose: Rigid) -> None:
        times, parents, poses = self.edges.setdefault(child, ([], [], []))
        k = int(np.searchsorted(times, t_ns, side="right"))
        times.insert(k, t_ns)
        parents.insert(k, parent)
        poses.insert(k, pose)

    def _edge(self, child: str, t_ns: int) -> tuple[str, Rigid] | None:
        times, parents, poses = self.edges[child]
        k = int(np.searchsorted(times, t_ns, side="right")) - 1
        return None if k < 0 else (parents[k], poses[k])

    def _to_root(self, frame: str, t_ns: int) -> tuple[str, Rigid] | None:
        """(root, root <- frame) at t_ns; None where a frame on the way has no transform yet."""
        chain, seen, at = Rigid.identity(), {frame}, frame
        while at in self.edges:
            edge = self._edge(at, t_ns)
            if edge is None:
                return None
            at, chain = edge[0], edge[1] @ chain
            if at in seen:
                raise InputError(f"/tf: the frames form a loop through '{at}'")
            seen.add(at)
        return at, chain

    def lookup(self, fixed: str, frame: str, t_ns: int) -> Rigid | None:
        """The pose of `frame` in `fixed` at t_ns (fixed <- frame), None where the tree does
        not join them then (no transform yet, or two roots)."""
        a, b = self._to_root(frame, t_ns), self._to_root(fixed, t_ns)
        if a is None or b is None or a[0] != b[0]:
            return None
        inv = Rigid(b[1].R.T, -b[1].R.T @ b[1].t)
        return inv @ a[1]


@dataclass(frozen=True)
class ShownEntity:
    """An entity as drawn at one time: its topic, the decoded SceneEntity and the pose of its
    frame in the fixed frame."""

    topic: str
    entity: object
    frame_pose: Rigid


@dataclass
class ScenePlayback:
    """The scene channels of a trace, decoded: per topic the SceneUpdate messages in log-time
    order, and the transform tree of /tf (or any FrameTransforms channel)."""

    path: Path
    updates: dict[str, list[tuple[int, object]]]
    transforms: TransformTree
    tf_times: list[int]

    def entities_at(self, t_ns: int) -> dict[tuple[str, str], object]:
        """(topic, id) -> the SceneEntity shown at t_ns."""
        shown: dict[tuple[str, str], object] = {}
        for topic, msgs in self.updates.items():
            for log_time, update in msgs:
                if log_time > t_ns:
                    break
                for d in update.deletions:
                    if _ns(d.timestamp) > t_ns:
                        continue
                    if d.type == DELETE_ALL:
                        shown = {k: v for k, v in shown.items() if k[0] != topic}
                    elif d.type == DELETE_MATCHING_ID:
                        shown.pop((topic, d.id), None)
                for e in update.entities:
                    shown[(topic, e.id)] = e
        alive = {}
        for key, e in shown.items():
            life = _ns(e.lifetime) if e.HasField("lifetime") else 0
            if life == 0 or _ns(e.timestamp) + life >= t_ns:
                alive[key] = e
        return alive

    def shown(self, t_ns: int, fixed_frame: str = "world") -> list[ShownEntity]:
        """Every entity drawn at t_ns whose frame reaches `fixed_frame`, with its frame's pose
        (an entity whose frame is unknown then is left out, as a viewer leaves it out)."""
        out = []
        for (topic, _id), e in sorted(self.entities_at(t_ns).items()):
            at = t_ns if e.frame_locked else _ns(e.timestamp)
            pose = self.transforms.lookup(fixed_frame, e.frame_id, at)
            if pose is not None:
                out.append(ShownEntity(topic, e, pose))
        return out

    def frame_pose(self, frame: str, t_ns: int, fixed_frame: str = "world") -> Rigid | None:
        return self.transforms.lookup(fixed_frame, frame, t_ns)


def read_scene(path: str | Path) -> ScenePlayback:
    """The scene and the transforms of an MCAP trace, decoded by their own schemas."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    try:
        from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoders
        from mcap_ros2.decoder import DecoderFactory as Ros2Decoders
    except ImportError as e:  # the test extras have them
        raise InputError(f"drawing a trace's scene needs mcap-protobuf-support and mcap-ros2-support "
                         f"(pip install -e '.[test]'): {e}") from e
    path = Path(path)
    updates: dict[str, list[tuple[int, object]]] = {}
    tree, tf_times = TransformTree(), []
    try:
        with open(path, "rb") as f:
            reader = make_reader(f, decoder_factories=[ProtobufDecoders(), Ros2Decoders()])
            summary = reader.get_summary()
            if summary is None:
                raise InputError(f"{path}: no summary (an unfinished trace: rename a .part only once the run is over)")
            wanted = [c.topic for c in summary.channels.values()
                      if summary.schemas.get(c.schema_id) is not None
                      and summary.schemas[c.schema_id].name in (SCENE_SCHEMA,) + TRANSFORMS_SCHEMAS]
            for schema, channel, message, msg in reader.iter_decoded_messages(topics=wanted, log_time_order=True):
                if schema.name == SCENE_SCHEMA:
                    updates.setdefault(channel.topic, []).append((message.log_time, msg))
                    continue
                tf_times.append(message.log_time)
                for tf in msg.transforms:
                    tr, q = tf.translation, tf.rotation
                    tree.add(_ns(tf.timestamp), tf.parent_frame_id, tf.child_frame_id,
                             Rigid(rotation_matrix(q), np.array([tr.x, tr.y, tr.z], float)))
    except FileNotFoundError as e:
        raise InputError(f"{path}: no such trace") from e
    except (McapError, ValueError) as e:
        raise InputError(f"{path}: not a readable MCAP trace ({e})") from e
    if not updates:
        raise InputError(f"{path}: no {SCENE_SCHEMA} channel: nothing to draw")
    return ScenePlayback(path, updates, tree, tf_times)
