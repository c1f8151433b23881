"""Reading a trace back (`read_trace`): every record of an MCAP file, finished or cut short,
its topics as tables; a file that is not an MCAP trace, or a corrupted one, is refused.

`read_trace` reads finished and truncated files alike (and traces of earlier versions,
with JSON messages on one channel per group).
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.records import Channel as _Channel, Footer as _Footer, Message as _Message, Metadata as _Metadata, \
    Schema as _Schema
from mcap.stream_reader import StreamReader

from ..errors import InputError
from .cdr import CDR_LE
from .channels import is_signal_schema, parse_ros2msg


class TopicError(InputError, KeyError):
    """The trace has no such topic (a KeyError, as before; an InputError for the CLI)."""

    def __str__(self) -> str:  # the message, not KeyError's repr of it
        return str(self.args[0]) if self.args else ""


@dataclass
class Trace:
    path: Path
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    # topic -> {schema_name, schema (dict for JSON Schema, text otherwise), schema_encoding, encoding,
    #           metadata, units (field -> unit)}
    channels: dict[str, dict] = field(default_factory=dict)
    records: dict[str, tuple[list[int], list[bytes]]] = field(default_factory=dict)  # topic -> (log times, payloads)
    # a group of a channel's fields read as a topic of its own: group topic -> (channel topic, fields)
    views: dict[str, tuple[str, list[str]]] = field(default_factory=dict)
    complete: bool = False
    error: str = ""

    def topics(self) -> list[str]:
        """Every topic `table` reads: the groups of /signals, then the channels."""
        return [v for v in self.views if v not in self.channels] + list(self.channels)

    def _channel(self, topic: str) -> dict:
        if topic not in self.channels:
            if topic in self.views:
                return self.channels[self.views[topic][0]]
            raise TopicError(f"{self.path}: no topic '{topic}' (topics: {', '.join(self.topics())})")
        return self.channels[topic]

    def _real(self, topic: str) -> str:
        self._channel(topic)
        return topic if topic in self.channels else self.views[topic][0]

    def units(self, topic: str) -> dict[str, str]:
        """Field -> unit of a topic (as its channel's metadata gives them)."""
        return self._channel(topic).get("units", {})

    def log_times(self, topic: str) -> list[int]:
        return self.records[self._real(topic)][0]

    def table(self, topic: str) -> dict[str, np.ndarray]:
        """Columns of a topic: `t` and one array per field (n, or n x k for array fields)."""
        if topic not in self.channels and topic in self.views:
            channel, fields = self.views[topic]
            tab = self.table(channel)
            return {"t": tab["t"], **{f: tab[f] for f in fields}}
        ch = self._channel(topic)
        payloads = self.records[topic][1]
        if ch["encoding"] == "cdr" and ch["schema_encoding"] == "ros2msg" and is_signal_schema(ch["schema"]):
            return _decode_cdr(ch["schema"], payloads, f"{self.path}: {topic}")
        if ch["encoding"] != "json":
            raise TopicError(f"{self.path}: topic '{topic}' holds {ch['schema_name']} messages "
                             f"({ch['encoding']}, for Foxglove), not a table")
        msgs = [json.loads(p) for p in payloads]
        props = ch["schema"].get("properties", {})
        keys = list(props) or (list(msgs[0]) if msgs else [])
        out = {}
        for k in keys:
            vals = [m.get(k) for m in msgs]
            kind = props.get(k, {}).get("type") if isinstance(props.get(k), dict) else None
            if vals and kind in ("integer", "boolean") and all(type(v) is (int if kind == "integer" else bool)
                                                             for v in vals):
                out[k] = np.array(vals, dtype=np.int64 if kind == "integer" else bool)  # typed FMU values
                continue
            if vals and all(isinstance(v, (int, float, list)) and not isinstance(v, bool) for v in vals):
                try:
                    out[k] = np.array(vals, dtype=float)
                    continue
                except (ValueError, TypeError):  # ragged lists
                    pass
            out[k] = np.array(vals, dtype=object)
        return out

    def count(self, topic: str) -> int:
        if topic not in self.channels and topic in self.views:
            topic = self.views[topic][0]
        return len(self.records.get(topic, ((), ()))[0])


def _decode_cdr(schema_text: str, payloads: list[bytes], where: str) -> dict[str, np.ndarray]:
    """A whole topic of float64-only CDR messages in one numpy call."""
    fields = parse_ros2msg(schema_text)
    width = sum(n for _, n in fields)
    size = 4 + 8 * width
    n = len(payloads)
    buf = b"".join(payloads)
    if len(buf) != n * size or any(p[:2] != CDR_LE[:2] for p in payloads[:1]):
        raise InputError(f"{where}: messages are not the {size}-byte little-endian CDR records of their schema")
    vals = np.frombuffer(buf, np.uint8).reshape(n, size)[:, 4:].copy().view("<f8").reshape(n, width)
    out, j = {}, 0
    for name, k in fields:
        out[name] = vals[:, j].copy() if k == 1 else vals[:, j:j + k].copy()
        j += k
    return out


MCAP_MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEADER = 9  # opcode (1 byte) and length (8 bytes, little-endian) of every MCAP record
_FOOTER_OPCODE = 0x02


class TraceFileError(InputError):
    """A file given as a trace is not an MCAP file, or a corrupted one."""


def _not_mcap(path: Path, head: bytes) -> str | None:
    """Why the file that begins with `head` is not an MCAP file (None: it begins as one)."""
    if head == MCAP_MAGIC:
        return None
    if not head:
        return f"{path}: not an MCAP file (empty)"
    return f"{path}: not an MCAP file (it begins with {head!r}, an MCAP file with {MCAP_MAGIC!r})"


def _cut_short(f, start: int, size: int, error: BaseException) -> bool:
    """True if the records from byte `start` (past the last record read) run off the end of
    the file: a trace cut short (a killed run, a full disk), read up to there.  False if they
    are all whole, so that a whole record failed to read: a corrupted file."""
    pos = start
    while True:
        if pos == size:  # the file ends between records
            return pos == start or type(error).__name__ == "EndOfFile"
        if size - pos < _RECORD_HEADER:
            return True
        f.seek(pos)
        header = f.read(_RECORD_HEADER)
        opcode, length = header[0], int.from_bytes(header[1:], "little")
        if pos + _RECORD_HEADER + length > size:
            return True
        if opcode == _FOOTER_OPCODE:
            return False
        pos += _RECORD_HEADER + length


def read_trace(path: str | Path) -> Trace:
    """Read every record of an MCAP trace; a truncated file (killed run) is read up to its
    last complete record and comes back with `complete = False` and the reason in `error`.
    A file that is not an MCAP file, or in which a whole record fails to read (a checksum,
    its structure), raises TraceFileError."""
    path = Path(path)
    tr = Trace(path)
    schemas: dict[int, _Schema] = {}
    topic_of: dict[int, str] = {}
    with open(path, "rb") as f:
        problem = _not_mcap(path, f.read(len(MCAP_MAGIC)))
        if problem:
            raise TraceFileError(problem)
        size = os.fstat(f.fileno()).st_size
        f.seek(0)
        read_to = 0  # the end of the last record read
        try:
            for rec in StreamReader(f, validate_crcs=True).records:
                read_to = f.tell()
                if isinstance(rec, _Message):
                    topic = topic_of.get(rec.channel_id)
                    if topic is not None:
                        times, datas = tr.records[topic]
                        times.append(rec.log_time)
                        datas.append(rec.data)
                elif isinstance(rec, _Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, _Channel):
                    if rec.id in topic_of:  # repeated in the summary section
                        continue
                    topic_of[rec.id] = rec.topic
                    s = schemas.get(rec.schema_id)
                    enc = s.encoding if s else ""
                    text = s.data.decode(errors="replace") if s and enc in ("jsonschema", "ros2msg") else ""
                    md = dict(rec.metadata)
                    try:
                        units = json.loads(md.get("units", "{}"))
                    except ValueError:
                        units = {}
                    tr.channels[rec.topic] = {"schema_name": s.name if s else "", "schema_encoding": enc,
                                              "schema": json.loads(text) if enc == "jsonschema" else text,
                                              "encoding": rec.message_encoding, "metadata": md, "units": units}
                    tr.records.setdefault(rec.topic, ([], []))
                    try:
                        groups = json.loads(md.get("groups", "{}"))
                    except ValueError:
                        groups = {}
                    for group, names in groups.items():
                        tr.views.setdefault(group, (rec.topic, list(names)))
                elif isinstance(rec, _Metadata):
                    tr.metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, _Footer):
                    tr.complete = True
        except Exception as e:  # a truncated tail: keep what was read
            tr.error = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
            if not _cut_short(f, max(read_to, len(MCAP_MAGIC)), size, e):
                raise TraceFileError(f"{path}: corrupted MCAP ({tr.error}; after byte {read_to} of {size})") from None
    if not tr.complete and not tr.error:
        tr.error = "no footer (the run was killed before the trace was closed)"
    return tr


def is_indexed(path: str | Path) -> bool:
    """True if the file has a summary section with chunk indexes (a finished trace)."""
    from mcap.reader import make_reader
    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        return summary is not None and len(summary.chunk_indexes) > 0
    except Exception:
        return False


__all__ = ["read_trace", "is_indexed", "Trace"]
