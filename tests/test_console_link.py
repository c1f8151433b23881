"""The console link (issue 27 items 3 and 5, docs/console_link.md): the firmware's side
(firmware/rf_link.c, compiled on the host and driven through ctypes) against the console's
(robofish_cosim/io/console_link.py): the same bytes, round trips, every bad input refused
with its status and no joint moved, random streams survived and resynchronised (also
under ASan + UBSan), and `robofish console` over a pty to the host-built emulator, its
telemetry read back from the MCAP trace."""
from __future__ import annotations

import ctypes
import os
import signal
import struct
import subprocess
import sys
import tty
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

pytest.importorskip("cobs", reason="the console extra is not installed: pip install -e '.[console]'")
pytest.importorskip("serial", reason="the console extra is not installed: pip install -e '.[console]'")

from firmware_lib import ARM_CC, ARM_FLAGS, FW_SOURCES, HOST_FLAGS, Firmware, agent_define, arm_run, export_once
from fmu_harness import ENV as SANITIZER_ENV, SANITIZERS
from robofish_cosim.io import console_link as L
from robofish_cosim.io.trace_reader import read_trace
from test_firmware import AGENT
from test_firmware_arm import needs_toolchain

ROOT = Path(__file__).resolve().parent.parent
F = ctypes.c_float
WIRE = 264  # >= RF_LINK_MAX_WIRE (262)


@pytest.fixture(scope="module")
def firmware_dir(tmp_path_factory) -> Path:
    return export_once(tmp_path_factory, "console_fw")


@pytest.fixture(scope="module")
def link_lib(firmware_dir) -> Path:
    out = firmware_dir / "librf_link.so"
    r = subprocess.run(["gcc", *HOST_FLAGS, *(str(firmware_dir / s) for s in (*FW_SOURCES, "rf_link.c")),
                        "-o", str(out), "-lm"], capture_output=True, text=True)
    assert r.returncode == 0 and not r.stderr.strip(), r.stderr
    return out


class Robot(Firmware):
    """An RfController and its RfLink in ctypes buffers."""

    def __init__(self, lib_path: Path):
        super().__init__(lib_path)
        lib = self.lib
        lib.rf_link_size.restype = ctypes.c_size_t
        lib.rf_link_receive.restype = lib.rf_link_tick.restype = lib.rf_link_write_frame.restype = ctypes.c_size_t
        lib.rf_link_decide.restype = ctypes.c_size_t
        lib.rf_link_receive.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_uint8, ctypes.c_void_p, ctypes.c_size_t]
        lib.rf_link_tick.argtypes = [ctypes.c_void_p] * 6 + [ctypes.c_size_t]
        lib.rf_link_decide.argtypes = [ctypes.c_void_p, ctypes.c_void_p, F, F] + [ctypes.c_void_p] * 3 + [ctypes.c_size_t]
        lib.rf_link_write_frame.argtypes = [ctypes.c_uint8, ctypes.c_uint16, ctypes.c_char_p, ctypes.c_size_t,
                                            ctypes.c_void_p, ctypes.c_size_t]
        self.link = ctypes.create_string_buffer(lib.rf_link_size())
        lib.rf_link_init(self.link)
        self.out = ctypes.create_string_buffer(WIRE)
        assert lib.rf_init_at_rest(self.buf, None, None) == 0

    def feed(self, data: bytes) -> list:
        """The bytes fed one by one; the frames the robot sent back, decoded."""
        replies = bytearray()
        for b in data:
            n = self.lib.rf_link_receive(self.link, self.buf, b, self.out, WIRE)
            replies += self.out.raw[:n]
        return L.FrameDecoder().feed(bytes(replies))

    def ask(self, type_: int, payload: bytes = b"", seq: int = 1) -> dict:
        (reply,) = self.feed(L.encode_frame(type_, seq, payload))
        assert isinstance(reply, L.Frame) and reply.seq == seq
        return L.PARSERS[reply.type](reply)

    def link_tick(self) -> tuple[np.ndarray, list]:
        theta, dtheta, status = (F * 4)(), (F * 4)(), ctypes.c_int(-1)
        n = self.lib.rf_link_tick(self.link, self.buf, theta, dtheta, ctypes.byref(status), self.out, WIRE)
        assert status.value == 0
        return np.array(theta, np.float64), L.FrameDecoder().feed(self.out.raw[:n])

    def decide(self, u: float, v: float) -> list:
        status = ctypes.c_int(-1)
        n = self.lib.rf_link_decide(self.link, self.buf, u, v, None, ctypes.byref(status), self.out, WIRE)
        assert status.value in (0, 3)
        return L.FrameDecoder().feed(self.out.raw[:n])

    def controller_bytes(self) -> bytes:
        return self.buf.raw


@pytest.fixture
def robot(link_lib) -> Robot:
    return Robot(link_lib)


def layer_of(robot: Robot):
    w, b, check = robot.saved_head()
    return w.ravel(), b, check


# ---------------------------------------------------------------- framing


@pytest.mark.parametrize("payload", [b"", b"\0", b"\x01" * 247, bytes(range(256))[:248], b"\0" * 248,
                                     b"\x07" * 248, bytes([0] + [5] * 244 + [0] * 3)])
def test_the_robot_and_the_console_write_the_same_bytes(robot, payload):
    out = ctypes.create_string_buffer(WIRE)
    n = robot.lib.rf_link_write_frame(0x83, 0xBEEF, payload, len(payload), out, WIRE)
    assert out.raw[:n] == L.encode_frame(0x83, 0xBEEF, payload)
    assert n <= 262 and out.raw[0] == 0 and out.raw[n - 1] == 0 and b"\0" not in out.raw[1:n - 1]
    (f,) = L.FrameDecoder().feed(out.raw[:n])
    assert (f.type, f.seq, f.payload) == (0x83, 0xBEEF, payload)
    raw = L.HEADER.pack(1, 0x83, 0xBEEF, len(payload)) + payload   # the CRC: zlib's of header + payload
    assert _unstuffed(out.raw[1:n - 1]) == raw + struct.pack("<I", zlib.crc32(raw))
    assert robot.lib.rf_link_write_frame(0x83, 0, payload + b"x" * 249, 249, out, WIRE) == 0  # too long: nothing


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(payload=st.binary(max_size=248).map(lambda b: b.replace(b"\0", b"\x01") if len(b) % 5 else b),
       type_=st.integers(0, 255), seq=st.integers(0, 0xFFFF))
def test_any_frame_is_written_alike_by_both_sides(robot, payload, type_, seq):
    """Mostly zero-free payloads: COBS's full 254-byte blocks, at the end of a frame too."""
    out = ctypes.create_string_buffer(WIRE)
    n = robot.lib.rf_link_write_frame(type_, seq, payload, len(payload), out, WIRE)
    assert out.raw[:n] == L.encode_frame(type_, seq, payload)


def test_the_crc_is_zlibs_crc32(robot):
    """CRC-32/ISO-HDLC: its check value, and zlib's on random data, chained as zlib chains."""
    robot.lib.rf_crc32.restype = ctypes.c_uint32
    robot.lib.rf_crc32.argtypes = [ctypes.c_uint32, ctypes.c_char_p, ctypes.c_size_t]
    assert robot.lib.rf_crc32(0, b"123456789", 9) == zlib.crc32(b"123456789") == 0xCBF43926
    data = np.random.default_rng(0).integers(0, 256, 1000, dtype=np.uint8).tobytes()
    assert robot.lib.rf_crc32(robot.lib.rf_crc32(0, data[:333], 333), data[333:], 667) == zlib.crc32(data)
    assert robot.lib.rf_crc32(0x1234, None, 5) == 0x1234


def _unstuffed(encoded: bytes) -> bytes:
    from cobs import cobs
    return cobs.decode(encoded)


def test_ping_tells_the_version_the_network_and_the_limits(robot, firmware_dir):
    info = robot.ask(L.PING)
    assert info["version"] == L.VERSION == 1 and not info["swimming"]
    assert info["network_id"] == int(agent_define(firmware_dir, "RF_NETWORK_ID"))
    assert (info["n_actions"], info["features"]) == (15, 64)
    assert info["joint_limit_rad"] == pytest.approx(np.pi / 2, abs=1e-6)
    assert info["joint_speed_limit_rad_s"] == pytest.approx(agent_define(firmware_dir, "RF_JOINT_SPEED_LIMIT_RAD_S"))
    assert info["servo_period_s"] == pytest.approx(1e-3) and info["telemetry_every"] == 20


def test_round_trips_start_set_cpg_decide_load_and_read_the_layer(robot):
    params = [10.0, 15.0, 20.0, 25.0, 30.0, 15.0, 15.0]
    assert robot.ask(L.SET_CPG, L.set_cpg_payload(params[:4], params[4:]))["status"] == "ok"
    assert robot.parameters() == (params[:4], params[4:])
    rest = np.array([robot.link_tick()[0] for _ in range(2000)])
    assert np.abs(rest).max() < 1e-6               # at rest until start: the tail straight and still
    assert robot.ask(L.START)["status"] == "ok" and robot.ask(L.PING)["swimming"]
    swim = np.array([robot.link_tick()[0] for _ in range(10000)])
    assert np.ptp(swim[:100], axis=0).max() < 1e-2    # the swing grows in from rest (the N-CPG's ramp) ...
    assert np.ptp(swim[-1000:, 3]) > np.radians(20)   # ... to the tail's full swing after 10 s
    (d,) = robot.decide(0.2, 0.05)
    dec = L.parse_decision(d)
    assert dec["mean_u_m_s"] == pytest.approx(0.2) and dec["reward"] == pytest.approx(200 * 0.04 - 100 * 0.05, rel=1e-5)
    assert dec["decision"] == 1 and len(dec["q"]) == 15 and dec["greedy_action"] == int(np.argmax(dec["q"]))
    assert dec["amplitudes_deg"] + dec["lags_deg"] == [*robot.parameters()[0], *robot.parameters()[1]]
    # read the layer in chunks: the controller's own, with its check value
    values, check = [], None
    while len(values) < 975:
        data = robot.ask(L.READ_LAYER, L.read_layer_payload(len(values), 60))
        values += data["values"]
        check = data["check"]
    w, b, crc = layer_of(robot)
    assert np.array_equal(np.float32(values), np.concatenate([w, b])) and check == crc
    # upload another layer: begin, chunks, commit; the controller then has it, bit for bit
    new = np.float32(values) * np.float32(0.5) + np.float32(0.01)
    net = int(robot.ask(L.PING)["network_id"])
    assert robot.ask(L.LOAD_BEGIN, L.load_begin_payload(960, 15))["status"] == "ok"
    for off in range(0, 975, 60):
        assert robot.ask(L.LOAD_CHUNK, L.load_chunk_payload(off, new[off:off + 60]))["status"] == "ok"
    assert robot.ask(L.LOAD_COMMIT, L.load_commit_payload(L.layer_check(new[:960], new[960:], net)))["status"] == "ok"
    w2, b2, crc2 = layer_of(robot)
    assert np.array_equal(np.concatenate([w2, b2]), new) and crc2 == L.layer_check(w2, b2, net)
    # stop: the joints come back to straight; no decision while at rest
    assert robot.ask(L.STOP)["status"] == "ok"
    rest = np.array([robot.link_tick()[0] for _ in range(10000)])
    assert np.abs(rest[-1]).max() < 1e-3 and robot.decide(0.2, 0.05) == []


def test_telemetry_carries_the_joint_commands_at_the_rate_asked(robot):
    assert robot.ask(L.SET_TELEMETRY, L.set_telemetry_payload(5))["status"] == "ok"
    robot.ask(L.START)
    frames = []
    for k in range(1, 51):
        theta, got = robot.link_tick()
        if got:
            (f,) = got
            j = L.parse_joints(f)
            assert j["tick"] == k and np.array_equal(np.float32(j["theta_rad"]), np.float32(theta)) and j["swimming"]
            frames.append(j)
    assert len(frames) == 10


# ---------------------------------------------------------------- item 5: bad input refused, nothing moves

GOOD_CPG = L.set_cpg_payload([20, 20, 30, 40], [30, 15, 15])


def _frame_with(type_=L.SET_CPG, payload=GOOD_CPG, version=1, length=None, crc_delta=0) -> bytes:
    from cobs import cobs
    raw = L.HEADER.pack(version, type_, 9, len(payload) if length is None else length) + payload
    return b"\0" + cobs.encode(raw + struct.pack("<I", (zlib.crc32(raw) + crc_delta) & 0xFFFFFFFF)) + b"\0"


def _begin():
    return L.encode_frame(L.LOAD_BEGIN, 3, L.load_begin_payload(960, 15))


U = L.UNKNOWN_SEQ
BAD_INPUTS = {   # name: (the frame, frames accepted before it, its status code, the sequence the status names)
    "bad CRC": (_frame_with(crc_delta=1), [], L.BAD_CRC, U),
    "a flipped payload bit": (_frame_with()[:9] + bytes([_frame_with()[9] ^ 0x04]) + _frame_with()[10:], [], L.BAD_CRC, U),
    # a torn frame ends at the next frame's leading 0x00
    "a frame torn in its header": (_frame_with()[:8] + b"\0", [], L.BAD_LENGTH, U),
    "a frame torn in its payload": (_frame_with()[:20] + b"\0", [], L.BAD_CRC, U),
    "a torn frame, then noise": (_frame_with()[:20] + b"\x13\x37\0", [], L.BAD_CRC, U),
    "broken COBS": (b"\0\x09\x01\x01\0", [], L.BAD_CRC, U),
    "a frame longer than any": (b"\0" + b"\x11" * 400 + b"\0", [], L.BAD_LENGTH, U),
    "a frame that decodes too long": (b"\0" + b"\x01" * 260 + b"\0", [], L.BAD_LENGTH, U),   # 259 zero bytes
    "an unknown command": (_frame_with(type_=0x42, payload=b""), [], L.UNKNOWN_COMMAND, 9),
    "a telemetry type sent to the robot": (_frame_with(type_=L.JOINTS_TLM, payload=b""), [], L.UNKNOWN_COMMAND, 9),
    "a wrong version": (_frame_with(version=2), [], L.WRONG_VERSION, 9),
    "a length field that lies": (_frame_with(length=20), [], L.BAD_LENGTH, 9),
    "set_cpg of 6 values": (_frame_with(payload=GOOD_CPG[:24]), [], L.BAD_LENGTH, 9),
    "start with a payload": (_frame_with(type_=L.START, payload=b"\1"), [], L.BAD_LENGTH, 9),
    "an amplitude of 61 deg": (_frame_with(payload=L.set_cpg_payload([20, 20, 30, 61], [30, 15, 15])), [],
                               L.OUT_OF_RANGE, 9),
    "a negative lag": (_frame_with(payload=L.set_cpg_payload([20, 20, 30, 40], [30, -1, 15])), [], L.OUT_OF_RANGE, 9),
    "a NaN amplitude": (_frame_with(payload=L.set_cpg_payload([20, float("nan"), 30, 40], [30, 15, 15])), [],
                        L.OUT_OF_RANGE, 9),
    "amplitudes decreasing to the tail": (_frame_with(payload=L.set_cpg_payload([20, 30, 25, 40], [30, 15, 15])), [],
                                          L.OUT_OF_RANGE, 9),
    "telemetry every 60001 ticks": (_frame_with(type_=L.SET_TELEMETRY, payload=struct.pack("<H", 60001)), [],
                                    L.OUT_OF_RANGE, 9),
    "a layer of 15 x 32": (_frame_with(type_=L.LOAD_BEGIN, payload=L.load_begin_payload(480, 15)), [], L.BAD_SHAPE, 9),
    "a layer of 14 biases": (_frame_with(type_=L.LOAD_BEGIN, payload=L.load_begin_payload(960, 14)), [],
                             L.BAD_SHAPE, 9),
    "a chunk past the layer's end": (_frame_with(type_=L.LOAD_CHUNK, payload=L.load_chunk_payload(970, [0.0] * 6)),
                                     [_begin()], L.BAD_SHAPE, 9),
    "a chunk without a begin": (_frame_with(type_=L.LOAD_CHUNK, payload=L.load_chunk_payload(0, [0.0] * 6)), [],
                                L.NOT_READY, 9),
    "a chunk out of order": (_frame_with(type_=L.LOAD_CHUNK, payload=L.load_chunk_payload(60, [0.0] * 6)), [_begin()],
                             L.NOT_READY, 9),
    "a chunk with inf": (_frame_with(type_=L.LOAD_CHUNK, payload=L.load_chunk_payload(0, [0.0, float("inf")])),
                         [_begin()], L.OUT_OF_RANGE, 9),
    "a commit before all values": (_frame_with(type_=L.LOAD_COMMIT, payload=struct.pack("<I", 0)),
                                   [_begin(), L.encode_frame(L.LOAD_CHUNK, 4, L.load_chunk_payload(0, [0.0] * 60))],
                                   L.NOT_READY, 9),
}


def _full_upload(values, check_delta=0, net=0) -> tuple[list[bytes], bytes]:
    """The frames of an upload of `values` and its commit, whose check value is off by check_delta."""
    frames = [_begin()] + [L.encode_frame(L.LOAD_CHUNK, 5, L.load_chunk_payload(o, values[o:o + 60]))
                           for o in range(0, 975, 60)]
    return frames, _frame_with(type_=L.LOAD_COMMIT, payload=struct.pack(
        "<I", (L.layer_check(values[:960], values[960:], net) + check_delta) & 0xFFFFFFFF))


@pytest.mark.parametrize("name", list(BAD_INPUTS) + ["a layer with a wrong check value", "a layer of another network"])
def test_bad_input_is_refused_with_its_status_and_no_joint_moves(link_lib, name):
    robot, twin = Robot(link_lib), Robot(link_lib)
    for r in (robot, twin):
        r.ask(L.START)
        for _ in range(300):
            r.link_tick()
    net = int(robot.ask(L.PING)["network_id"])
    twin.ask(L.PING)
    if name in BAD_INPUTS:
        frame, before, code, seq = BAD_INPUTS[name]
    else:
        values = np.float32(np.concatenate(layer_of(robot)[:2])) + np.float32(0.25)
        before, frame = _full_upload(values, *((1, net) if "check" in name else (0, net ^ 1)))
        code, seq = L.BAD_CHECK_VALUE, 9
    for f in before:
        (reply,) = robot.feed(f)
        assert L.parse_status(reply)["code"] == L.OK
    layer_before, controller_before = layer_of(robot), robot.controller_bytes()
    replies = robot.feed(frame)
    statuses = [L.parse_status(f) for f in replies]
    assert [s["code"] for s in statuses] == [code], statuses
    assert statuses[0]["command_seq"] == seq and (statuses[0]["command_type"] == L.UNKNOWN_TYPE) == (seq == U)
    # nothing of the controller changed: parameters, command, oscillators, layer, learner
    assert robot.controller_bytes() == controller_before
    assert all(np.array_equal(a, b) for a, b in zip(layer_of(robot), layer_before))
    # the joints go on exactly as the twin's, which never saw the frame
    for _ in range(500):
        assert np.array_equal(robot.link_tick()[0], twin.link_tick()[0])
    # and the link took the next good frame
    assert robot.ask(L.PING, seq=77)["version"] == 1


def test_joint_commands_stay_within_the_servo_travel_and_speed_whatever_the_link_says(robot, firmware_dir):
    travel = agent_define(firmware_dir, "RF_JOINT_LIMIT_RAD")
    step = agent_define(firmware_dir, "RF_JOINT_STEP_MAX_RAD")
    rng = np.random.default_rng(5)
    # a fast gait commanded beside the link (the link keeps the frequency it finds): 3 Hz
    assert robot.command([30, 30, 30, 30], [20, 20, 20], 3.0) == 0
    prev = robot.link_tick()[0]
    limited = 0
    for k in range(40):   # random valid and invalid commands, start and stop, 40 x 250 ticks
        a = np.sort(rng.choice([0, 30, 60, 61], 4)).tolist()
        robot.feed(L.encode_frame(L.SET_CPG, k, L.set_cpg_payload(a, rng.choice([0, 20, 60], 3).tolist())))
        robot.feed(L.encode_frame(rng.choice([L.START, L.STOP], p=[0.7, 0.3]), k))
        for _ in range(250):
            theta = robot.link_tick()[0]
            assert np.all(np.abs(theta) <= travel)
            assert np.all(np.abs(theta - prev) <= step * (1 + 1e-4))
            limited += int(np.any(np.abs(theta - prev) >= step * (1 - 1e-4)))
            prev = theta
    assert limited > 0   # the speed limit did act: a command asked for more than the servo can


# ---------------------------------------------------------------- random streams


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(noise=st.binary(max_size=600))
def test_random_bytes_never_crash_and_the_next_good_frame_is_taken(robot, noise):
    before = robot.controller_bytes()
    replies = robot.feed(noise + L.encode_frame(L.PING, 4242))   # (the ping's leading 0x00 ends the noise)
    *refusals, info = replies
    assert all(isinstance(f, L.Frame) and f.type == L.STATUS and L.parse_status(f)["code"] != L.OK for f in refusals)
    assert len(refusals) <= noise.count(0) + 1
    assert robot.controller_bytes() == before                       # noise changed nothing
    assert (info.type, info.seq) == (L.INFO, 4242)                  # resynchronised on the next frame
    L.FrameDecoder().feed(noise)                                    # the console's decoder never raises either


@settings(max_examples=200, deadline=None)
@given(chunks=st.lists(st.binary(max_size=80), max_size=12))
def test_the_console_decoder_takes_any_bytes_in_any_pieces(chunks):
    good = L.encode_frame(L.PING, 11)
    d = L.FrameDecoder()
    for c in chunks:
        for f in d.feed(c):
            assert isinstance(f, (L.Frame, L.BadFrame))
    assert [f for f in d.feed(good) if isinstance(f, L.Frame)] == [L.Frame(L.PING, 11, b"")]


def test_random_streams_under_asan_and_ubsan(firmware_dir, tmp_path):
    """tests/c/console_feed.c with the link, the controller and the sanitizers: 300 noisy
    streams, each followed by a good ping; every ping answered, no joint out of bounds."""
    exe = tmp_path / "console_feed"
    r = subprocess.run(["gcc", "-std=c99", "-O1", "-g", "-Wall", "-Wextra", "-Werror", "-DNCPG_FLOAT=1", *SANITIZERS,
                        f"-I{firmware_dir}", str(ROOT / "tests" / "c" / "console_feed.c"),
                        *(str(firmware_dir / s) for s in (*FW_SOURCES, "rf_link.c")), "-o", str(exe), "-lm"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    rng = np.random.default_rng(3)
    stream = bytearray(L.encode_frame(L.START, 1))
    for k in range(300):
        noise = rng.integers(0, 256, int(rng.integers(0, 700)), dtype=np.uint8).tobytes()
        if k % 3 == 0:   # a good frame torn somewhere, then noise
            f = L.encode_frame(L.SET_CPG, k, L.set_cpg_payload([10, 20, 30, 40], [20, 20, 20]))
            noise = f[:int(rng.integers(1, len(f)))] + noise
        stream += noise + L.encode_frame(L.PING, 1000 + k)
    r = subprocess.run([str(exe)], input=bytes(stream), capture_output=True, env=dict(os.environ, **SANITIZER_ENV))
    err = r.stderr.decode()
    assert r.returncode == 0 and "runtime error" not in err and "Sanitizer" not in err, err[-3000:]
    frames = [f for f in L.FrameDecoder().feed(r.stdout) if isinstance(f, L.Frame)]
    pings = sorted(f.seq for f in frames if f.type == L.INFO)
    assert pings == list(range(1000, 1300))
    assert any(f.type == L.JOINTS_TLM for f in frames)


@needs_toolchain
def test_the_link_cross_compiles_for_cortex_m4f_without_data_and_with_a_small_stack(firmware_dir, tmp_path):
    obj = tmp_path / "rf_link.o"
    arm_run([ARM_CC, *ARM_FLAGS, "-fstack-usage", "-c", str(firmware_dir / "rf_link.c"), "-o", str(obj)], ARM_CC)
    text, data, bss = (int(x) for x in arm_run(["arm-none-eabi-size", str(obj)], "size").splitlines()[1].split()[:3])
    assert data == 0 and bss == 0 and text < 4096   # no globals; 2.5 kB of flash measured
    frames = {line.split("\t")[0].split(":")[-1]: int(line.split("\t")[1])
              for line in (tmp_path / "rf_link.su").read_text().splitlines()}
    # rf_link_tick runs in the servo interrupt: its frames add to the stack budget of docs/firmware.md
    assert frames["rf_link_tick"] + frames["rf_link_write_frame"] + frames["cobs_put_all"] <= 256, frames


# ---------------------------------------------------------------- the console and the emulator over a pty


def build_emulator(firmware_dir: Path, out: Path, sanitize: bool) -> Path:
    r = subprocess.run(["gcc", "-std=c99", "-O1", "-g", "-Wall", "-Wextra", "-Werror", "-Wdouble-promotion",
                        "-Wconversion", "-DNCPG_FLOAT=1", *(SANITIZERS if sanitize else []), f"-I{firmware_dir}",
                        str(ROOT / "firmware" / "host" / "console_emulator.c"),
                        *(str(firmware_dir / s) for s in (*FW_SOURCES, "rf_link.c")), "-o", str(out), "-lm"],
                       capture_output=True, text=True)
    assert r.returncode == 0 and not r.stderr.strip(), r.stderr
    return out


def run_console(emulator: Path, args: list[str], speed: float = 20.0) -> subprocess.CompletedProcess:
    """`robofish console --port <pty> ARGS` against the emulator on the pty's other side."""
    master, slave = os.openpty()
    tty.setraw(slave)   # no echo of the robot's frames back to it before pyserial opens the port
    emu = subprocess.Popen([str(emulator), f"fd:{master}", str(speed), "60"], pass_fds=[master],
                           env=dict(os.environ, **SANITIZER_ENV), stderr=subprocess.PIPE)
    os.close(master)
    try:
        r = subprocess.run([sys.executable, "-m", "robofish_cosim.cli", "console", "--port", os.ttyname(slave), *args],
                           capture_output=True, text=True, timeout=120, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    finally:
        os.close(slave)   # the emulator sees the hang-up and ends
        try:
            emu.wait(timeout=10)
        finally:
            if emu.poll() is None:
                emu.kill()
    err = emu.stderr.read().decode()
    assert emu.returncode == 0 and "runtime error" not in err and "Sanitizer" not in err, err
    return r


def test_robofish_console_drives_the_emulator_over_a_pty_and_logs_to_mcap(firmware_dir, tmp_path):
    emu = build_emulator(firmware_dir, tmp_path / "console_emulator", sanitize=True)
    trace, layer = tmp_path / "console.mcap", tmp_path / "layer.npz"
    r = run_console(emu, ["--log", str(trace), "--telemetry-every", "50", "--set-cpg", "10", "15", "20", "25", "30",
                          "15", "15", "--start", "--duration", "1.2", "--read-layer", str(layer), "--stop"])
    assert r.returncode == 0, r.stderr
    assert "ok: start" in r.stdout and "ok: stop" in r.stdout and "decision 1:" in r.stdout
    t = read_trace(trace)
    joints = t.table("/console/joints")
    assert len(joints["t"]) > 100 and t.units("/console/joints")["theta"] == "rad"
    assert np.all(np.abs(joints["theta"]) <= np.pi / 2) and joints["swimming"].max() == 1
    assert np.all(np.diff(joints["t"]) > 0) and np.ptp(joints["theta"][:, 3]) > np.radians(20)
    decisions = t.table("/console/decision")
    assert len(decisions["t"]) >= 2 and np.all(np.diff(decisions["decision"]) == 1)
    # the emulator's toy plant: u from the amplitudes commanded before (set_cpg's, then each decision's)
    before = np.vstack([[10, 15, 20, 25], decisions["amplitudes_deg"][:-1]])
    assert np.allclose(decisions["mean_u_m_s"], 0.05 + 0.004 * before.mean(axis=1), rtol=1e-5)
    statuses = t.table("/console/status")
    assert list(statuses["command"][:3]) == ["set_telemetry", "set_cpg", "start"] and set(statuses["status"]) == {"ok"}
    with np.load(layer) as z:   # the layer read back, with the check value the robot gave
        w, b, check, net = z["w"], z["b"], int(z["check"]), int(z["network_id"])
    assert w.shape == (15, 64) and check == L.layer_check(w.ravel(), b, net)
    # a layer read from the robot loads back into one (the emulator's own pty this time)
    proc = subprocess.Popen([str(emu), "pty", "20", "60"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, **SANITIZER_ENV))
    try:
        port = proc.stdout.readline().strip()
        assert port.startswith("/dev/"), proc.stderr.read()
        r = subprocess.run([sys.executable, "-m", "robofish_cosim.cli", "console", "--port", port, "--load-weights",
                            str(layer), "--read-layer"], capture_output=True, text=True, timeout=120,
                           env=dict(os.environ, PYTHONPATH=str(ROOT)))
        assert r.returncode == 0 and f"check {check:08x}" in r.stdout, r.stderr
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_console_refusals_and_bad_flags_are_one_line(firmware_dir, tmp_path):
    emu = build_emulator(firmware_dir, tmp_path / "console_emulator", sanitize=False)
    np.savez(tmp_path / "small.npz", w=np.zeros((15, 32), np.float32), b=np.zeros(15, np.float32), network_id=0)
    r = run_console(emu, ["--load-weights", str(tmp_path / "small.npz")])
    assert r.returncode == 2 and "refused load_begin: bad shape (detail 960" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    r = run_console(emu, ["--set-cpg", "20", "10", "30", "40", "30", "15", "15"])
    assert r.returncode == 2 and "refused set_cpg: out of range (detail 1" in r.stderr
    for args, words in ((["--set-cpg", "1", "2"], "--set-cpg"), (["--duration", "-1"], "--duration -1.0"),
                        (["--telemetry-every", "70000"], "--telemetry-every 70000")):
        r = subprocess.run([sys.executable, "-m", "robofish_cosim.cli", "console", "--port", "/dev/null", *args],
                           capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
        assert r.returncode == 2 and words in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    r = subprocess.run([sys.executable, "-m", "robofish_cosim.cli", "console", "--port", str(tmp_path / "no_tty")],
                       capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert r.returncode == 2 and "--port" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_ctrl_c_while_listening_still_stops_the_robot_and_finishes_the_trace(firmware_dir, tmp_path):
    emu = build_emulator(firmware_dir, tmp_path / "console_emulator", sanitize=False)
    proc = subprocess.Popen([str(emu), "pty", "20", "60"], stdout=subprocess.PIPE, text=True)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    try:
        port = proc.stdout.readline().strip()
        console = subprocess.Popen([sys.executable, "-m", "robofish_cosim.cli", "console", "--port", port, "--start",
                                    "--duration", "60", "--stop", "--log", str(tmp_path / "c.mcap")],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        line = ""
        while "decision 1:" not in line:   # swimming and deciding
            line = console.stdout.readline()
            assert line or console.poll() is None, console.stderr.read()
        console.send_signal(signal.SIGINT)
        _, err = console.communicate(timeout=90)  # generous: one run on a loaded machine took over 30 s
        assert console.returncode == 130 and "interrupted; the robot was sent stop" in err, err
        r = subprocess.run([sys.executable, "-m", "robofish_cosim.cli", "console", "--port", port],
                           capture_output=True, text=True, env=env, timeout=60)
        assert r.returncode == 0 and "at rest" in r.stdout, r.stderr
        t = read_trace(tmp_path / "c.mcap")
        assert t.count("/console/decision") >= 1 and t.table("/console/status")["command"][-1] == "stop"
    finally:
        proc.terminate()
        proc.wait(timeout=10)


class LyingRobot:
    """A port whose robot answers PING with an INFO frame of the given servo period and joint
    limit, any other command with OK."""

    def __init__(self, period: float, limit: float):
        self.period, self.limit = period, limit
        self.rx, self.dec, self.in_waiting = bytearray(), L.FrameDecoder(), 0

    def write(self, data):
        for f in self.dec.feed(data):
            if isinstance(f, L.Frame) and f.type == L.PING:
                info = struct.pack("<BBHHHIffff4f3fII", 1, 0, 15, 64, 20, 0x1234, self.limit, 6.6, self.period, 1.0,
                                   10, 15, 20, 25, 30, 15, 15, 1000, 0)
                self.rx += L.encode_frame(L.INFO, f.seq, info)
            elif isinstance(f, L.Frame):
                self.rx += L.encode_frame(L.STATUS, f.seq, struct.pack("<BBHH", 0, f.type, f.seq, 0))
        self.in_waiting = len(self.rx)
        return len(data)

    def read(self, n):
        out, self.rx = bytes(self.rx[:n]), self.rx[n:]
        self.in_waiting = len(self.rx)
        return out

    def flush(self):
        pass

    def close(self):
        pass


@pytest.mark.parametrize("period, limit, words", [
    (float("nan"), 1.57, "servo period nan"), (float("inf"), 1.57, "servo period inf"), (0.0, 1.57, "servo period 0.0"),
    (-0.001, 1.57, "servo period -0.001"), (0.001, float("inf"), "joint limit inf"),
    (0.001, float("nan"), "joint limit nan")])
def test_an_info_frame_that_cannot_be_is_one_line(tmp_path, monkeypatch, capsys, period, limit, words):
    import robofish_cosim.experiments.console.session as session
    from robofish_cosim.cli import main
    info = struct.pack("<BBHHHIffff4f3fII", 1, 0, 15, 64, 20, 0x1234, limit, 6.6, period, 1.0,
                       10, 15, 20, 25, 30, 15, 15, 1000, 0)
    with pytest.raises(L.InputError, match=words):
        L.parse_info(L.Frame(L.INFO, 1, info))
    monkeypatch.setattr(session, "open_port", lambda port, baud: LyingRobot(period, limit))
    assert main(["console", "--port", "fake", "--log", str(tmp_path / "t.mcap"), "--duration", "0.1"]) == 2
    err = capsys.readouterr().err
    assert words in err and "expected a finite number" in err and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1, err
    good = struct.pack("<BBHHHIffff4f3fII", 1, 0, 15, 64, 20, 0x1234, 1.57, 6.6, 0.001, 1.0,
                       10, 15, 20, 25, 30, 15, 15, 1000, 0)
    assert L.parse_info(L.Frame(L.INFO, 1, good))["servo_period_s"] == pytest.approx(0.001)
