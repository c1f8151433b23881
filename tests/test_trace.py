"""MCAP traces: round trip, generic decoders, sequence numbers, units in the CSV, the 3D
scene against the pike's own centre of mass, events and disturbances on /log, a full
disk, decimation, interrupted (SIGINT) and killed (SIGKILL) runs (in a reused folder)."""
from __future__ import annotations

import csv
import errno
import io
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.decoder import DecoderFactory
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoders
from mcap_ros2.decoder import DecoderFactory as Ros2Decoders

from robofish_cosim.paths import ROOT, SCENARIO_DIR, fmu_path
from robofish_cosim.cosim.fish import PikeSystem
from robofish_cosim.cosim.body import BodyGeometry, body_joint_angles, link_frames
from robofish_cosim.io.scene import SceneSpec
from robofish_cosim.io.channels import SIGNAL_GROUPS
from robofish_cosim.io.trace import TraceWriter
from robofish_cosim.io.trace_reader import is_indexed, read_trace
from robofish_cosim.io.trace_text import info, to_csv


class _Json(DecoderFactory):
    def decoder_for(self, message_encoding, schema):
        return json.loads if message_encoding == "json" else None


def decoded(path: Path) -> dict[str, list[tuple[int, int, object]]]:
    """topic -> [(sequence, log_time, message)] by the generic decoders: mcap-ros2-support
    (CDR), mcap-protobuf-support (Foxglove's schemas), JSON."""
    out: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[Ros2Decoders(), ProtobufDecoders(), _Json()])
        for _schema, channel, message, msg in reader.iter_decoded_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append((message.sequence, message.log_time, msg))
    return out


def present_groups(index):
    """The groups of /signals whose signals the system records (the writer leaves the others out)."""
    return [g for g in SIGNAL_GROUPS if all(r in index for f in g.fields for r in f.refs)]


@pytest.fixture(scope="module")
def recorded():
    """2 s of swimming in a current: the rows, the index, the body and the masses."""
    with PikeSystem(0.01, pike_fmu=fmu_path("Pike")) as fish:
        fish.set_current(-0.05, 0.01)
        swim = fish.run(2.0)
        pike = fish.master.fmus[fish.master.names.index("pike")]
        masses = [float(pike.variables["head_mass"].start)] + \
            [float(pike.variables[f"link_mass[{i}]"].start) for i in range(1, 5)]
        return swim, dict(fish.master.signal_index), fish.guids, BodyGeometry.of_system(fish), masses


@pytest.fixture(scope="module")
def trace_file(recorded, tmp_path_factory):
    swim, index, guids, body, _ = recorded
    path = tmp_path_factory.mktemp("trace") / "t.mcap"
    steps = np.arange(1, len(swim) + 1)
    with TraceWriter(path, index, {"fmus": guids}, scene=SceneSpec.at_rates(body, 0.01)) as w:
        for k in range(0, len(swim), 100):  # period by period, as a run feeds it
            w.write_rows(steps[k:k + 100], swim.t[k:k + 100], swim.rows[k:k + 100])
        w.write_event(0.5, "schedule", "frequency = 1.2", {"frequency": 1.2})
    return path


def test_trace_round_trips_every_signal(recorded, trace_file):
    """One /signals message per step; its groups (the topics of earlier traces) read as topics."""
    swim, index, guids, _, _ = recorded
    tr = read_trace(trace_file)
    assert tr.complete and is_indexed(trace_file)
    assert tr.metadata["fmus"] == guids and tr.metadata["run_end"]["status"] == "complete"
    ch = tr.channels["/signals"]
    assert (ch["schema_name"], ch["schema_encoding"], ch["encoding"]) == ("robofish/msg/Signals", "ros2msg", "cdr")
    groups = present_groups(index)
    assert [g.topic for g in groups] == [g.topic for g in SIGNAL_GROUPS if g.topic != "/servo"]  # no servo here
    assert tr.topics()[:len(groups)] == [g.topic for g in groups]
    everything = tr.table("/signals")
    for group in groups:
        tab = tr.table(group.topic)
        assert list(tab) == ["t"] + [f.name for f in group.fields]
        assert tr.units(group.topic)["t"] == "s" and all(tr.units(group.topic)[f.name] == f.unit for f in group.fields)
        assert np.array_equal(tab["t"], swim.t) and tr.count(group.topic) == len(swim)
        for f in group.fields:
            expect = swim.rows[:, [index[r] for r in f.refs]] * f.scale
            assert np.array_equal(tab[f.name].reshape(len(swim), -1), expect), (group.topic, f.name)  # bit for bit
            assert np.array_equal(everything[f.name], tab[f.name])
    assert list(everything) == ["t"] + [f.name for g in groups for f in g.fields]
    ev = tr.table("/controller")
    assert list(ev["action"]) == ["frequency = 1.2"] and ev["command"][0] == {"frequency": 1.2}


def test_generic_decoders_read_every_message_and_sequences_count_per_channel(recorded, trace_file):
    """mcap-ros2-support decodes /signals to the same numbers; every channel's messages
    are numbered 1, 2, ... (`sequence` used to be always 0)."""
    swim, index, _, _, _ = recorded
    msgs = decoded(trace_file)
    assert [s for s, _, _ in msgs["/signals"]] == list(range(1, len(swim) + 1))
    for group in present_groups(index):
        for f in group.fields:
            got = np.array([getattr(m, f.name) for _, _, m in msgs["/signals"]], float).reshape(len(swim), -1)
            assert np.array_equal(got, swim.rows[:, [index[r] for r in f.refs]] * f.scale), f.name
    for topic, items in msgs.items():
        assert [s for s, _, _ in items] == list(range(1, len(items) + 1)), topic
    with open(trace_file, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.statistics.message_count == sum(len(v) for v in msgs.values())
    encodings = {c.topic: c.message_encoding for c in summary.channels.values()}
    assert (encodings["/tf"], encodings["/joint_states"], encodings["/scene/body"]) == ("cdr", "cdr", "protobuf")
    # Foxglove's well-known schemas, by the names Foxglove recognises them under in each encoding
    assert {s.name for s in summary.schemas.values()} >= {"foxglove_msgs/msg/FrameTransforms", "foxglove.SceneUpdate",
                                                         "foxglove_msgs/msg/JointStates", "foxglove.Log"}


def _compose(transforms: dict[str, object]) -> dict[str, tuple[np.ndarray, float]]:
    """World position and heading of every frame of one FrameTransforms message (planar)."""
    by_child = {tf.child_frame_id: tf for tf in transforms}
    out: dict[str, tuple[np.ndarray, float]] = {"world": (np.zeros(2), 0.0)}

    def pose(frame):
        if frame not in out:
            tf = by_child[frame]
            p, a = pose(tf.parent_frame_id)
            assert tf.rotation.x == tf.rotation.y == 0.0 and tf.translation.z == 0.0  # planar
            c, s = math.cos(a), math.sin(a)
            d = np.array([tf.translation.x, tf.translation.y])
            out[frame] = (p + np.array([c * d[0] - s * d[1], s * d[0] + c * d[1]]),
                          a + 2 * math.atan2(tf.rotation.z, tf.rotation.w))
        return out[frame]
    for child in by_child:
        pose(child)
    return out


def test_frame_transforms_put_the_links_where_the_pike_has_them(recorded, trace_file):
    """/tf composed frame by frame gives the poses of cosim/body.py at the pike's joint angles
    (which the kinematic pike has from the N-CPG's motion expanded over each step), and the
    links' centres of mass from them are the pike's own com_x, com_y (an FMU output) to
    round-off."""
    swim, index, _, body, masses = recorded
    msgs = decoded(trace_file)
    tfs = msgs["/tf"]
    assert len(tfs) == len(swim) // 5  # 20 Hz of a 10 ms step: every 5th step
    t_ns = np.rint(swim.t * 1e9).astype(np.int64)
    theta = swim.rows[:, [index[f"pike.joint_angle[{i}]"] for i in range(1, 5)]]
    assert np.abs(theta - body_joint_angles(swim.theta, swim.dtheta, swim.ddtheta, 0.01))[1:].max() < 1e-12
    pos, heading = link_frames(swim.x, swim.y, swim.psi, theta, body)
    worst = 0.0
    for _, log_time, m in tfs:
        k = int(np.flatnonzero(t_ns == log_time)[0])
        frames = _compose(m.transforms)
        assert set(frames) == {"world", "head", "fish", "link1", "link2", "link3", "link4"}
        for j, name in enumerate(("head", "link1", "link2", "link3", "link4")):
            p, a = frames[name]
            assert np.allclose(p, pos[k, j], atol=1e-12) and math.isclose(a, heading[k, j], abs_tol=1e-12), name
        assert np.allclose(frames["fish"][0], [swim.x[k], swim.y[k]]) and frames["fish"][1] == 0.0
        mids = [frames["head"][0]] + [frames[f"link{b}"][0] - 0.5 * body.link_length[b - 1] *
                                      np.array([math.cos(frames[f"link{b}"][1]), math.sin(frames[f"link{b}"][1])])
                                      for b in range(1, 5)]
        com = sum(mm * p for mm, p in zip(masses, mids)) / sum(masses)
        worst = max(worst, float(np.abs(com - [swim.com_x[k], swim.com_y[k]]).max()))
    assert worst < 1e-12


def test_the_scene_body_trail_current_and_joint_states(recorded, trace_file):
    swim, _, _, body, _ = recorded
    msgs = decoded(trace_file)
    (_, t0, scene), = msgs["/scene/body"]  # once, at the start
    assert t0 == 10_000_000
    ents = {e.id: e for e in scene.entities}
    assert set(ents) == {"head", "link1", "link2", "link3", "link4", "fin"}
    assert all(e.frame_locked and e.frame_id == (e.id if e.id != "fin" else "link4") for e in ents.values())
    assert ents["head"].spheres[0].size.x == pytest.approx(body.head_length)
    assert [ents[f"link{b}"].cylinders[0].size.z for b in range(1, 5)] == pytest.approx(body.link_length)
    fin = [(p.x, p.z) for p in ents["fin"].lines[0].points]
    assert min(x for x, _ in fin) == pytest.approx(-body.link_length[-1] - body.fin_chord)
    # the trail ends at the head, in the world frame
    t_ns = np.rint(swim.t * 1e9).astype(np.int64)
    _, log_time, trail = msgs["/scene/trail"][-1]
    k = int(np.flatnonzero(t_ns == log_time)[0])
    last = trail.entities[0].lines[0].points[-1]
    assert trail.entities[0].frame_id == "world" and (last.x, last.y) == (swim.x[k], swim.y[k])
    # the current (constant here): one arrow along it, 3 m per m/s
    (_, _, cur), = msgs["/scene/current"]
    arrow = cur.entities[0].arrows[0]
    q = arrow.pose.orientation
    assert 2 * math.atan2(q.z, q.w) == pytest.approx(math.atan2(0.01, -0.05))
    assert arrow.shaft_length + arrow.head_length == pytest.approx(3.0 * math.hypot(0.05, 0.01))
    # joint states: the pike's own joints and torques, the N-CPG's command beside them, at 10 Hz
    js, command = msgs["/joint_states"], msgs["/joint_command"]
    assert len(js) == len(command) == len(swim) // 10
    joint = lambda v: swim.rows[:, [swim._index[f"pike.{v}[{i}]"] for i in range(1, 5)]]  # noqa: E731
    _, log_time, m = js[3]
    k = int(np.flatnonzero(t_ns == log_time)[0])
    assert [j.name for j in m.joints] == ["joint1", "joint2", "joint3", "joint4"]
    assert [j.position for j in m.joints] == joint("joint_angle")[k].tolist()
    assert [j.velocity for j in m.joints] == joint("joint_speed")[k].tolist()
    assert [j.acceleration for j in m.joints] == pytest.approx(
        ((joint("joint_speed")[k] - joint("joint_speed")[k - 1]) / 0.01).tolist(), rel=1e-12)
    assert [j.effort for j in m.joints] == swim.torque[k].tolist()
    assert command[3][1] == log_time and [j.position for j in command[3][2].joints] == swim.theta[k].tolist()
    assert [j.acceleration for j in command[3][2].joints] == swim.ddtheta[k].tolist()


def test_csv_names_units_and_prints_short_numbers(trace_file, tmp_path):
    """Each column says its unit; 15 significant digits, so that 15 deg converted to rad
    and back prints as 15, not 14.999999999999998."""
    buf = io.StringIO()
    n = to_csv(trace_file, "/cpg/command", buf)
    rows = list(csv.reader(io.StringIO(buf.getvalue())))
    assert rows[0][:2] == ["t (s)", "amplitude_deg[1] (deg)"] and "frequency (Hz)" in rows[0] and len(rows) == n + 1
    lag = rows[0].index("phase_lag_deg[2] (deg)")
    assert read_trace(trace_file).table("/cpg/command")["phase_lag_deg"][0, 1] == 14.999999999999998
    assert rows[1][lag] == "15" and rows[1][0] == "0.01"
    buf = io.StringIO()
    to_csv(trace_file, "/joints", buf)
    header, first = list(csv.reader(io.StringIO(buf.getvalue())))[:2]
    assert header[1] == "theta[1] (rad)" and header[5] == "dtheta[1] (rad/s)"
    theta = read_trace(trace_file).table("/joints")["theta"][0, 0]
    assert abs(float(first[1]) - theta) <= 5e-15 * abs(theta)  # half a unit of the 15th digit


def test_info_lists_every_topic_with_its_encoding(trace_file):
    text = info(trace_file)
    assert "complete, indexed" in text
    for topic, enc in (("/signals", "cdr"), ("/tf", "cdr"), ("/scene/body", "protobuf"),
                       ("/controller", "json"), ("/log", "protobuf")):
        line = next(x for x in text.splitlines() if x.split()[:1] == [topic])
        assert enc in line.split(), line
    assert "groups of /signals, read as topics (csv --topic): /cpg/command, /joints, /pike/joints, /head/state" in text


def test_decimation_keeps_every_nth_step(recorded, tmp_path):
    swim, index, _, _, _ = recorded
    steps = np.arange(1, len(swim) + 1)
    with TraceWriter(tmp_path / "d.mcap", index, decimation=5) as w:
        w.write_rows(steps, swim.t, swim.rows)
    tab = read_trace(tmp_path / "d.mcap").table("/head/state")
    assert np.array_equal(tab["t"], swim.t[4::5])
    assert np.array_equal(tab["u"], swim.u[4::5])


def test_a_full_disk_names_the_trace_and_keeps_the_part_file(recorded, tmp_path, capfd):
    """ENOSPC when a chunk is written: the OSError names trace.mcap.part (the Rust writer
    itself only says that it failed), nothing is printed, and closing raises it again
    and leaves the .part file."""
    swim, index, _, _, _ = recorded
    w = TraceWriter(tmp_path / "trace.mcap", index)
    real = w._stream._f

    class Full:
        def write(self, data):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        def __getattr__(self, name):
            return getattr(real, name)
    w._stream._f = Full()
    w.flush_seconds = 0.0  # flush at once
    with pytest.raises(OSError) as e:
        w.write_rows(np.arange(1, 51), swim.t[:50], swim.rows[:50])
    assert e.value.errno == errno.ENOSPC and e.value.filename == str(tmp_path / "trace.mcap.part")
    with pytest.raises(OSError) as e:
        w.close("failed", "disk full")
    assert e.value.errno == errno.ENOSPC
    assert (tmp_path / "trace.mcap.part").exists() and not (tmp_path / "trace.mcap").exists()
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_disturbances_and_events_have_channels_of_their_own(tmp_path):
    """An actuator fault: /disturbance says how strong it is and what each joint reaches,
    in step with /cpg/command (amplitude = commanded x efficiency at every message), and
    /log says when it starts and is at full strength; the schedule and the run's end too."""
    from robofish_cosim.experiments.single_run.run import run_scenario
    sc = tmp_path / "fault.toml"
    sc.write_text((SCENARIO_DIR / "actuator_fault.toml").read_text().replace("start = 10.0", "start = 0.5")
                  .replace("ramp = 1.0", "ramp = 0.4") + '\n[[cpg.schedule]]\ntime = 1.0\nfrequency = 1.25\n')
    run_scenario(sc, tmp_path / "run", duration=1.2, plots=False)
    tr = read_trace(tmp_path / "run" / "trace.mcap")
    dist, cmd = tr.table("/disturbance"), tr.table("/cpg/command")
    assert tr.channels["/disturbance"]["units"] == {"t": "s", "strength": "1", "efficiency": "1"}
    assert np.array_equal(dist["t"], cmd["t"])
    assert np.allclose(cmd["amplitude_deg"][:, 3], 25.0 * dist["efficiency"][:, 3], rtol=1e-12)
    assert dist["efficiency"][0, 3] == 1.0 and dist["efficiency"][-1, 3] == pytest.approx(0.4)
    assert np.all(dist["efficiency"][:, :3] == 1.0)
    assert dist["strength"][0] == 0.0 and dist["strength"][-1] == 1.0
    logs = [(t, m) for _, t, m in decoded(tmp_path / "run" / "trace.mcap")["/log"]]
    lines = [(t / 1e9, m.name, m.message, m.level) for t, m in logs]
    text = [x[2] for x in lines]
    assert any(x.startswith("start -> A = [10, 15, 20, 25] deg") for x in text), text
    fault = [x for x in lines if x[1] == "joint 4 at 40 %"]
    assert [(round(t, 6), m) for t, _, m, _ in fault] == [
        (0.5, "joint 4 at 40 % starts: joint 4 reaches 40 % of its commanded amplitude (ramping up over 0.4 s)"),
        (0.9, "joint 4 at 40 % at full strength")]
    assert all(level == 3 for *_, level in fault)  # WARNING
    assert any(t == pytest.approx(1.0) and m.startswith("frequency = 1.25 -> ") for t, _, m, _ in lines)
    assert lines[-1][1:3] == ("run", "run complete") and lines[-1][0] == pytest.approx(1.2)


def _start_run(tmp_path: Path, out: Path | None = None):
    """`robofish run` of a very long calm swim in a subprocess, once its trace has some flushed chunks."""
    out = out or tmp_path / "run"
    cmd = [sys.executable, "-m", "robofish_cosim.cli", "run", str(ROOT / "scenarios" / "calm.toml"),
           "--out", str(out), "--duration", "10000", "--quiet"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    part = out / "trace.mcap.part"  # the trace's name until it is finished
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # wait for some flushed chunks
        if part.exists() and part.stat().st_size > 60_000:
            break
        if proc.poll() is not None:
            break
        time.sleep(0.1)
    else:
        proc.kill()
        pytest.fail("the run wrote no trace: " + proc.stderr.read().decode())
    if proc.poll() is not None:
        pytest.fail(f"the run ended ({proc.returncode}): " + proc.stderr.read().decode())
    return proc, out


def test_sigint_leaves_a_finished_indexed_trace(tmp_path):
    proc, out = _start_run(tmp_path)
    proc.send_signal(signal.SIGINT)
    rc = proc.wait(60)
    stdout, stderr = (s.decode() for s in proc.communicate())
    assert rc == 130, stderr
    assert "Traceback" not in stderr and "robofish run: interrupted" in stderr
    trace = out / "trace.mcap"
    assert is_indexed(trace) and not (out / "trace.mcap.part").exists()
    tr = read_trace(trace)
    assert tr.complete and tr.metadata["run_end"]["status"] == "interrupted"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and set(summary["files"]) == {"trace.mcap", "trajectory.png",
                                                                           "signals.png"}
    assert all((out / f).exists() for f in summary["files"])
    # everything up to the interruption: the last message is the last step simulated
    t = tr.table("/head/state")["t"]
    assert len(t) > 100 and t[-1] == pytest.approx(summary["simulated_time"])
    assert np.allclose(np.diff(t), 0.01)


def test_sigkill_in_a_reused_folder_leaves_no_stale_complete_summary(tmp_path):
    """A run killed in a folder that holds an earlier, complete run: the earlier run's
    outputs are in previous/, summary.json says "running", the trace is the .part file."""
    from robofish_cosim.experiments.single_run.run import run_scenario
    out = tmp_path / "run"
    run_scenario(ROOT / "scenarios" / "calm.toml", out, duration=1.0)
    earlier = {f: (out / f).read_bytes() for f in ("summary.json", "trace.mcap", "trajectory.png", "signals.png")}
    proc, out = _start_run(tmp_path, out)
    time.sleep(1.0)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(60)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "running" and summary["settings"]["duration"] == 10000
    for f, data in earlier.items():  # nothing of the earlier run beside the killed one; kept in previous/
        assert not (out / f).exists() or f == "summary.json", f
        assert (out / "previous" / f).read_bytes() == data, f
    trace = out / "trace.mcap.part"
    tr = read_trace(trace)
    assert not tr.complete and tr.error
    t = tr.table("/head/state")["t"]
    assert len(t) > 100 and np.allclose(np.diff(t), 0.01)  # gap-free up to the last flushed chunk
    assert tr.metadata["scenario"]["name"] == "calm"
    assert tr.count("/tf") >= len(t) // 5  # the scene too
    # the mcap stream reader itself reads messages up to the truncation
    n = 0
    with open(trace, "rb") as f:
        try:
            for rec in StreamReader(f).records:
                n += type(rec).__name__ == "Message"
        except Exception:
            pass
    assert n >= len(t)
    info = subprocess.run([sys.executable, "-m", "robofish_cosim.cli", "trace", "info", str(trace)],
                          capture_output=True, text=True, cwd=ROOT)
    assert info.returncode == 0 and "TRUNCATED" in info.stdout and "/head/state" in info.stdout


def test_sigterm_stops_a_run_cleanly_and_removes_its_fmu_folders(tmp_path):
    """`kill` / `timeout` send SIGTERM: the run stops as it would after two Ctrl-C, with a
    finished trace, an "interrupted" summary and no extracted FMU folder left behind."""
    import os as _os
    temp = tmp_path / "temp"
    temp.mkdir()
    env = dict(_os.environ, TMPDIR=str(temp))
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "robofish_cosim.cli", "run", str(ROOT / "scenarios" / "calm.toml"),
           "--out", str(out), "--duration", "10000", "--quiet"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (out / "trace.mcap.part").exists() and proc.poll() is None:
        time.sleep(0.1)
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, (stdout, stderr)
    assert b"Traceback" not in stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and "trace.mcap" in summary["files"]
    assert read_trace(out / "trace.mcap").complete
    assert list(temp.iterdir()) == []  # fmpy extracts into TMPDIR: nothing left


def test_two_identical_runs_compare_identical(tmp_path):
    """tools/compare_runs.py reads the payload bytes with mcap's reader alone: the new
    encodings (CDR, protobuf) are deterministic."""
    from robofish_cosim.experiments.single_run.run import run_scenario
    for name in ("a", "b"):
        run_scenario(SCENARIO_DIR / "head_on_current.toml", tmp_path / name, duration=0.6, plots=False)
    res = subprocess.run([sys.executable, str(ROOT / "tools" / "compare_runs.py"), str(tmp_path / "a"),
                          str(tmp_path / "b")], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0 and res.stdout.startswith("identical:"), res.stdout + res.stderr


def test_rows_are_copied_when_given_and_must_keep_their_width(recorded, tmp_path):
    """The writer encodes rows a chunk later: what the caller does to its array after
    write_rows does not reach the trace; rows of another width are refused, saying so."""
    swim, index, _, _, _ = recorded
    steps = np.arange(1, len(swim) + 1)
    rows = swim.rows.copy()
    with TraceWriter(tmp_path / "c.mcap", index) as w:
        w.write_rows(steps[:10], swim.t[:10], rows[:10])
        rows[:10] = np.nan  # the caller reuses its array
        w.flush()  # (nothing kept: still the width of the index)
        width = rows.shape[1]
        with pytest.raises(ValueError, match=rf"shape \(2, {width - 1}\) with \(2,\) step indices: expected "
                                             rf"\(2, at least {width}\)"):
            w.write_rows(steps[10:12], swim.t[10:12], rows[10:12, :-1])
        with pytest.raises(ValueError, match=r"with \(1,\) step indices: expected \(2, at least"):
            w.write_rows(steps[10:11], swim.t[10:12], rows[10:12])
        w.write_rows(steps[10:], swim.t[10:], rows[10:])
    tab = read_trace(tmp_path / "c.mcap").table("/head/state")
    assert np.array_equal(tab["u"], swim.u) and np.array_equal(tab["t"], swim.t)


def test_events_do_not_encode_the_kept_rows_and_a_failing_hook_still_finishes_the_trace(recorded, tmp_path):
    """Only write_rows, flush and close turn the kept rows into messages (an event may come
    from inside a step, within a Ctrl-C's reach); a row hook that fails at the close leaves
    a finished trace that says so, and the error is raised."""
    swim, index, _, _, _ = recorded
    steps = np.arange(1, len(swim) + 1)
    calls = []
    w = TraceWriter(tmp_path / "h.mcap", index, flush_seconds=0.0)

    def hook(s, t, rows):
        calls.append(len(t))
        if len(calls) == 3:
            raise RuntimeError("the hook's bug")
    w.on_rows(hook)
    w.write_rows(steps[:50], swim.t[:50], swim.rows[:50])  # due at once: flushed
    assert calls == [50]
    w._last_flush = time.monotonic() + 3600  # (not due again)
    w.write_rows(steps[50:80], swim.t[50:80], swim.rows[50:80])
    w._last_flush = 0.0  # due: but an event's flush leaves the kept rows alone
    w.write_event(0.75, "test", "an event")
    assert calls == [50]
    w.flush()
    assert calls == [50, 30]
    w._last_flush = time.monotonic() + 3600
    w.write_rows(steps[80:], swim.t[80:], swim.rows[80:])
    with pytest.raises(RuntimeError, match="the hook's bug"):
        w.close()
    tr = read_trace(tmp_path / "h.mcap")
    assert tr.complete and not (tmp_path / "h.mcap.part").exists()
    assert tr.metadata["run_end"] == {"status": "failed", "error": "writing the trace's rows: RuntimeError: the hook's bug"}
    assert np.array_equal(tr.table("/head/state")["t"], swim.t)  # the signals were written before the hook


@pytest.fixture(scope="module")
def short_trace(tmp_path_factory):
    from robofish_cosim.experiments.single_run.run import run_scenario
    out = tmp_path_factory.mktemp("short")
    run_scenario(SCENARIO_DIR / "calm.toml", out, duration=3.0, plots=False)
    return (out / "trace.mcap").read_bytes()


def _not_a_trace(kind: str, data: bytes) -> tuple[bytes, str]:
    """The bytes of a file that is not a readable trace, and the start of what it is called."""
    if kind == "text":
        return b"t,x\n0,1\n", "not an MCAP file (it begins with b't,x\\n0,1\\n'"
    if kind == "empty":
        return b"", "not an MCAP file (empty)"
    if kind == "random":
        return bytes(np.random.default_rng(5).integers(0, 256, 4096, dtype=np.uint8)), "not an MCAP file (it begins"
    mid = len(data) // 2  # one bit flipped inside a chunk: its checksum fails
    return data[:mid] + bytes([data[mid] ^ 0x10]) + data[mid + 1:], "corrupted MCAP (CRCValidationError"


@pytest.mark.parametrize("kind", ["text", "empty", "random", "corrupted"])
@pytest.mark.parametrize("action", ["info", "csv", "plot"])
def test_a_file_that_is_not_a_readable_trace_is_one_line(tmp_path, capsys, short_trace, kind, action):
    from robofish_cosim.cli import main as cli
    data, expected = _not_a_trace(kind, short_trace)
    f = tmp_path / "trace.mcap"
    f.write_bytes(data)
    argv = ["trace", action, str(f)] + (["--topic", "/joints"] if action == "csv" else []) \
        + (["--out", str(tmp_path / "plots")] if action == "plot" else [])
    assert cli(argv) == 2
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err and "TRUNCATED" not in out and "no topic" not in err
    assert err.startswith(f"robofish trace {action}: {f}: {expected}") and err.count("\n") == 1, err
    assert not (tmp_path / "plots").exists()


def test_a_trace_cut_anywhere_still_reads_up_to_the_cut(tmp_path, short_trace):
    """A killed run's (or a full disk's) trace is cut between or inside records: it reads as
    TRUNCATED up to its last whole record, never as corrupted."""
    whole = read_trace_bytes(tmp_path, short_trace)
    n = len(whole.table("/joints")["t"])
    counts = []
    for cut in (8, 9, 20, 500, len(short_trace) // 3, len(short_trace) // 2, len(short_trace) - 200):
        tr = read_trace_bytes(tmp_path, short_trace[:cut])
        assert not tr.complete and tr.error, cut
        counts.append(len(tr.table("/joints")["t"]) if "/joints" in tr.topics() else 0)
        assert "TRUNCATED" in info(tmp_path / "t.mcap")
    assert counts == sorted(counts) and 0 < counts[-1] <= n


def read_trace_bytes(tmp_path, data: bytes):
    (tmp_path / "t.mcap").write_bytes(data)
    return read_trace(tmp_path / "t.mcap")


def test_a_trace_whose_file_fails_is_cut_back_to_whole_records(recorded, tmp_path, monkeypatch):
    """A full disk in the middle of a chunk (injected): the file is cut back to the chunk
    before, reads gap-free up to there (truncated, not corrupted), and nothing more is
    written, not even by close, which raises the error and leaves the .part."""
    from robofish_cosim.io import mcap_file as trace_mod
    swim, index, _, _, _ = recorded
    steps = np.arange(1, len(swim) + 1)
    limit, real = 60_000, trace_mod._NamedStream.write

    def write(self, data):
        room = limit - self._f.tell()
        if len(data) > room:  # a part of it, then the disk is full
            real(self, bytes(data[:max(room, 0)]))
            self.error = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self._path))
            raise self.error
        return real(self, data)
    monkeypatch.setattr(trace_mod._NamedStream, "write", write)
    w = TraceWriter(tmp_path / "full.mcap", index, flush_seconds=0.0)
    with pytest.raises(OSError, match="No space left on device"):
        for k in range(0, len(swim), 10):
            w.write_rows(steps[k:k + 10], swim.t[k:k + 10], swim.rows[k:k + 10])
    cut = (tmp_path / "full.mcap.part").stat().st_size
    assert cut < limit
    with pytest.raises(OSError, match="No space left on device"):
        w.close("failed", "disk full")
    assert (tmp_path / "full.mcap.part").stat().st_size == cut and not (tmp_path / "full.mcap").exists()
    tr = read_trace(tmp_path / "full.mcap.part")
    t = tr.table("/head/state")["t"]
    assert not tr.complete and len(t) >= 10 and np.array_equal(t, swim.t[:len(t)])
