"""A robot (or its emulator) on a serial port, driven over the console link (docs/console_link.md):
each command sent and its reply awaited, the telemetry that arrives meanwhile handed on.

pyserial opens the port (`serial.serial_for_url`: a device path, or a URL such as
``socket://127.0.0.1:PORT``).  A refusal of the robot (a STATUS other than ok) raises
`RobotRefused`, one line naming the command, the code and its detail; no reply within the
timeout raises `LinkTimeout`.  Both are input errors: the command line prints the line and
exits with status 2.
"""
from __future__ import annotations

import time
from typing import Any, Callable

from ...errors import InputError
from ...io import console_link as proto


class RobotRefused(InputError):
    """The robot answered a command with a STATUS other than ok."""

    def __init__(self, message: str, status: dict[str, Any]):
        super().__init__(message)
        self.status = status


class LinkTimeout(InputError):
    """No reply to a command within the timeout."""


def open_port(port: str, baudrate: int):
    try:
        import serial
    except ImportError as e:
        raise InputError("robofish console needs pyserial: pip install 'robofish-cosim[console]'") from e
    try:
        return serial.serial_for_url(port, baudrate=baudrate, timeout=0.02, write_timeout=2.0)
    except (serial.SerialException, ValueError) as e:
        raise InputError(f"--port {port}: cannot open it ({e})") from e


class ConsoleLink:
    """The console's end of the link on an open pyserial port.

    on_frame(frame, parsed) is called for every frame that arrives (replies and telemetry
    alike, parsed with io.console_link.PARSERS); on_bad(bad) for bytes that were no frame.
    """

    def __init__(self, port, timeout: float = 2.0, on_frame: Callable | None = None, on_bad: Callable | None = None,
                 name: str = "the robot"):
        self.port, self.timeout, self.name = port, timeout, name
        self.on_frame, self.on_bad = on_frame, on_bad
        self.decoder = proto.FrameDecoder()
        self.seq = 0
        self.bad_frames = 0
        self._pending: list = []

    # ---------------------------------------------------------------- bytes

    def _io(self, op, *args):
        """A read or write of the port; a port that fails (unplugged, closed) is one line."""
        try:
            return op(*args)
        except (OSError, ValueError) as e:  # serial.SerialException is an OSError
            raise InputError(f"{self.name}: the port failed ({e})") from e

    def _frames(self) -> list:
        data = self._io(lambda: self.port.read(max(1, self.port.in_waiting)))
        out = []
        for f in self.decoder.feed(data) if data else []:
            if isinstance(f, proto.Frame) and f.version != proto.VERSION:   # a frame of a protocol we do not speak
                f = proto.BadFrame(proto.WRONG_VERSION, len(f.payload))
            if isinstance(f, proto.BadFrame):
                self.bad_frames += 1
                if self.on_bad:
                    self.on_bad(f)
                continue
            parser = proto.PARSERS.get(f.type)
            try:
                parsed = parser(f) if parser else None
            except InputError as e:  # a well-formed frame saying what cannot be (the robot's info)
                raise InputError(f"{self.name}: {e}") from None
            except ValueError:
                self.bad_frames += 1
                continue
            if self.on_frame:
                self.on_frame(f, parsed)
            out.append((f, parsed))
        return out

    def send(self, type_: int, payload: bytes = b"") -> int:
        """Send one command frame; its sequence number."""
        self.seq = (self.seq + 1) & 0xFFFF
        frame = proto.encode_frame(type_, self.seq, payload)
        self._io(lambda: (self.port.write(frame), self.port.flush()))
        return self.seq

    def resync(self) -> None:
        """A lone 0x00: ends whatever half frame the line held, so that the next frame is whole."""
        self._io(lambda: (self.port.write(b"\0"), self.port.flush()))

    def listen(self, seconds: float) -> None:
        """Take the telemetry that arrives for `seconds`."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self._frames()

    # ---------------------------------------------------------------- commands

    def request(self, type_: int, payload: bytes = b"") -> tuple[proto.Frame, dict[str, Any]]:
        """Send a command and return its reply (the frame with its sequence number)."""
        seq = self.send(type_, payload)
        end = time.monotonic() + self.timeout
        while time.monotonic() < end:
            for f, parsed in self._frames():
                if f.type in (proto.STATUS, proto.INFO, proto.LAYER_DATA, proto.SIM_JOINTS) and f.seq == seq:
                    if f.type == proto.STATUS and parsed["code"] != proto.OK:
                        raise RobotRefused(self.refusal(type_, parsed), parsed)
                    return f, parsed
        raise LinkTimeout(f"{self.name}: no reply to {proto.TYPE_NAMES[type_]} within {self.timeout:g} s "
                          "(is it powered and on this port, at this baud rate?)")

    def refusal(self, type_: int, status: dict[str, Any]) -> str:
        return (f"{self.name} refused {proto.TYPE_NAMES[type_]}: {status['status']} "
                f"(detail {status['detail']}, docs/console_link.md)")

    def command(self, type_: int, payload: bytes = b"") -> dict[str, Any]:
        f, parsed = self.request(type_, payload)
        if f.type != proto.STATUS:
            raise InputError(f"{self.name}: a {proto.TYPE_NAMES.get(f.type, f.type)} reply to "
                             f"{proto.TYPE_NAMES[type_]}: expected a status")
        return parsed

    def info(self) -> dict[str, Any]:
        f, parsed = self.request(proto.PING)
        if f.type != proto.INFO:
            raise InputError(f"{self.name}: a {proto.TYPE_NAMES.get(f.type, f.type)} reply to ping: expected info")
        if parsed["version"] != proto.VERSION:
            raise InputError(f"{self.name} speaks console protocol version {parsed['version']}: "
                             f"expected {proto.VERSION}")
        return parsed

    def load_layer(self, weights, biases, check: int) -> None:
        """Upload an output layer: begin (the shape), chunks, commit (its check value)."""
        values = [float(v) for v in weights] + [float(v) for v in biases]
        self.command(proto.LOAD_BEGIN, proto.load_begin_payload(len(weights), len(biases)))
        for off in range(0, len(values), proto.MAX_VALUES):
            self.command(proto.LOAD_CHUNK, proto.load_chunk_payload(off, values[off:off + proto.MAX_VALUES]))
        self.command(proto.LOAD_COMMIT, proto.load_commit_payload(check))

    def read_layer(self) -> tuple[list[float], int, int]:
        """The robot's learned output layer: (weights then biases, total, check value)."""
        values: list[float] = []
        total, check = None, None
        while total is None or len(values) < total:
            f, parsed = self.request(proto.READ_LAYER, proto.read_layer_payload(len(values), proto.MAX_VALUES))
            if f.type != proto.LAYER_DATA or parsed["offset"] != len(values) or not parsed["values"]:
                raise InputError(f"{self.name}: a bad reply to read_layer at offset {len(values)}")
            if check is not None and parsed["check"] != check:  # it learned while being read: start again
                values, total, check = [], None, None
                continue
            total, check = parsed["total"], parsed["check"]
            values += parsed["values"]
        return values, total, check
