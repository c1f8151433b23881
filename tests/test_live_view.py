"""The live view (`robofish run --live`, io/live.py): a WebSocket client on loopback speaks the
Foxglove WebSocket protocol to the run's server, subscribes to every channel and gets the
trace's channels (topics, schemas) and its messages (log times, payload bytes); --realtime
paces the swim; bad live flags are refused in one line."""
from __future__ import annotations

import asyncio
import base64
import json
import re
import struct
import sys
import time
from collections import defaultdict

import pytest
from mcap.reader import make_reader

from robofish_cosim.cli import main as cli
from robofish_cosim.errors import InputError
from robofish_cosim.experiments.single_run.run import run_scenario
from robofish_cosim.io import live as live_module
from robofish_cosim.io.live import PACE_SECONDS, LiveView, Pacer
from robofish_cosim.paths import ROOT, SCENARIO_DIR

websockets = pytest.importorskip("websockets")

CALM = str(SCENARIO_DIR / "calm.toml")
SUBPROTOCOL = "foxglove.sdk.v1"  # foxglove-sdk's name of the Foxglove WebSocket protocol (v1)
MESSAGE_DATA, TIME = 1, 2  # the server's binary opcodes: a message, the server's clock
MAX_MESSAGES = 50_000
TIMEOUT = 90.0  # s for the whole exchange: a loaded machine starts the verb slowly


def trace_file(path):
    """The trace's channels (topic -> encoding, schema name, encoding, bytes) and each topic's
    messages in the order written: (log_time, payload)."""
    channels, messages = {}, defaultdict(list)
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            channels[channel.topic] = (channel.message_encoding, schema.name, schema.encoding, bytes(schema.data))
            messages[channel.topic].append((message.log_time, bytes(message.data)))
        for channel in reader.get_summary().channels.values():  # (channels without a message too)
            schema = reader.get_summary().schemas[channel.schema_id]
            channels[channel.topic] = (channel.message_encoding, schema.name, schema.encoding, bytes(schema.data))
    return channels, messages


async def _watch(argv: list[str]):
    """Start `robofish *argv`, connect to the URL it prints, subscribe to every channel it
    advertises and collect the messages until the server closes the connection.
    Returns the advertised channels (topic -> advertisement), the messages as
    (topic, log_time, payload, receive time, the server's clock then), the server's
    capabilities, the verb's status and its stderr."""
    proc = await asyncio.create_subprocess_exec(sys.executable, "-m", "robofish_cosim.cli", *argv, cwd=ROOT,
                                                stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.PIPE)
    loop = asyncio.get_running_loop()
    deadline = loop.time() + TIMEOUT
    advertised, received, err, clock, capabilities = {}, [], b"", None, []
    try:
        while True:
            line = await asyncio.wait_for(proc.stderr.readline(), deadline - loop.time())
            err += line
            assert line, f"the verb ended without a live view: {err.decode()}"
            found = re.match(rb"live view: (ws://127\.0\.0\.1:\d+)$", line.strip())
            if found:
                break
        async with websockets.connect(found.group(1).decode(), subprotocols=[SUBPROTOCOL], max_size=None,
                                      open_timeout=10) as ws:
            assert ws.subprotocol == SUBPROTOCOL
            by_subscription = {}
            while len(received) < MAX_MESSAGES:
                try:
                    frame = await asyncio.wait_for(ws.recv(), deadline - loop.time())
                except websockets.ConnectionClosed:
                    break
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg["op"] == "serverInfo":
                        capabilities = msg["capabilities"]
                    if msg["op"] == "advertise":
                        subscriptions = []
                        for ch in msg["channels"]:
                            advertised[ch["topic"]] = ch
                            by_subscription[len(by_subscription) + 1] = ch["topic"]
                            subscriptions.append({"id": len(by_subscription), "channelId": ch["id"]})
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
                    refused = re.match(r"Unknown channel ID: (\d+)$", msg.get("message", ""))
                    if msg["op"] == "status" and refused:
                        # foxglove-sdk sends an advertisement before it takes a subscription to it
                        # (connected_client.rs, advertise_channels): a client as quick as this one asks again
                        await asyncio.sleep(0.05)
                        channel = int(refused.group(1))
                        topic = next(t for t, ch in advertised.items() if ch["id"] == channel)
                        subscription = next(k for k, t in by_subscription.items() if t == topic)
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": subscription, "channelId": channel}]}))
                elif frame[0] == MESSAGE_DATA:
                    subscription, log_time = struct.unpack_from("<IQ", frame, 1)
                    received.append((by_subscription[subscription], log_time, bytes(frame[13:]), time.monotonic(),
                                     clock))
                elif frame[0] == TIME:
                    (now,) = struct.unpack_from("<Q", frame, 1)
                    assert clock is None or now >= clock, (clock, now)  # the clock never goes back in one run
                    clock = now
        status = await asyncio.wait_for(proc.wait(), deadline - loop.time())
        err += await proc.stderr.read()
    finally:
        if proc.returncode is None:
            proc.kill()
            await proc.wait()
    return advertised, received, capabilities, status, err.decode()


def _schema_bytes(ch: dict) -> bytes:
    """An advertised schema as the MCAP file has it: binary ones (protobuf) come base64-encoded."""
    return base64.b64decode(ch["schema"]) if ch.get("schemaEncoding") == "protobuf" else ch["schema"].encode()


@pytest.fixture(scope="module")
def watched(tmp_path_factory):
    out = tmp_path_factory.mktemp("live") / "out"
    argv = ["run", CALM, "--out", str(out), "--duration", "3", "--quiet", "--live", "--live-port", "0",
            "--realtime", "1", "--live-hold", "1"]
    advertised, received, capabilities, status, err = asyncio.run(_watch(argv))
    assert status == 0, err
    assert "time" in capabilities
    return out, advertised, received


def test_the_live_channels_are_the_traces(watched):
    out, advertised, _ = watched
    channels, _ = trace_file(out / "trace.mcap")
    assert set(advertised) == set(channels)
    for topic, ch in advertised.items():
        encoding, schema_name, schema_encoding, data = channels[topic]
        assert (ch["encoding"], ch["schemaName"], ch.get("schemaEncoding")) == (encoding, schema_name,
                                                                                schema_encoding), topic
        assert _schema_bytes(ch) == data, topic
    layout = (ROOT / "docs" / "foxglove_layout.json").read_text()  # the shipped layout's topics are all served
    assert set(re.findall(r'"(/[a-z_/]+)', layout)) <= set(advertised)


def test_the_live_messages_are_the_traces(watched):
    out, _, received = watched
    _, messages = trace_file(out / "trace.mcap")
    live = defaultdict(list)
    for topic, log_time, payload, _, _ in received:
        live[topic].append((log_time, payload))
    assert {"/signals", "/tf", "/joint_states", "/scene/body", "/metrics/point"} <= set(live)
    assert len(live["/signals"]) > 100  # most of 3 s at 100 Hz: the client joined early
    for topic, got in live.items():
        written = messages[topic]
        start = written.index(got[0])  # the client may have joined late: from its first message on
        assert written[start:start + len(got)] == got, topic
    assert live["/log"][-1][1] == messages["/log"][-1][1]  # (the hold: the end of the run reached the view)
    assert b"run complete" in live["/log"][-1][1]


def test_the_server_clock_is_the_simulated_time(watched):
    """A viewer stamps what it receives with the server's clock: it is set to a row's time
    before the row's messages go out (so a plot counts simulated seconds), and they reach
    the client within the writer's hand-over interval of it (0.1 s of wall time at
    --realtime 1; the clock and the data travel in separate queues of foxglove-sdk, so the
    first rows can overtake the first clock: a row without one is within the same 0.5 s
    of the start, as a clock behind a row is within 0.5 s of it)."""
    _, _, received = watched
    signals = [(log_time, clock) for topic, log_time, _, _, clock in received if topic == "/signals"]
    off = [(log_time, clock) for log_time, clock in signals
           if (log_time - signals[0][0] > 0.5e9 if clock is None else abs(clock - log_time) > 0.5e9)]
    assert not off, off[:5]
    assert sum(clock is not None and clock >= log_time for log_time, clock in signals) > 0.9 * len(signals)


def test_realtime_paces_the_swim_to_the_wall_clock(watched):
    _, _, received = watched
    signals = [(log_time, at) for topic, log_time, _, at, _ in received if topic == "/signals"]
    simulated = (signals[-1][0] - signals[0][0]) / 1e9
    wall = signals[-1][1] - signals[0][1]
    assert simulated > 2.0
    assert 0.2 < simulated / wall < 1.5  # --realtime 1; unpaced it swims several times faster


def _fake_time():
    """A clock and a sleep that advances it, recording each sleep."""
    now, slept = [100.0], []

    def sleep(dt):
        slept.append(dt)
        now[0] += dt
    return now, slept, (lambda: now[0]), sleep


def test_the_pacer_sleeps_until_the_simulated_time_is_due():
    now, slept, clock, sleep = _fake_time()
    pacer = Pacer(2.0, clock=clock, sleep=sleep)
    pacer.start(0.0)
    now[0] = 100.1
    pacer.wait(1.0)  # due at 100.5
    assert sum(slept) == pytest.approx(0.4) and max(slept) <= live_module.SLEEP_SLICE
    assert now[0] == pytest.approx(100.5)
    del slept[:]
    now[0] = 105.0  # a slow stretch: 4 s behind
    pacer.wait(2.0)
    pacer.wait(3.0)
    assert slept == []  # no sleep, and no burst afterwards to catch up: at most MAX_LAG behind
    pacer.wait(4.0)
    assert sum(slept) == pytest.approx(live_module.MAX_LAG)


def test_a_long_wait_is_slept_in_slices_and_stops_on_request():
    now, slept, clock, sleep = _fake_time()
    pacer = Pacer(0.001, clock=clock, sleep=sleep)  # a simulated ms per wall-clock second
    pacer.start(0.0)
    pacer.wait(0.05, stop=lambda: len(slept) >= 3)  # due 50 s later: a Ctrl-C after three slices
    assert slept == [pytest.approx(live_module.SLEEP_SLICE)] * 3


def test_a_paced_live_run_writes_the_trace_of_an_unpaced_one(tmp_path, monkeypatch):
    """Stepping in pieces for the pacing changes no message (the live view adds only the scene's
    repeats, once a simulated second); the waits come every PACE_SECONDS."""
    waits = []
    monkeypatch.setattr(Pacer, "wait", lambda self, t, stop: waits.append(t))
    run_scenario(CALM, tmp_path / "plain", duration=1.0, plots=False)
    with LiveView(port=0, realtime=1.0, stderr=sys.stderr) as live:
        run_scenario(CALM, tmp_path / "live", duration=1.0, plots=False, live=live)
    plain_channels, plain = trace_file(tmp_path / "plain" / "trace.mcap")
    live_channels, paced = trace_file(tmp_path / "live" / "trace.mcap")
    assert plain_channels == live_channels
    repeated = ("/scene/body", "/scene/current")
    assert {t: m for t, m in plain.items() if t not in repeated} == {t: m for t, m in paced.items() if t not in repeated}
    for topic in repeated:
        assert [m for m in paced[topic] if m in plain[topic]] == plain[topic]
        assert [t for t, payload in paced[topic] if (t, payload) not in plain[topic]] == [1_000_000_000]
    assert len(waits) > 10
    assert all(b - a == pytest.approx(PACE_SECONDS, abs=0.011) for a, b in zip(waits, waits[1:])
               if b - a < 2 * PACE_SECONDS)  # (a period's end is not waited for: the next piece's is)
    assert waits == sorted(waits) and waits[-1] <= 1.0


def test_live_without_a_trace_file(tmp_path, capsys):
    assert cli(["run", CALM, "--out", str(tmp_path / "o"), "--duration", "0.5", "--quiet", "--no-trace",
                "--live", "--live-port", "0"]) == 0
    assert not (tmp_path / "o" / "trace.mcap").exists()
    assert re.search(r"^live view: ws://127\.0\.0\.1:\d+$", capsys.readouterr().err, re.M)
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["status"] == "complete"


@pytest.mark.parametrize("flags, expected", [
    (["--live", "--realtime", "0"], "--realtime 0.0: expected a factor of simulated to wall-clock time in"),
    (["--live", "--realtime", "nan"], "--realtime nan: expected a factor"),
    (["--live", "--realtime", "1e9"], "--realtime 1000000000.0: expected a factor"),
    (["--live", "--live-hold", "-1"], "--live-hold -1.0: expected seconds in [0, 3600]"),
    (["--live", "--live-port", "70000"], "--live-port 70000: expected a TCP port in [0, 65535]"),
    (["--live", "--live-port", "x"], "argument --live-port: invalid int value: 'x'"),
    (["--realtime", "2"], "--realtime: only with --live"),
    (["--live-port", "0"], "--live-port: only with --live"),
])
def test_bad_live_flags_are_one_line(tmp_path, capsys, flags, expected):
    out = tmp_path / "o"
    try:
        status = cli(["run", CALM, "--out", str(out), "--quiet", *flags])
    except SystemExit as e:  # (argparse's refusals)
        status = e.code
    assert status == 2
    captured = capsys.readouterr()
    assert "Traceback" not in captured.out + captured.err
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], captured.err
    assert not out.exists()


def test_a_taken_port_is_one_line(capsys):
    with LiveView(port=0, stderr=sys.stderr) as first:
        port = first.server.port
        with pytest.raises(InputError, match=rf"--live-port {port}: cannot listen there"):
            LiveView(port=port)


def test_another_host_than_loopback_is_said_on_stderr(monkeypatch, capsys):
    """(foxglove-sdk's server faked: the test binds nothing but loopback.)"""
    asked = {}

    class Server:
        port = 9000

        def stop(self):
            asked["stopped"] = True
    monkeypatch.setattr(live_module.foxglove, "start_server", lambda **kw: asked.update(kw) or Server())
    with LiveView(host="192.0.2.7", port=9000):
        pass
    err = capsys.readouterr().err.splitlines()
    assert err[0] == "live view: ws://192.0.2.7:9000"
    assert "listening on 192.0.2.7, not only on this machine" in err[1]
    assert asked["host"] == "192.0.2.7" and asked["stopped"]
    with LiveView(port=9000):
        pass
    assert capsys.readouterr().err.splitlines() == ["live view: ws://127.0.0.1:9000"]
    assert asked["host"] == "127.0.0.1"
