"""The console link's protocol, the console's side (docs/console_link.md; the robot's side is
firmware/rf_link.c): frames, their CRC and COBS framing, every payload packed and parsed.

A frame on the wire is 0x00, COBS(header, payload, CRC-32), 0x00: the header is version,
type (1 byte each), sequence and payload length (uint16), the CRC zlib's CRC-32 of header
and payload (uint32), every field little-endian.  `FrameDecoder` is fed bytes as they
come and gives whole frames; a frame that fails its checks is reported, not raised, and
the decoder starts afresh at the next 0x00.
"""
from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass
from typing import Any, Sequence

from ..errors import InputError

VERSION = 1
HEADER = struct.Struct("<BBHH")
CRC = struct.Struct("<I")
MAX_PAYLOAD = 248
MAX_VALUES = 60                 # floats in one LOAD_CHUNK or LAYER_DATA
MAX_TELEMETRY_EVERY = 60000     # ticks
LAYER_FORMAT = 1                # RF_LAYER_FORMAT of robofish_fw.h
PARAMS = 7                      # 4 amplitudes then 3 lags, deg
JOINTS = 4

# commands (console -> robot)
PING, START, STOP, SET_CPG, LOAD_BEGIN, LOAD_CHUNK, LOAD_COMMIT, READ_LAYER, SET_TELEMETRY = range(1, 10)
SIM_RESET, SIM_STEP = 0x0A, 0x0B   # simulation builds only (RF_LINK_SIMULATION): processor in the loop
# replies and telemetry (robot -> console)
STATUS, INFO, LAYER_DATA, JOINTS_TLM, DECISION, SIM_JOINTS = range(0x80, 0x86)
TYPE_NAMES = {PING: "ping", START: "start", STOP: "stop", SET_CPG: "set_cpg", LOAD_BEGIN: "load_begin",
              LOAD_CHUNK: "load_chunk", LOAD_COMMIT: "load_commit", READ_LAYER: "read_layer",
              SET_TELEMETRY: "set_telemetry", SIM_RESET: "sim_reset", SIM_STEP: "sim_step", STATUS: "status",
              INFO: "info", LAYER_DATA: "layer_data", JOINTS_TLM: "joints", DECISION: "decision",
              SIM_JOINTS: "sim_joints"}

OK, BAD_CRC, UNKNOWN_COMMAND, BAD_LENGTH, OUT_OF_RANGE, BAD_SHAPE, WRONG_VERSION, BAD_CHECK_VALUE, NOT_READY = range(9)
CODE_NAMES = {OK: "ok", BAD_CRC: "bad CRC", UNKNOWN_COMMAND: "unknown command", BAD_LENGTH: "bad length",
              OUT_OF_RANGE: "out of range", BAD_SHAPE: "bad shape", WRONG_VERSION: "wrong version",
              BAD_CHECK_VALUE: "bad check value", NOT_READY: "not ready"}
UNKNOWN_TYPE, UNKNOWN_SEQ = 0xFF, 0xFFFF   # in a STATUS for a frame whose header is not trusted

# DECISION flags
REVERTED, CONSTRAINT, TERMINATED, LEARNED, NOT_FINITE = 0x01, 0x02, 0x04, 0x08, 0x10

_STATUS = struct.Struct("<BBHH")
_INFO = struct.Struct("<BBHHHIffff4f3fII")
_LAYER_HEAD = struct.Struct("<HHI")
_JOINTS = struct.Struct("<I4f4fBB")
_DECISION_HEAD = struct.Struct("<IIffffIBB4f3f")
_SIM_STEP = struct.Struct("<ddH")
_SIM_JOINTS = struct.Struct("<III4f4f4f")


def _cobs():
    try:
        from cobs import cobs
    except ImportError as e:
        raise InputError("the console link needs the cobs package: pip install 'robofish-cosim[console]'") from e
    return cobs


# ---------------------------------------------------------------- frames

@dataclass(frozen=True)
class Frame:
    type: int
    seq: int
    payload: bytes
    version: int = VERSION


@dataclass(frozen=True)
class BadFrame:
    """Bytes between two 0x00 that are no frame: why (a STATUS code) and how many."""
    code: int
    size: int


def encode_frame(type_: int, seq: int, payload: bytes = b"", version: int = VERSION) -> bytes:
    """One frame on the wire, both delimiters included."""
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"a payload of {len(payload)} bytes: at most {MAX_PAYLOAD}")
    raw = HEADER.pack(version, type_, seq & 0xFFFF, len(payload)) + payload
    return b"\0" + _cobs().encode(raw + CRC.pack(zlib.crc32(raw))) + b"\0"


def decode_frame(encoded: bytes) -> Frame | BadFrame:
    """The bytes between two 0x00 as a frame, or why not (checked as rf_link.c does)."""
    cobs = _cobs()
    try:
        raw = cobs.decode(encoded)
    except cobs.DecodeError:
        return BadFrame(BAD_CRC, len(encoded))
    if len(raw) < HEADER.size + CRC.size or len(raw) > HEADER.size + MAX_PAYLOAD + CRC.size:
        return BadFrame(BAD_LENGTH, len(encoded))
    body, (crc,) = raw[:-CRC.size], CRC.unpack(raw[-CRC.size:])
    if zlib.crc32(body) != crc:
        return BadFrame(BAD_CRC, len(encoded))
    version, type_, seq, n = HEADER.unpack(body[:HEADER.size])
    if n != len(body) - HEADER.size:
        return BadFrame(BAD_LENGTH, len(encoded))
    return Frame(type_, seq, body[HEADER.size:], version)


class FrameDecoder:
    """Bytes in as they come, whole frames (or BadFrame) out."""

    MAX_ENCODED = HEADER.size + MAX_PAYLOAD + CRC.size + 2

    def __init__(self):
        self._buf = bytearray()
        self._overflow = False

    def feed(self, data: bytes) -> list[Frame | BadFrame]:
        out: list[Frame | BadFrame] = []
        parts = bytes(data).split(b"\0")
        for k, part in enumerate(parts):
            if k > 0:  # a 0x00 ended what was buffered
                if self._overflow:
                    out.append(BadFrame(BAD_LENGTH, len(self._buf)))
                elif self._buf:
                    out.append(decode_frame(bytes(self._buf)))
                self._buf.clear()
                self._overflow = False
            if not self._overflow:
                self._buf += part
                if len(self._buf) > self.MAX_ENCODED:
                    self._overflow = True
                    self._buf.clear()
        return out


# ---------------------------------------------------------------- commands

def _f32(values: Sequence[float], n: int, what: str) -> bytes:
    vals = [float(v) for v in values]
    if len(vals) != n:
        raise ValueError(f"{what}: {len(vals)} values, expected {n}")
    return struct.pack(f"<{n}f", *vals)


def set_cpg_payload(amplitudes_deg: Sequence[float], lags_deg: Sequence[float]) -> bytes:
    return _f32(list(amplitudes_deg) + list(lags_deg), PARAMS, "amplitudes and lags")


def load_begin_payload(n_weights: int, n_biases: int) -> bytes:
    return struct.pack("<HH", n_weights, n_biases)


def load_chunk_payload(offset: int, values: Sequence[float]) -> bytes:
    return struct.pack("<H", offset) + struct.pack(f"<{len(values)}f", *map(float, values))


def load_commit_payload(check: int) -> bytes:
    return CRC.pack(check)


def read_layer_payload(offset: int, count: int) -> bytes:
    return struct.pack("<HH", offset, count)


def set_telemetry_payload(every_ticks: int) -> bytes:
    return struct.pack("<H", every_ticks)


def sim_reset_payload(amplitudes_deg: Sequence[float] | None = None, lags_deg: Sequence[float] | None = None) -> bytes:
    """SIM_RESET: where the N-CPG starts (4 amplitudes, 3 lags, deg); none: the agent's start."""
    if amplitudes_deg is None and lags_deg is None:
        return b""
    return set_cpg_payload(amplitudes_deg or (), lags_deg or ())


def sim_step_payload(u: float, v: float, ticks: int) -> bytes:
    """SIM_STEP: the plant's u, v (m/s, binary64) at the step's start and the step's 1 ms ticks."""
    return _SIM_STEP.pack(float(u), float(v), ticks)


def layer_check(weights: Sequence[float], biases: Sequence[float], network_id: int) -> int:
    """The output layer's check value (robofish_fw.h, rf_get_output_layer): CRC-32 of the
    format, the network id and every weight, then bias, as little-endian float32."""
    data = struct.pack("<II", LAYER_FORMAT, network_id)
    data += struct.pack(f"<{len(weights)}f", *map(float, weights)) + struct.pack(f"<{len(biases)}f", *map(float, biases))
    return zlib.crc32(data)


# ---------------------------------------------------------------- replies and telemetry

def _expect(frame: Frame, type_: int, size: int | None = None) -> None:
    if frame.type != type_:
        raise ValueError(f"a {TYPE_NAMES.get(frame.type, hex(frame.type))} frame, expected {TYPE_NAMES[type_]}")
    if size is not None and len(frame.payload) != size:
        raise ValueError(f"a {TYPE_NAMES[type_]} frame of {len(frame.payload)} bytes, expected {size}")


def parse_status(frame: Frame) -> dict[str, Any]:
    _expect(frame, STATUS, _STATUS.size)
    code, type_, seq, detail = _STATUS.unpack(frame.payload)
    return {"code": code, "status": CODE_NAMES.get(code, f"code {code}"),
            "command": TYPE_NAMES.get(type_, "unknown" if type_ == UNKNOWN_TYPE else hex(type_)),
            "command_type": type_, "command_seq": seq, "detail": detail}


def parse_info(frame: Frame) -> dict[str, Any]:
    _expect(frame, INFO, _INFO.size)
    v = _INFO.unpack(frame.payload)
    for name, x, positive in (("servo period", v[8], True), ("joint limit", v[6], False),
                              ("joint speed limit", v[7], False)):
        if not math.isfinite(x) or (positive and x <= 0.0):
            raise InputError(f"the robot's info: {name} {x!r}: expected a finite number{' > 0' if positive else ''} "
                             "(docs/console_link.md)")
    return {"version": v[0], "swimming": bool(v[1]), "n_actions": v[2], "features": v[3], "telemetry_every": v[4],
            "network_id": v[5], "joint_limit_rad": v[6], "joint_speed_limit_rad_s": v[7], "servo_period_s": v[8],
            "frequency_hz": v[9], "amplitudes_deg": list(v[10:14]), "lags_deg": list(v[14:17]),
            "ticks": v[17], "decisions": v[18]}


def parse_layer_data(frame: Frame) -> dict[str, Any]:
    _expect(frame, LAYER_DATA)
    if len(frame.payload) < _LAYER_HEAD.size or (len(frame.payload) - _LAYER_HEAD.size) % 4:
        raise ValueError(f"a layer_data frame of {len(frame.payload)} bytes")
    offset, total, check = _LAYER_HEAD.unpack(frame.payload[:_LAYER_HEAD.size])
    n = (len(frame.payload) - _LAYER_HEAD.size) // 4
    return {"offset": offset, "total": total, "check": check,
            "values": list(struct.unpack(f"<{n}f", frame.payload[_LAYER_HEAD.size:]))}


def parse_joints(frame: Frame) -> dict[str, Any]:
    _expect(frame, JOINTS_TLM, _JOINTS.size)
    v = _JOINTS.unpack(frame.payload)
    return {"tick": v[0], "theta_rad": list(v[1:5]), "dtheta_rad_s": list(v[5:9]), "limits": v[9], "swimming": bool(v[10])}


def parse_decision(frame: Frame) -> dict[str, Any]:
    _expect(frame, DECISION)
    n = (len(frame.payload) - _DECISION_HEAD.size) // 4
    if n < 1 or len(frame.payload) != _DECISION_HEAD.size + 4 * n:
        raise ValueError(f"a decision frame of {len(frame.payload)} bytes")
    v = _DECISION_HEAD.unpack(frame.payload[:_DECISION_HEAD.size])
    flags = v[8]
    return {"tick": v[0], "decision": v[1], "mean_u_m_s": v[2], "v_range_m_s": v[3], "reward": v[4], "loss": v[5],
            "updates": v[6], "greedy_action": v[7], "reverted": bool(flags & REVERTED),
            "constraint_violated": bool(flags & CONSTRAINT), "terminated": bool(flags & TERMINATED),
            "learned": bool(flags & LEARNED), "not_finite": bool(flags & NOT_FINITE),
            "amplitudes_deg": list(v[9:13]), "lags_deg": list(v[13:16]),
            "q": list(struct.unpack(f"<{n}f", frame.payload[_DECISION_HEAD.size:]))}


def parse_sim_joints(frame: Frame) -> dict[str, Any]:
    _expect(frame, SIM_JOINTS, _SIM_JOINTS.size)
    v = _SIM_JOINTS.unpack(frame.payload)
    return {"tick": v[0], "decisions": v[1], "updates": v[2], "theta_rad": list(v[3:7]), "dtheta_rad_s": list(v[7:11]),
            "ddtheta_rad_s2": list(v[11:15])}


PARSERS = {STATUS: parse_status, INFO: parse_info, LAYER_DATA: parse_layer_data, JOINTS_TLM: parse_joints,
           DECISION: parse_decision, SIM_JOINTS: parse_sim_joints}


__all__ = ["Frame", "BadFrame", "FrameDecoder", "encode_frame", "decode_frame", "layer_check", "PARSERS"]
