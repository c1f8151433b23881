"""`robofish console`: one session with a robot (or its emulator) over the console link, its
telemetry logged to an MCAP trace (docs/console_link.md).

The steps run in a fixed order, whatever the order of the flags: ping (the robot's
protocol version, network and limits), the telemetry rate, the CPG parameters, the weight
upload, start, listening for the duration, reading the learned layer, stop.  The trace
(io/trace.py's writer, its conventions: `<path>.part` until closed) has

    /console/joints    the joint commands (CDR signals: theta rad, dtheta rad/s, limit bits, swimming)
    /console/decision  each decision (JSON: estimates, reward, loss, action, parameters, Q values)
    /console/status    each command's reply status (JSON)
    /log               the commands sent and the refusals

on the robot's clock (its tick count times its servo period, from ping).
"""
from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ...errors import InputError
from ...io import console_link as proto
from ...io.channels import Column, EventChannel
from ...outputs import write_bytes
from .link import ConsoleLink, open_port

JOINTS_TOPIC, DECISION_TOPIC, STATUS_TOPIC = "/console/joints", "/console/decision", "/console/status"
JOINT_COLUMNS = [Column("theta", 4, "rad", "joint command, head to tail (servo-limited)"),
                 Column("dtheta", 4, "rad/s", "joint command rate"),
                 Column("limits", 1, "", "RF_LIMIT_* bits: travel (bits 0-3) or speed (bits 4-7) limited"),
                 Column("swimming", 1, "", "1 between start and stop")]
DECISION_CHANNEL = EventChannel(DECISION_TOPIC, "robofish.ConsoleDecision", "A decision of the robot's agent", {
    "t": {"type": "number", "description": "robot time (s)"},
    "decision": {"type": "integer"}, "mean_u_m_s": {"type": "number"}, "v_range_m_s": {"type": "number"},
    "reward": {"type": "number"}, "loss": {"type": "number"}, "updates": {"type": "integer"},
    "greedy_action": {"type": "integer"}, "reverted": {"type": "boolean"}, "learned": {"type": "boolean"},
    "amplitudes_deg": {"type": "array"}, "lags_deg": {"type": "array"}, "q": {"type": "array"}})
STATUS_CHANNEL = EventChannel(STATUS_TOPIC, "robofish.ConsoleStatus", "The robot's reply to a command", {
    "t": {"type": "number", "description": "robot time (s)"}, "command": {"type": "string"},
    "status": {"type": "string"}, "code": {"type": "integer"}, "detail": {"type": "integer"}})


@dataclass
class Plan:
    """What a session does (the verb's flags)."""
    port: str
    baudrate: int = 115200
    timeout: float = 2.0
    log: str | None = None
    telemetry_every: int | None = None
    set_cpg: Sequence[float] | None = None
    load_weights: str | None = None
    start: bool = False
    duration: float = 0.0
    read_layer: str | None = None      # "-": print only
    stop: bool = False


def check_plan(plan: Plan) -> None:
    """Bad flags, one line each, before the port is opened."""
    if not (math.isfinite(plan.duration) and 0 <= plan.duration <= 86400):
        raise InputError(f"--duration {plan.duration}: expected seconds in [0, 86400]")
    if not (math.isfinite(plan.timeout) and 0 < plan.timeout <= 60):
        raise InputError(f"--timeout {plan.timeout}: expected seconds in (0, 60]")
    if plan.telemetry_every is not None and not 0 <= plan.telemetry_every <= proto.MAX_TELEMETRY_EVERY:
        raise InputError(f"--telemetry-every {plan.telemetry_every}: expected ticks in [0, {proto.MAX_TELEMETRY_EVERY}]")
    if plan.set_cpg is not None:
        p = [float(v) for v in plan.set_cpg]
        if len(p) != proto.PARAMS or not all(math.isfinite(v) for v in p):
            raise InputError(f"--set-cpg {' '.join(map(str, plan.set_cpg))}: expected 7 finite numbers "
                             "(4 amplitudes, 3 lags, deg)")
    if plan.log is not None and Path(plan.log).is_dir():
        raise InputError(f"--log {plan.log}: expected the name of the .mcap file to write, but it is a folder")
    if plan.load_weights is not None and not Path(plan.load_weights).is_file():
        raise InputError(f"--load-weights {plan.load_weights}: no such file (expected agent.pt or a layer .npz)")


class TelemetryLog:
    """The session's trace: every frame that arrives, on the robot's clock."""

    def __init__(self, path: str, port: str):
        from ...io.trace import TraceWriter
        self.writer = TraceWriter(path, {}, {"console": {"port": port, "protocol_version": proto.VERSION}},
                                  flush_seconds=0.5)
        self.writer.add_signal_channel(JOINTS_TOPIC, "robofish.ConsoleJoints", "The robot's joint commands",
                                       JOINT_COLUMNS)
        self.writer.add_event_channel(DECISION_CHANNEL)
        self.writer.add_event_channel(STATUS_CHANNEL)
        self.period = 1e-3
        self.t = 0.0
        self.joints = 0

    def frame(self, f: proto.Frame, parsed: dict[str, Any] | None) -> None:
        w = self.writer
        if f.type == proto.INFO:
            self.period = parsed["servo_period_s"]
            self.t = max(self.t, parsed["ticks"] * self.period)
        elif f.type == proto.JOINTS_TLM:
            self.t = parsed["tick"] * self.period
            row = np.array([parsed["theta_rad"] + parsed["dtheta_rad_s"] + [parsed["limits"], float(parsed["swimming"])]])
            w.write_signals(JOINTS_TOPIC, np.array([parsed["tick"]]), np.array([self.t]), row)
            self.joints += 1
        elif f.type == proto.DECISION:
            self.t = parsed["tick"] * self.period
            w.write_message(DECISION_TOPIC, self.t, {k: v for k, v in parsed.items() if k != "tick"})
        elif f.type == proto.STATUS:
            w.write_message(STATUS_TOPIC, self.t, {k: parsed[k] for k in ("command", "status", "code", "detail")})
            if parsed["code"] != proto.OK:
                w.write_log(self.t, "warning", "robot", f"{parsed['command']} refused: {parsed['status']}")

    def bad(self, bad: proto.BadFrame) -> None:
        self.writer.write_log(self.t, "warning", "link", f"{bad.size} bytes that were no frame "
                                                         f"({proto.CODE_NAMES[bad.code]})")

    def note(self, text: str) -> None:
        self.writer.write_log(self.t, "info", "console", text)


def output_layer(path: str, network_id: int, out=print) -> tuple[np.ndarray, np.ndarray, int]:
    """(weights row-major, biases, check value) of the layer in an agent.pt (its output
    layer) or a .npz of `robofish console --read-layer` (w, b, network_id)."""
    p = Path(path)
    if p.suffix == ".npz":
        try:
            with np.load(p) as z:
                w, b, net = np.asarray(z["w"], np.float32).ravel(), np.asarray(z["b"], np.float32), int(z["network_id"])
        except (KeyError, ValueError, OSError) as e:
            raise InputError(f"--load-weights {path}: expected a .npz with w, b and network_id ({e})") from e
    else:
        import torch
        from agents.checkpoint import agent_from, read_checkpoint
        from agents.online import OnlineDQNAgent
        ckpt = read_checkpoint(p)
        with agent_from(p):
            agent = OnlineDQNAgent.from_checkpoint(ckpt)
        from ..export.firmware import network_id as id_of
        layers = [m for m in agent.q.net if isinstance(m, torch.nn.Linear)]
        w = layers[-1].weight.detach().numpy().astype(np.float32).ravel()
        b = layers[-1].bias.detach().numpy().astype(np.float32)
        net = id_of(layers, agent.obs_scale, agent.obs_offset)
    if net != network_id:
        out(f"note: {path} is for network {net:08x}, the robot runs {network_id:08x}: it will refuse the layer")
    return w, b, proto.layer_check(w, b, net)


def run_session(plan: Plan, out=print) -> dict[str, Any]:
    """Run `plan` (module docstring); returns what it saw (info, counts, the layer read)."""
    check_plan(plan)
    port = open_port(plan.port, plan.baudrate)
    log = TelemetryLog(plan.log, plan.port) if plan.log else None
    seen: dict[str, Any] = {"decisions": 0, "joints": 0, "lost": 0}
    last_seq: dict[int, int] = {}

    def on_frame(f, parsed):
        if log:   # first: what was printed is in the trace
            log.frame(f, parsed)
        if f.type in (proto.JOINTS_TLM, proto.DECISION):   # the robot numbers each kind: a gap is a lost frame
            if f.type in last_seq:
                seen["lost"] += (f.seq - last_seq[f.type] - 1) % 0x10000
            last_seq[f.type] = f.seq
        if f.type == proto.DECISION:
            seen["decisions"] += 1
            out(f"decision {parsed['decision']}: u {parsed['mean_u_m_s']:.3f} m/s, reward {parsed['reward']:.3f}, "
                f"action {parsed['greedy_action']}{' (revert)' if parsed['reverted'] else ''}, loss {parsed['loss']:.4g}, "
                f"amplitudes {[round(a, 1) for a in parsed['amplitudes_deg']]} deg")
        elif f.type == proto.JOINTS_TLM:
            seen["joints"] += 1

    link = ConsoleLink(port, plan.timeout, on_frame, log.bad if log else None, name=f"the robot on {plan.port}")
    try:
        link.resync()
        info = seen["info"] = link.info()
        out(f"robot: protocol {info['version']}, network {info['network_id']:08x}, {info['n_actions']} actions x "
            f"{info['features']} features, joints within +-{info['joint_limit_rad']:.4f} rad and "
            f"{info['joint_speed_limit_rad_s']:.3f} rad/s, {'swimming' if info['swimming'] else 'at rest'}")
        steps = []
        if plan.telemetry_every is not None:
            steps.append((f"telemetry every {plan.telemetry_every} ticks",
                          lambda: link.command(proto.SET_TELEMETRY, proto.set_telemetry_payload(plan.telemetry_every))))
        if plan.set_cpg is not None:
            steps.append((f"set CPG {list(plan.set_cpg)} deg",
                          lambda: link.command(proto.SET_CPG, proto.set_cpg_payload(plan.set_cpg[:4], plan.set_cpg[4:]))))
        if plan.load_weights is not None:
            w, b, check = output_layer(plan.load_weights, info["network_id"], out)
            steps.append((f"load the output layer of {plan.load_weights} ({len(w)} weights, {len(b)} biases, "
                          f"check {check:08x})", lambda: link.load_layer(w, b, check)))
        if plan.start:
            steps.append(("start", lambda: link.command(proto.START)))
        for text, step in steps:
            if log:
                log.note(text)
            step()
            out(f"ok: {text}")
        if plan.duration > 0:
            link.listen(plan.duration)
        if plan.read_layer is not None:
            values, total, check = link.read_layer()
            n_w = info["n_actions"] * info["features"]
            w, b = np.float32(values[:n_w]), np.float32(values[n_w:])
            seen["layer"] = (w, b, check)
            if proto.layer_check(w, b, info["network_id"]) != check:
                raise InputError(f"the robot on {plan.port}: the layer read does not match its check value {check:08x}")
            out(f"layer: {total} values, check {check:08x}, |w| <= {np.abs(w).max():.4g}, |b| <= {np.abs(b).max():.4g}")
            if log:
                log.note(f"read the output layer: check {check:08x}")
            if plan.read_layer != "-":
                buf = io.BytesIO()
                np.savez(buf, w=w.reshape(info["n_actions"], info["features"]), b=b, check=np.uint32(check),
                         network_id=np.uint32(info["network_id"]))
                out(f"wrote {write_bytes(plan.read_layer, buf.getvalue())}")
        if plan.stop:
            link.command(proto.STOP)
            out("ok: stop")
        link.listen(0.05)
        seen["bad_frames"] = link.bad_frames
    except BaseException as e:
        if isinstance(e, KeyboardInterrupt) and plan.stop:   # Ctrl-C: the robot still stops, as asked
            try:
                link.command(proto.STOP)
                e.add_note("the robot was sent stop")
            except InputError:
                e.add_note("stop was not acknowledged")
        port.close()
        if log:
            log.writer.close("interrupted" if isinstance(e, KeyboardInterrupt) else "failed", str(e))
        raise
    port.close()
    if log:
        log.writer.close()
        out(f"wrote {plan.log} ({seen['joints']} joint frames, {seen['decisions']} decisions, "
            f"{seen['lost']} telemetry frames lost, {seen['bad_frames']} garbled)")
    return seen
