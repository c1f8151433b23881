"""Writing a run's MCAP trace (`TraceWriter`): the master's recorded rows, the events and the
log lines, by foxglove-sdk's MCAP writer (Rust), on the channels of io/channels.py (which
lists every topic), with the 3D scene (io/scene.py) and the row hooks beside them.

The rows are encoded a chunk at a time: `write_rows` keeps them, and the signal
channels, the scene and the writer's row hooks (`on_rows`: the metric channels) turn
all the rows since the last flush into messages just before the chunk is flushed, so
that the Python work of a call is shared by a chunk's messages rather than a period's.

Message times (log_time and publish_time) are simulation time in nanoseconds.  The
writer writes into `<path>.part`, a chunk at a time (io/mcap_file.py: when, and what a
full disk leaves).
`close()` (also on exceptions and Ctrl-C) writes the end-of-run record, the summary and
the index, syncs the file to the disk and renames it to `path`: a file under the final
name is always a finished one.  io/trace_reader.py reads it back (`read_trace`).

`live` (io/live.py): the channels are created in the live view's foxglove-sdk Context, so
that every message goes, the same bytes, to the file and to the WebSocket server; `path`
None then writes no file (the live view alone).
"""
from __future__ import annotations

import json
import os
from collections import deque
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import foxglove
import numpy as np
from foxglove.channels import LogChannel
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from foxglove.messages import Log, LogLevel, Timestamp

from .cdr import CDR_LE
from .channels import (CONTROLLER_CHANNEL, CONTROLLER_SCHEMA, JSON_TYPES, LOG_TOPIC, SIGNAL_GROUPS,
                       SIGNALS_SCHEMA, SIGNALS_TOPIC, VALUES_SCHEMA, VALUES_TOPIC, Column, EventChannel,
                       TypedField, command_text, record_groups, ros2msg)
from .live import FLUSH_SECONDS as LIVE_FLUSH_SECONDS, REPEAT_FRAMES as LIVE_REPEAT_FRAMES
from .mcap_file import ChunkedMcapFile, _NamedStream
from .scene import COMMAND_FALLBACK, SceneSpec, SceneWriter, needed_signals

# Chunks uncompressed: LZ4 makes the file a third smaller (2.0 instead of 3.1 MB a simulated
# minute) but costs a run about 5 % more time, zstd more (BENCHMARKS.md, "Trace")
COMPRESSION: MCAPCompression | None = None
LOG_LEVELS = {"debug": LogLevel.Debug, "info": LogLevel.Info, "warning": LogLevel.Warning,
              "error": LogLevel.Error}


@dataclass
class _Signals:
    """A CDR signal channel being written: its foxglove channel and where its numbers come from."""

    topic: str
    log: Any                         # the channel's `log(bytes, log_time)`
    channel: Any
    columns: np.ndarray | None       # master rows -> values (None: written with write_signals)
    scales: np.ndarray | None
    width: int                       # float64 values per message, t included


class TraceWriter(ChunkedMcapFile):
    """Writes the master's recorded rows into an MCAP file (see the module docstring).

    Args:
        path: the .mcap file (replaced when the writer closes; written as `<path>.part` until then);
            None: no file (with `live`).
        index: master signal name -> column of the rows passed to `write_rows`.
        metadata: name -> dict of str (or JSON-able) values, written first.
        decimation: keep every n-th communication step (step indices divisible by n) on
            the signal channels.
        flush_seconds: wall-time interval at which finished data is flushed to the file (with
            `live`, at most io.live.FLUSH_SECONDS: the view's update rate).
        chunk_size: bytes of messages after which a chunk is flushed anyway.
        scene: what the 3D scene draws and how often (None: no scene); written only if
            `index` has the pose, joint and current signals it needs.
        values: signals written on /fmu/values with their FMI types (none: no channel).
        recorded: the Real signals the system's record table names (its `[system.record]`):
            those that no group of SIGNAL_GROUPS carries are written on /signals too, in a
            group per instance (`record_groups`).
        strings: the texts of String codes (the master's `strings.texts`, read as rows come).
        live: an io.live.LiveView to serve the channels from (None: the file alone).
    """

    def __init__(self, path: str | Path, index: Mapping[str, int], metadata: Mapping[str, Mapping[str, Any]] = (),
                 decimation: int = 1, flush_seconds: float = 0.5, chunk_size: int = 1024 * 1024,
                 scene: SceneSpec | None = None, values: Sequence[TypedField] = (), strings: Sequence[str] = (),
                 recorded: Sequence[TypedField] = (), live=None):
        if path is None and live is None:
            raise ValueError("a trace writer without a file needs a live view")
        self.path = None if path is None else Path(path)
        self._live = live
        self.decimation = int(decimation)
        self.flush_seconds = flush_seconds if live is None else min(flush_seconds, LIVE_FLUSH_SECONDS)
        self.chunk_size = chunk_size
        self.closed = False
        self.part_path = None if path is None else self.path.with_name(self.path.name + ".part")
        self._values = [(f.ref, index[f.ref], f.type) for f in values]
        self._strings = strings
        # every write reaches the file: a failed one can be cut back
        self._file = None if path is None else open(self.part_path, "wb", buffering=0)
        try:
            self._start(index, metadata, scene, values, recorded)
        except BaseException:
            if self._file is not None:
                self._file.close()
                self.part_path.unlink(missing_ok=True)
            raise

    def _start(self, index, metadata, scene, values, recorded) -> None:
        if self._live is not None:
            self._live.open_run()
        self._context = foxglove.Context() if self._live is None else self._live.context
        self._stream = self._w = None
        if self._file is not None:
            self._stream = _NamedStream(self._file, self.part_path)
            # chunks in memory until flushed (chunk_size=None, no seeking back): logging never writes to the file
            options = MCAPWriteOptions(compression=COMPRESSION, compression_threads=0, chunk_size=None,
                                       disable_seeking=True)
            self._w = foxglove.open_mcap(self._stream, context=self._context, writer_options=options)
        self._pending = 0  # bytes logged since the last flush
        self._first_rows = True  # flushed at once: the channels and the first step on disk early
        self._kept = 0  # rows given to write_rows and not yet encoded: the first of _kept_steps, _t, _rows
        self._row_hooks: list = []
        self._encoding = False  # the kept rows are being written: what they make waits for this flush
        self._last_ns = 0
        self._signals: dict[str, _Signals] = {}
        self._undecimated: set[str] = set()
        fields, groups, headings = [], {}, {}
        known = list(SIGNAL_GROUPS)
        carried = {r for g in known for f in g.fields if all(r in index for r in f.refs) for r in f.refs}
        for g in known + record_groups([f for f in recorded if f.ref in index], carried):
            present = [f for f in g.fields if all(r in index for r in f.refs)]
            if present:
                headings[len(fields)] = f"{g.topic}: {g.description}"
                groups[g.topic] = [f.name for f in present]
                fields += present
        if fields:
            self._declare_signals(SIGNALS_TOPIC, SIGNALS_SCHEMA, "Numeric signals of each communication step",
                                  [Column(f.name, len(f.refs), f.unit, f.description) for f in fields],
                                  np.array([index[r] for f in fields for r in f.refs]),
                                  np.array([f.scale for f in fields for _ in f.refs]), groups, headings)
        self._json: dict[str, Any] = {}
        self._declare_json(CONTROLLER_CHANNEL.topic, CONTROLLER_CHANNEL.schema, CONTROLLER_CHANNEL.description,
                           CONTROLLER_SCHEMA)
        if values:
            description = "FMU signals with their FMI types"
            props = {"t": {"type": "number", "description": "simulation time (s)"},
                     **{f.ref: {"type": JSON_TYPES[f.type], "description": f"FMI {f.type}"} for f in values}}
            self._declare_json(VALUES_TOPIC, VALUES_SCHEMA, description,
                               {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": VALUES_SCHEMA,
                                "description": description, "type": "object", "properties": props,
                                "required": ["t"]}, {"t": "s", **{f.ref: f.unit for f in values if f.unit}})
        self._log_channel = LogChannel(LOG_TOPIC, context=self._context, metadata={
            "description": "scenario events, controller decisions, disturbances, the end of the run"})
        self._scene = None
        if scene is not None and all(n in index for n in needed_signals()):
            if self._live is not None:  # the standing entities again now and then, for a viewer that joins late
                scene = replace(scene, repeat_every=scene.every * LIVE_REPEAT_FRAMES)
            self._scene = SceneWriter(self._context, index, scene)
        # what a row adds to a chunk, to flush one at about chunk_size; room for a chunk's rows
        self._row_bytes = sum(4 + 8 * ch.width for ch in self._signals.values() if ch.columns is not None) / \
            self.decimation + (self._scene.bytes_per_step() if self._scene is not None else 0)
        rows = min(100_000, int(self.chunk_size / max(self._row_bytes, 1.0)) + 256)
        self._kept_steps, self._kept_t = np.empty(rows, np.int64), np.empty(rows)
        self._kept_rows = np.empty((rows, max(index.values(), default=-1) + 1))  # the columns the index names
        for name, data in dict(metadata).items():
            self.add_metadata(name, data)
        self._flush()
        if self._scene is not None and self._scene.joint_source == "command":
            self.write_log(0.0, "warning", "scene", COMMAND_FALLBACK)

    # ------------------------------------------------------------------ channels

    def _declare_signals(self, topic, schema, description, columns: Sequence[Column], cols=None, scales=None,
                         groups: Mapping[str, list[str]] | None = None, headings=None) -> None:
        meta = {"description": description, "units": json.dumps({"t": "s", **{c.name: c.unit for c in columns}})}
        if groups:
            meta["groups"] = json.dumps(groups)
        ch = foxglove.Channel(topic, message_encoding="cdr",
                              schema=foxglove.Schema(name=schema, encoding="ros2msg",
                                                     data=ros2msg(schema, description, columns, headings).encode()),
                              context=self._context, metadata=meta)
        # the raw channel's log(bytes, log_time): no per-message work in Python beyond the call
        self._signals[topic] = _Signals(topic, ch.base.log, ch, cols, scales, 1 + sum(c.size for c in columns))

    def _declare_json(self, topic, schema, description, json_schema: dict, units: Mapping[str, str] | None = None):
        meta = {"description": description, "units": json.dumps(dict(units or {"t": "s"}))}
        self._json[topic] = foxglove.Channel(topic, message_encoding="json", context=self._context, metadata=meta,
                                             schema=foxglove.Schema(name=schema, encoding="jsonschema",
                                                                    data=json.dumps(json_schema).encode()))

    def add_event_channel(self, channel: EventChannel) -> None:
        """Declare `channel` (its schema and topic) so that `write_message` can write to it."""
        self._declare_json(channel.topic, channel.schema, channel.description, channel.json_schema())

    def add_signal_channel(self, topic: str, schema: str, description: str, columns: Sequence[Column],
                           decimated: bool = True) -> None:
        """Declare a signal channel that `write_signals` feeds (values not from the master's rows).
        `decimated=False`: every message is kept whatever the decimation (a channel that is
        written seldom, e.g. once per period)."""
        self._declare_signals(topic, schema, description, columns)
        if not decimated:
            self._undecimated.add(topic)

    def on_rows(self, hook) -> None:
        """Call `hook(steps, t, rows)` with the rows given to `write_rows` since the last
        flush (possibly none), before each chunk is flushed and before the trace is closed:
        a channel computed from the rows writes its messages then (`write_signals`, nothing
        else of the writer).  The arrays are views of the writer's buffers: a hook copies
        what it keeps."""
        self._row_hooks.append(hook)

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        self._whole(lambda: self._call(self._w.write_metadata, name, _metadata_record(data)))

    # ------------------------------------------------------------------ messages

    def _keep(self, step_index, *arrays):
        if self.decimation > 1:
            keep = np.asarray(step_index) % self.decimation == 0
            return [a[keep] for a in arrays]
        return list(arrays)

    def _log_signals(self, ch: _Signals, t: np.ndarray, ns: list[int], values: np.ndarray,
                     scales: np.ndarray | None = None) -> None:
        """One CDR message per row: t and `values` (times `scales`), encoded in place."""
        n = len(t)
        payload = np.empty((n, 4 + 8 * ch.width), np.uint8)
        payload[:, :4] = np.frombuffer(CDR_LE, np.uint8)
        numbers = payload[:, 4:].view("<f8")  # (unaligned: numpy writes it all the same, one copy fewer)
        numbers[:, 0] = t
        if scales is None:
            numbers[:, 1:] = values
        else:
            np.multiply(values, scales, out=numbers[:, 1:])
        raw, size = payload.tobytes(), payload.shape[1]
        deque(map(ch.log, [raw[i:i + size] for i in range(0, len(raw), size)], ns), maxlen=0)
        self._pending += len(raw)
        self._last_ns = max(self._last_ns, ns[-1])

    def write_rows(self, step_index: np.ndarray, t: np.ndarray, rows: np.ndarray) -> None:
        """Rows of master signals after steps `step_index` (times `t`), consecutive with the
        ones before: kept (copied) and written with the next chunk (module docstring)."""
        n = len(t)
        if n:
            rows = np.asarray(rows, float)
            width = self._kept_rows.shape[1]
            if rows.ndim != 2 or len(rows) != n or np.shape(step_index) != (n,) or rows.shape[1] < width:
                raise ValueError(f"trace rows of shape {rows.shape} with {np.shape(step_index)} step indices: "
                                 f"expected ({n}, at least {width}) with ({n},), a column for every signal named")
            end = self._kept + n
            if end > len(self._kept_t):  # reused buffers: fresh memory every call costs more than the copy
                size = max(end, 2 * len(self._kept_t), 256)
                self._kept_steps, self._kept_t, self._kept_rows = (
                    np.concatenate([a[:self._kept], np.empty((size - self._kept,) + a.shape[1:], a.dtype)])
                    for a in (self._kept_steps, self._kept_t, self._kept_rows))
            self._kept_steps[self._kept:end], self._kept_t[self._kept:end], self._kept_rows[self._kept:end] = \
                step_index, t, rows[:, :width]
            self._kept = end
            self._pending += self._row_bytes * n
            self._last_ns = max(self._last_ns, int(np.rint(self._kept_t[end - 1] * 1e9)))
        self._maybe_flush(rows=True)

    def _encode_rows(self) -> None:
        """The kept rows into the signal channels (decimated here), the scene and the row hooks
        (which get views of the writer's buffers, valid during the call).  The rows count as
        written from the start: an exception on the way loses the rest of them, it does not
        write any of them twice."""
        k, self._kept = self._kept, 0
        step_index, t, rows = self._kept_steps[:k], self._kept_t[:k], self._kept_rows[:k]
        if k:
            all_ns = np.rint(t * 1e9).astype(np.int64)
            if self._live is not None:  # the viewer's clock at the newest row first (io/live.py)
                self._live.clock(int(all_ns[-1]))
            ts, rs, ns = self._keep(step_index, t, rows, all_ns)
            if len(ts):
                ns = ns.tolist()
                for ch in self._signals.values():
                    if ch.columns is not None:
                        self._log_signals(ch, ts, ns, rs[:, ch.columns], ch.scales)
                if self._values:
                    self._log_values(ts, rs)
            if self._scene is not None:
                self._scene.write(step_index, all_ns, rows)
        for hook in self._row_hooks:
            hook(step_index, t, rows)

    def _log_values(self, t: np.ndarray, rows: np.ndarray) -> None:
        """One /fmu/values message per row, each value as its FMI type (a String from its code)."""
        texts = self._strings
        cast = {"Real": float, "Integer": int, "Enumeration": int, "Boolean": bool, "String": lambda x: texts[int(x)]}
        columns = [(ref, rows[:, col].tolist(), cast[typ]) for ref, col, typ in self._values]
        for k, tk in enumerate(t.tolist()):
            self._json_message(VALUES_TOPIC, tk, {"t": tk, **{ref: conv(vals[k]) for ref, vals, conv in columns}})

    def write_signals(self, topic: str, step_index: np.ndarray, t: np.ndarray, values: np.ndarray) -> None:
        """Values (n x width - 1) of a channel declared with `add_signal_channel` (decimated here)."""
        ts, vs = np.asarray(t, float), np.asarray(values, float)
        if topic not in self._undecimated:
            ts, vs = self._keep(step_index, ts, vs)
        if len(ts):
            self._log_signals(self._signals[topic], ts, np.rint(ts * 1e9).astype(np.int64).tolist(), vs)
        self._maybe_flush()

    def write_event(self, t: float, source: str, action: str, command: Mapping[str, Any] | None = None) -> None:
        """An event on /controller, and the same as a line of /log."""
        msg = {"t": float(t), "source": source, "action": action}
        text = action
        if command is not None:
            msg["command"] = dict(command)
            text += f" -> {command_text(command)}"
        self._json_message(CONTROLLER_CHANNEL.topic, t, msg)
        self.write_log(t, "info", source, text)

    def write_message(self, topic: str, t: float, msg: Mapping[str, Any]) -> None:
        """One message on a channel declared with `add_event_channel` (log time: t)."""
        self._json_message(topic, t, dict(msg, t=float(t)))

    def _json_message(self, topic: str, t: float, msg: Mapping[str, Any]) -> None:
        ns = int(round(t * 1e9))
        data = json.dumps(msg).encode()
        self._json[topic].base.log(data, ns)
        self._pending += len(data)
        self._last_ns = max(self._last_ns, ns)
        self._maybe_flush()

    def write_log(self, t: float, level: str, name: str, message: str) -> None:
        """A line on /log (foxglove.Log; level: debug, info, warning, error)."""
        ns = int(round(t * 1e9))
        sec, nsec = divmod(ns, 1_000_000_000)
        self._log_channel.log(Log(timestamp=Timestamp(sec, nsec), level=LOG_LEVELS[level], name=name,
                                  message=message), log_time=ns)
        self._pending += len(message) + 32
        self._last_ns = max(self._last_ns, ns)
        self._maybe_flush()

    def close(self, status: str = "complete", error: str | None = None) -> None:
        """Write the end-of-run metadata, the summary and the index; sync and close the
        file and rename it to `path`.  If that fails (e.g. a full disk) the error is
        raised and the `.part` file stays."""
        if self.closed:
            return
        self.closed = True
        failure = None
        try:
            try:
                self._write_kept()
            except BaseException as e:  # the trace is still finished, saying so; raised again below
                failure = e
                status, error = "failed", f"writing the trace's rows: {type(e).__name__}: {e}"
            if self._stream is not None and self._stream.error is not None:
                raise self._stream.error  # the file failed: it ends with the last whole record, and stays .part
            level = {"complete": "info", "stopped": "info", "interrupted": "warning"}.get(status, "error")
            self.write_log(self._last_ns / 1e9, level, "run", f"run {status}" + (f": {error}" if error else ""))
            self.add_metadata("run_end", {"status": status, "error": error or ""})
            self._whole(lambda: self._call(self._w.close))
            if self._file is not None:
                self._stream._do(lambda: os.fsync(self._file.fileno()))
        finally:
            # a live view keeps them advertised, the last state on view, until its next run or its end
            self._live.retire(self._close_channels) if self._live is not None else self._close_channels()
            if self._file is not None:
                self._file.close()
        if self._file is not None:
            os.replace(self.part_path, self.path)
        self.finished = True
        if failure is not None:
            raise failure

    def _close_channels(self) -> None:
        if self._scene is not None:
            self._scene.close()
        for ch in list(self._signals.values()) + list(self._json.values()):
            ch.channel.close() if isinstance(ch, _Signals) else ch.close()
        self._log_channel.close()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        elif issubclass(exc_type, KeyboardInterrupt):
            self.close("interrupted", "KeyboardInterrupt")
        else:
            self.close("failed", f"{exc_type.__name__}: {exc}")


def _metadata_record(data: Mapping[str, Any]) -> dict[str, str]:
    return {str(k): v if isinstance(v, str) else json.dumps(v) for k, v in data.items()}


__all__ = ["TraceWriter"]
