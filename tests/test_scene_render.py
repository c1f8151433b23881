"""The 3D scene and the plots of docs/foxglove_layout.json as drawn from a real run's trace
(figures/scene_render.py, which draws the trace's own SceneUpdate primitives at the poses of
its /tf, as a viewer would): the fish's bodies are drawn where /tf puts the head, as long and
as wide as the model's bodies, the fin behind them, and each plot's line where its values are.

What is checked is pixels of the picture, against what the test reads itself: /tf decoded by
mcap-ros2-support, the signals by the project's reader, the bodies' sizes from the trace's
metadata (cosim/body.py), never from the renderer."""
from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory as Ros2Decoders

from robofish_cosim.cosim.body import BodyGeometry
from robofish_cosim.errors import InputError
from robofish_cosim.experiments.single_run.run import run_scenario
from robofish_cosim.figures.scene_render import BACKGROUND, read_layout, render_scene
from robofish_cosim.io.scene_playback import read_scene
from robofish_cosim.io.trace_reader import read_trace

LAYOUT = Path(__file__).resolve().parent.parent / "docs" / "foxglove_layout.json"
SCENARIO = 'name = "render"\nduration = 2.0\n'
TOLERANCE_PX = 3


@pytest.fixture(scope="module")
def trace(tmp_path_factory) -> Path:
    base = tmp_path_factory.mktemp("render")
    (base / "render.toml").write_text(SCENARIO)
    assert run_scenario(base / "render.toml", base / "out", plots=False).status == "complete"
    return base / "out" / "trace.mcap"


@pytest.fixture(scope="module")
def playback(trace):
    return read_scene(trace)


def body_colors(playback):
    """The colours of the head and the fin as the trace's /scene/body gives them."""
    (_, update), = playback.updates["/scene/body"]
    by_id = {e.id: e for e in update.entities}
    return by_id["head"].spheres[0].color, by_id["fin"].triangles[0].color


def head_and_joints(trace: Path, log_time: int) -> tuple[float, float, float, np.ndarray]:
    """x, y, psi of world -> head and the four joint angles of the /tf message at log_time."""
    with open(trace, "rb") as f:
        for _s, _c, message, msg in make_reader(f, decoder_factories=[Ros2Decoders()]).iter_decoded_messages(
                topics=["/tf"]):
            if message.log_time == log_time:
                tf = {t.child_frame_id: t for t in msg.transforms}
                yaw = lambda q: 2.0 * math.atan2(q.z, q.w)  # noqa: E731  (turns about z only)
                head = tf["head"]
                assert tf["head"].parent_frame_id == "world"
                return (head.translation.x, head.translation.y, yaw(head.rotation),
                        np.array([yaw(tf[f"link{b}"].rotation) for b in range(1, 5)]))
    raise AssertionError(f"no /tf message at {log_time}")


def over_background(color) -> np.ndarray:
    """RGB (0..255) of a translucent colour laid once on the 3D panel's background (None: the
    background itself)."""
    bg = np.array([int(BACKGROUND[k:k + 2], 16) for k in (1, 3, 5)], float)
    if color is None:
        return bg
    rgb = 255.0 * np.array([color.r, color.g, color.b])
    return color.a * rgb + (1.0 - color.a) * bg


def mask_of(pixels: np.ndarray, rgb: np.ndarray, tol: float = 12.0) -> np.ndarray:
    return np.abs(pixels[..., :3].astype(float) - rgb).max(axis=-1) <= tol


def inside(pic, axes: str, mask: np.ndarray) -> np.ndarray:
    """`mask` cleared outside the axes' box."""
    x0, y0, x1, y1 = pic.axes[axes].get_window_extent().extents
    height = mask.shape[0]
    out = np.zeros_like(mask)
    rows = slice(int(math.ceil(height - y1)), int(height - y0))
    cols = slice(int(math.ceil(x0)), int(x1))
    out[rows, cols] = mask[rows, cols]
    return out


def extent(mask: np.ndarray) -> tuple[float, float, float, float]:
    """(first column, last column, first row, last row) of a mask's pixels, edges included."""
    rows, cols = np.nonzero(mask)
    assert len(rows), "nothing drawn in that colour"
    return cols.min(), cols.max() + 1, rows.min(), rows.max() + 1


def test_the_bodies_are_drawn_where_tf_puts_the_head_at_the_models_size(trace, playback):
    t_log = playback.tf_times[30]  # 1.5 s in: swimming, the body bent
    start = min(playback.tf_times)
    pic = render_scene(trace, LAYOUT, t=(t_log - start) * 1e-9, playback=playback)
    pixels = pic.pixels()
    x, y, psi, theta = head_and_joints(trace, t_log)
    body = BodyGeometry.from_metadata(read_trace(trace).metadata["body"])
    assert np.allclose(pic.centre[:2], [x, y])  # the view follows the head, as the layout says
    body_color, _ = body_colors(playback)
    drawn = inside(pic, "top", mask_of(pixels, over_background(body_color)))
    # the head: body colour all around the point /tf gives it
    col, row = np.rint(pic.to_pixel("top", [x, y])[0]).astype(int)
    assert drawn[row - 3:row + 4, col - 3:col + 4].mean() > 0.9
    # ... and not where the tail would be if the fish were drawn turned the other way round
    ahead = pic.to_pixel("top", [x + 0.5 * math.cos(psi), y + 0.5 * math.sin(psi)])[0]
    assert not drawn[int(ahead[1]) - 3:int(ahead[1]) + 4, int(ahead[0]) - 3:int(ahead[0]) + 4].any()
    # the planform of the model's bodies at these joint angles spans the same pixels
    outlines, _fin = body.outlines_world(x, y, psi, theta)
    px = pic.to_pixel("top", np.vstack(outlines))
    expected = (px[:, 0].min(), px[:, 0].max(), px[:, 1].min(), px[:, 1].max())
    assert np.allclose(extent(drawn), expected, atol=TOLERANCE_PX), (extent(drawn), expected)


def test_a_straight_fish_is_the_models_length_from_above_and_with_its_fin_from_the_side(trace, playback):
    t_log = playback.tf_times[0]
    x, y, psi, theta = head_and_joints(trace, t_log)
    assert abs(psi) < 1e-9 and np.abs(theta).max() < 0.01  # the run starts straight (to 1 mm), along x
    pic = render_scene(trace, LAYOUT, t=0.0, playback=playback)
    pixels = pic.pixels()
    body = BodyGeometry.from_metadata(read_trace(trace).metadata["body"])
    px_per_m = np.diff(pic.to_pixel("top", [[0.0, 0.0], [1.0, 0.0]])[:, 0])[0]
    body_color, fin_color = body_colors(playback)
    top = extent(inside(pic, "top", mask_of(pixels, over_background(body_color))))
    length = body.head_length + sum(body.link_length)  # nose to the end of link 4 (the fin is edge-on)
    assert abs((top[1] - top[0]) - length * px_per_m) <= TOLERANCE_PX
    assert abs((top[3] - top[2]) - body.head_width * px_per_m) <= TOLERANCE_PX  # the head is the widest
    side_body = inside(pic, "side", mask_of(pixels, over_background(body_color)))
    side_fin = inside(pic, "side", mask_of(pixels, over_background(fin_color)))
    nose = pic.to_pixel("side", [x + 0.5 * body.head_length, 0.0])[0, 0]
    tail = pic.to_pixel("side", [x + 0.5 * body.head_length - body.length, 0.0])[0, 0]
    assert abs(extent(side_body)[1] - nose) <= TOLERANCE_PX
    fin = extent(side_fin)
    assert abs(fin[0] - tail) <= TOLERANCE_PX and abs(fin[1] - (tail + body.fin_chord * px_per_m)) <= TOLERANCE_PX
    # half-way along its chord the fin is one span high (a trapezoid from 0.5 to 1.5 spans, cosim/body.py)
    # (its outline drawn on its edges: from the first to the last pixel off the background)
    mid = int(round(tail + 0.5 * body.fin_chord * px_per_m))
    column = np.flatnonzero(side_fin[:, mid])
    seen = np.flatnonzero(inside(pic, "side", ~mask_of(pixels, over_background(None), tol=6.0))[:, mid])
    seen = seen[(seen > column.min() - 10) & (seen < column.max() + 10)]
    assert abs((seen.max() + 1 - seen.min()) - body.fin_span * px_per_m) <= TOLERANCE_PX
    assert abs((extent(side_body)[3] - extent(side_body)[2]) - body.head_height * px_per_m) <= TOLERANCE_PX


def test_each_plot_of_the_layout_draws_its_line_through_the_traces_values(trace, playback):
    pic = render_scene(trace, LAYOUT, t=1.0, playback=playback)
    pixels = pic.pixels()
    layout = read_layout(LAYOUT)
    assert [s.path for s in layout.plots[0].series] == ["/signals.u", "/signals.v"]
    assert len(pic.lines) == len(layout.plots) == 3
    head = read_trace(trace).table("/head/state")
    u_line = pic.lines["plot0"][0]
    rgb = np.array([int(u_line.get_color()[k:k + 2], 16) for k in (1, 3, 5)], float)
    on_line = inside(pic, "plot0", mask_of(pixels, rgb, tol=40.0))
    legend = pic.axes["plot0"].get_legend().get_window_extent()
    height = pixels.shape[0]
    checked = 0
    for k in np.linspace(20, len(head["t"]) - 20, 12).astype(int):
        col, row = pic.to_pixel("plot0", [head["t"][k], head["u"][k]])[0]
        if legend.x0 - 2 <= col <= legend.x1 + 2 and height - legend.y1 - 2 <= row <= height - legend.y0 + 2:
            continue  # under the legend
        rows = np.flatnonzero(on_line[:, int(round(col))])
        assert len(rows) and np.abs(rows - row).min() <= 2, (head["t"][k], rows, row)
        checked += 1
    assert checked >= 8
    for k in (1, 2):  # the power and the joints: lines drawn in their panels
        first = pic.lines[f"plot{k}"][0]
        rgb = np.array([int(first.get_color()[j:j + 2], 16) for j in (1, 3, 5)], float)
        assert inside(pic, f"plot{k}", mask_of(pixels, rgb, tol=40.0)).sum() > 200


def test_a_file_without_a_scene_is_refused_in_one_line(tmp_path):
    bad = tmp_path / "not.mcap"
    bad.write_bytes(b"not an mcap file")
    with pytest.raises(InputError, match="not.mcap"):
        read_scene(bad)
    with pytest.raises(InputError, match="no such trace"):
        read_scene(tmp_path / "missing.mcap")


def _update(cls, t_s: float, entities=(), deletions=()):
    """A SceneUpdate (protobuf, the trace's own schema) with entities (id, frame, lifetime s,
    frame_locked) and deletions (id or None for all, at t_s)."""
    msg = cls()
    for eid, frame, life, locked in entities:
        e = msg.entities.add(id=eid, frame_id=frame, frame_locked=locked)
        e.timestamp.seconds, e.timestamp.nanos = int(t_s), int(round((t_s % 1) * 1e9))
        if life:
            e.lifetime.seconds = int(life)
    for eid in deletions:
        d = msg.deletions.add(type=0 if eid is not None else 1, id=eid or "")
        d.timestamp.seconds = int(t_s)
    return int(t_s * 1e9), msg


def test_playback_replaces_deletes_and_expires_entities_and_chains_transforms():
    """What a viewer does with SceneUpdate and /tf (io/scene_playback.py): an entity replaces the
    one of its id, deletions remove one or all of a topic's, a lifetime ends it; a frame-locked
    entity moves with its frame, another stays at the transforms of its own timestamp."""
    from foxglove.messages import SceneUpdate
    from robofish_cosim.io.scene_playback import Rigid, ScenePlayback, TransformTree, rotation_matrix
    from robofish_cosim.io.scene_schemas import protobuf_class
    cls, _ = protobuf_class(SceneUpdate)
    s = 1_000_000_000
    updates = {"/a": [_update(cls, 0, [("x", "world", 0, True), ("y", "world", 2, True)]),
                      _update(cls, 3, [("z", "world", 0, True)], deletions=["x"]),
                      _update(cls, 5, deletions=[None])],
               "/b": [_update(cls, 0, [("x", "head", 0, True), ("still", "head", 0, False)])]}
    tree = TransformTree()
    quarter_turn = rotation_matrix(SimpleNamespace(x=0.0, y=0.0, z=math.sin(math.pi / 4), w=math.cos(math.pi / 4)))
    for t in range(0, 7):  # world -> body: x = t m, turned by 90 degrees; body -> head: 1 m ahead
        tree.add(t * s, "world", "body", Rigid(quarter_turn, np.array([float(t), 0.0, 0.0])))
        tree.add(t * s, "body", "head", Rigid(np.eye(3), np.array([1.0, 0.0, 0.0])))
    sc = ScenePlayback(Path("made-up.mcap"), updates, tree, [t * s for t in range(7)])
    ids = lambda t: sorted(f"{topic}:{eid}" for topic, eid in sc.entities_at(int(t * s)))  # noqa: E731
    assert ids(1) == ["/a:x", "/a:y", "/b:still", "/b:x"]
    assert ids(2.5) == ["/a:x", "/b:still", "/b:x"]  # y's 2 s are over
    assert ids(4) == ["/a:z", "/b:still", "/b:x"]  # x deleted, z added
    assert ids(6) == ["/b:still", "/b:x"]  # /a cleared, /b untouched
    # head = world <- body <- head: 1 m ahead of the body, along the body's turned x axis (world y)
    assert np.allclose(sc.frame_pose("head", 4 * s).t, [4.0, 1.0, 0.0])
    shown = {(e.topic, e.entity.id): e.frame_pose.t for e in sc.shown(4 * s)}
    assert np.allclose(shown["/b", "x"], [4.0, 1.0, 0.0])  # frame-locked: where the head is now
    assert np.allclose(shown["/b", "still"], [0.0, 1.0, 0.0])  # at its own timestamp's transforms
    assert sc.frame_pose("nowhere", 4 * s) is None
