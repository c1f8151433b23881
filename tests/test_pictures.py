"""What a user sees is what the fish did (issue 22): with servos in the loop, /tf,
/joint_states, `robofish animate`, the run's joint-angle plots and the env's render show
the pike's own joint angles (`pike.joint_angle`), not the N-CPG's command, which has a
channel of its own (/joint_command) and a dashed series in the plots; `[system.record]`
reaches the trace."""
from __future__ import annotations

import io
import math

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoders
from mcap_ros2.decoder import DecoderFactory as Ros2Decoders

from robofish_cosim.cosim.fish import PikeSystem
from robofish_cosim.experiments.single_run.run import run_scenario
from robofish_cosim.figures import run_plots
from robofish_cosim.figures.animate import COMMAND_FALLBACK as ANIMATE_FALLBACK, Motion, drawn_joint_angles
from robofish_cosim.io.scene import COMMAND_FALLBACK, SceneSpec
from robofish_cosim.io.trace import TraceWriter
from robofish_cosim.io.trace_reader import read_trace
from robofish_cosim.io.trace_text import to_csv
from robofish_cosim.cosim.body import BodyGeometry, body_joint_angles
from robofish_cosim.scenario import load_scenario

# the tail servo jams at 0.5 s: from then on joint 4 stays where it was, whatever the command
SERVO_FAULT = """
name = "tail jam"
duration = 2.0
servo = "standard"

[[disturbance]]
type = "servo_fault"
joint = 4
stuck = true
start = 0.5
ramp = 0.05
"""


def ros2_messages(path, topics) -> dict[str, list[tuple[int, object]]]:
    """topic -> [(log_time, message)] decoded by mcap-ros2-support, not by our reader."""
    out: dict[str, list] = {t: [] for t in topics}
    with open(path, "rb") as f:
        for _s, channel, message, msg in make_reader(f, decoder_factories=[Ros2Decoders()]).iter_decoded_messages(
                topics=list(topics), log_time_order=False):
            out[channel.topic].append((message.log_time, msg))
    return out


def log_lines(path) -> list[str]:
    """The messages of the trace's /log (foxglove.Log, protobuf)."""
    with open(path, "rb") as f:
        return [msg.message for _s, _c, _m, msg in make_reader(f, decoder_factories=[ProtobufDecoders()])
                .iter_decoded_messages(topics=["/log"])]


@pytest.fixture(scope="module")
def fault_run(tmp_path_factory):
    """2 s through standard servos with the tail servo stuck from 0.5 s, plots captured."""
    base = tmp_path_factory.mktemp("fault")
    (base / "fault.toml").write_text(SERVO_FAULT)
    captured = {}
    real = run_plots.write_run_plots

    def capture(out_dir, t, sig, *args, **kwargs):
        captured.update(t=t, sig=sig, kwargs=kwargs)
        return real(out_dir, t, sig, *args, **kwargs)
    mp = pytest.MonkeyPatch()
    mp.setattr(run_plots, "write_run_plots", capture)
    try:
        res = run_scenario(base / "fault.toml", base / "out", plots=True)
    finally:
        mp.undo()
    assert res.status == "complete"
    return base / "out" / "trace.mcap", read_trace(base / "out" / "trace.mcap"), captured


def _index_of(times_ns: np.ndarray, log_time: int) -> int:
    return int(np.flatnonzero(times_ns == log_time)[0])


def test_joint_states_and_transforms_are_the_pikes_joints_and_the_command_has_its_channel(fault_run):
    path, tr, _ = fault_run
    pike, command = tr.table("/pike/joints"), tr.table("/joints")
    angle = pike["joint_angle"]
    t_ns = np.rint(pike["t"] * 1e9).astype(np.int64)
    late = pike["t"] > 1.0
    # the fault shows: the tail's joint no longer follows its command (else this test proves nothing)
    assert np.abs(angle[late, 3] - command["theta"][late, 3]).max() > 0.1
    msgs = ros2_messages(path, ["/joint_states", "/joint_command", "/tf"])
    assert len(msgs["/joint_states"]) == len(msgs["/joint_command"]) == 21 and len(msgs["/tf"]) == 41  # t = 0 too
    for log_time, m in msgs["/joint_states"]:
        k = _index_of(t_ns, log_time)
        assert [j.position for j in m.joints] == angle[k].tolist()
        assert [j.velocity for j in m.joints] == pike["joint_speed"][k].tolist()
    for log_time, m in msgs["/joint_command"]:
        k = _index_of(t_ns, log_time)
        assert [j.position for j in m.joints] == command["theta"][k].tolist()
        assert [j.velocity for j in m.joints] == command["dtheta"][k].tolist()
    worst = 0.0
    for log_time, m in msgs["/tf"]:
        k = _index_of(t_ns, log_time)
        by_child = {tf.child_frame_id: tf.rotation for tf in m.transforms}
        drawn = [2 * math.atan2(by_child[f"link{b}"].z, by_child[f"link{b}"].w) for b in range(1, 5)]
        worst = max(worst, float(np.abs(np.array(drawn) - angle[k]).max()))
    assert worst < 1e-14
    assert COMMAND_FALLBACK not in log_lines(path)  # nothing to warn about


def test_animate_and_the_plots_draw_the_pikes_joints_with_the_command_beside_them(fault_run, tmp_path):
    path, tr, captured = fault_run
    angle, command = tr.table("/pike/joints")["joint_angle"], tr.table("/joints")["theta"]
    motion = Motion.of_trace(path)
    assert motion.joint_source == "pike" and np.array_equal(motion.theta, angle)
    theta, source = drawn_joint_angles(tr, 50)
    assert source == "pike" and np.array_equal(theta, angle[:50])
    # the run's own plots: the pike's angles, the command as its own series
    assert np.array_equal(captured["sig"]["theta"], angle) and np.array_equal(captured["sig"]["command"], command)
    assert captured["kwargs"]["theta_label"] == "joint angle"
    # `robofish trace plot`, from the trace
    seen = {}
    real = run_plots.write_run_plots
    notes = []
    try:
        run_plots.write_run_plots = lambda out, t, sig, *a, **k: seen.update(sig=sig) or []
        run_plots.plot_trace(path, tmp_path, note=notes.append)
    finally:
        run_plots.write_run_plots = real
    assert np.array_equal(seen["sig"]["theta"], angle) and np.array_equal(seen["sig"]["command"], command)
    assert notes == []


def test_record_table_values_reach_the_trace(tmp_path):
    """[system.record] pike = ["joint_angle[4]", "u", ...] and a servo output: each value in
    /signals (mcap-ros2-support reads them), equal to the pike's own signals of the same run."""
    sc_file = tmp_path / "record.toml"
    sc_file.write_text('name = "record"\nduration = 0.5\nservo = "standard"\n\n[system.record]\n'
                       'pike = ["joint_angle[4]", "u", "fin_aoa", "load_torque[2]"]\nservo = ["saturated_time[3]"]\n')
    run_scenario(sc_file, tmp_path / "out", plots=False)
    sc = load_scenario(sc_file)
    with PikeSystem(**sc.system_arguments()) as fish:
        swim = fish.run(0.5)
    rows = [m for _, m in ros2_messages(tmp_path / "out" / "trace.mcap", ["/signals"])["/signals"]]
    assert len(rows) == len(swim) + 1  # t = 0 and each step
    got = lambda f: np.array([getattr(m, f) for m in rows[1:]], float)  # noqa: E731
    assert np.array_equal(got("joint_angle")[:, 3], swim.signal("pike.joint_angle[4]"))
    assert np.array_equal(got("u"), swim.signal("pike.u"))
    assert np.array_equal(got("pike_fin_aoa"), swim.signal("pike.fin_aoa"))
    assert np.array_equal(got("pike_load_torque")[:, 1], swim.signal("pike.load_torque[2]"))
    assert np.array_equal(got("servo_saturated_time")[:, 2], swim.signal("servo.saturated_time[3]"))
    tr = read_trace(tmp_path / "out" / "trace.mcap")
    assert {"pike_fin_aoa", "pike_load_torque"} <= set(tr.table("/record/pike"))
    assert tr.units("/signals")["pike_fin_aoa"] == "rad" and tr.units("/signals")["servo_saturated_time"] == "s"
    buf = io.StringIO()  # `robofish trace csv --topic /signals`: a column each, with its unit
    to_csv(tmp_path / "out" / "trace.mcap", "/signals", buf)
    header = buf.getvalue().splitlines()[0].split(",")
    assert {"joint_angle[4] (rad)", "u (m/s)", "pike_fin_aoa (rad)", "pike_load_torque[2] (N.m)",
            "servo_saturated_time[3] (s)"} <= set(header)


def test_record_table_of_the_paper_system_a_lone_index_is_a_field_of_its_own(tmp_path):
    sc_file = tmp_path / "paper.toml"
    sc_file.write_text('name = "paper"\nduration = 0.2\nconfiguration = "paper"\n\n[system.record]\n'
                       'pike = ["load_torque[2]", "fin_lift"]\n')
    run_scenario(sc_file, tmp_path / "out", plots=False)
    tr = read_trace(tmp_path / "out" / "trace.mcap")
    tab = tr.table("/record/pike")
    assert list(tab) == ["t", "pike_load_torque_2", "pike_fin_lift"] and tab["pike_load_torque_2"].shape == (21,)
    # the kinematic pike's joints are its prescribed motion: the body's angles of the N-CPG's command
    joints = tr.table("/joints")
    body = body_joint_angles(joints["theta"], joints["dtheta"], joints["ddtheta"], 0.01)
    assert np.abs(tr.table("/pike/joints")["joint_angle"] - body).max() < 1e-12


def test_a_pike_without_joint_angles_falls_back_to_the_command_and_says_so_once(tmp_path, capsys):
    """A system whose pike records no joint_angle: the scene draws the body at the command
    (as before), the trace's /log says so once, animate and the plots say so."""
    with PikeSystem(0.01) as fish:
        swim = fish.run(0.5)
        body = BodyGeometry.of_system(fish)
        index = {n: i for n, i in fish.master.signal_index.items() if not n.startswith("pike.joint_")}
    path = tmp_path / "t.mcap"
    steps = np.arange(1, len(swim) + 1)
    with TraceWriter(path, index, {"run": {"comm_step": "0.01", "decimation": "1"}},
                     scene=SceneSpec.at_rates(body, 0.01)) as w:
        w.write_rows(steps, swim.t, swim.rows)
    tr = read_trace(path)
    assert "/pike/joints" not in tr.topics()
    assert log_lines(path).count(COMMAND_FALLBACK) == 1
    theta, source = drawn_joint_angles(tr, len(swim))
    assert source == "command"
    assert np.array_equal(theta, body_joint_angles(swim.theta, swim.dtheta, swim.ddtheta, 0.01))
    motion = Motion.of_trace(path)
    assert motion.joint_source == "command" and np.array_equal(motion.theta, theta)
    notes = []
    real = run_plots.write_run_plots
    try:
        run_plots.write_run_plots = lambda out, t, sig, *a, **k: []
        run_plots.plot_trace(path, tmp_path, note=notes.append)
    finally:
        run_plots.write_run_plots = real
    assert notes == [ANIMATE_FALLBACK.format(path=path)]
    from robofish_cosim.cli import main as cli  # the CLI says it, once, before what it wrote
    gif = tmp_path / "fish.gif"
    assert cli(["animate", str(path), "--out", str(gif), "--fps", "5", "--end", "0.2"]) == 0
    assert capsys.readouterr().out.splitlines() == [ANIMATE_FALLBACK.format(path=path), f"wrote {gif}"]


def test_the_env_renders_the_pikes_joints():
    from robofish_cosim.envs import PikeNCPGEnv
    from robofish_cosim.envs.frame import body_frame
    env = PikeNCPGEnv(servo="standard", render_mode="rgb_array", settle_periods=0.5, warmup_periods=0.5)
    try:
        obs, _ = env.reset(seed=0)
        m = env.system.master
        own = np.array([m.value(f"pike.joint_angle[{i}]") for i in range(1, 5)])
        command = np.array([m.value(f"ncpg.theta[{i}]") for i in range(1, 5)])
        assert np.abs(own - command).max() > 1e-3  # the servos lag their command
        assert np.array_equal(env.drawn_joint_angles(), own)
        frame = env.render()
        path = np.concatenate(env._path) if env._path else None
        geometry = BodyGeometry.of_system(env.system)
        x, y, psi = (m.value(f"pike.{v}") for v in ("x", "y", "psi"))
        assert np.array_equal(frame, body_frame(x, y, psi, own, geometry, path, t=m.time, speed=float(obs[7])))
        assert not np.array_equal(frame, body_frame(x, y, psi, command, geometry, path, t=m.time, speed=float(obs[7])))
    finally:
        env.close()


def test_record_groups_name_fields_by_instance_and_index(tmp_path):
    from robofish_cosim.io.channels import TypedField, record_groups
    refs = ("pike.a[1]", "pike.a[2]", "pike.b[2]", "pike.u", "pike.flag", "lp.der(X)", "lp.der__x")
    recorded = [TypedField(r, "Real", "m") for r in refs] + [TypedField("pike.n", "Integer")]
    groups = record_groups(recorded, carried={"pike.u"})
    assert [(g.topic, [(f.name, f.refs, f.unit) for f in g.fields]) for g in groups] == [
        ("/record/pike", [("pike_a", ("pike.a[1]", "pike.a[2]"), "m"), ("pike_b_2", ("pike.b[2]",), "m"),
                          ("pike_flag", ("pike.flag",), "m")]),
        ("/record/lp", [("lp_der_x", ("lp.der(X)",), "m"), ("lp_der_x_2", ("lp.der__x",), "m")])]
    # the names are ROS 2's (mcap-ros2-support refuses others): a trace of them decodes
    path = tmp_path / "names.mcap"
    index = {r: i for i, r in enumerate(refs)}
    with TraceWriter(path, index, recorded=[TypedField(r, "Real", "m") for r in refs]) as w:
        w.write_rows(np.arange(1, 3), np.array([0.01, 0.02]), np.arange(2.0 * len(refs)).reshape(2, -1))
    (_, m), _ = ros2_messages(path, ["/signals"])["/signals"]
    assert (list(m.pike_a), m.pike_b_2, m.lp_der_x, m.lp_der_x_2) == ([0.0, 1.0], 2.0, 5.0, 6.0)
