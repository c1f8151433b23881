"""The trace's MCAP file while it is written: `<path>.part`, finished chunks flushed when
full or due, a failed write cut back to the end of the last whole record.

The writer writes into `<path>.part` (e.g. trace.mcap.part): the header and the metadata
first, then finished chunks (uncompressed, `COMPRESSION` in io/trace.py) at least every `flush_seconds` of wall time (and
whenever `chunk_size` bytes of messages have piled up), so a run that is killed leaves
a `.part` file readable up to the last flushed chunk.  Chunks are kept in memory until
flushed (the MCAP writer never writes or seeks while a message is logged), so a full
disk shows as an OSError naming the file from `write_rows`, `write_event` or `close`;
the file is then cut back to the end of the last whole record (readable up to there, as
a killed run's) and nothing more is written to it.
"""
from __future__ import annotations

import os
import time as _time
from pathlib import Path


class _NamedStream:
    """The trace file as the MCAP writer sees it.  A failed write (e.g. a full disk) is
    kept, naming the file, for the writer to raise: the Rust writer reports only that
    it failed."""

    def __init__(self, f, path: Path):
        self._f, self._path = f, path
        self.error: OSError | None = None

    def _do(self, op, *args):
        try:
            return op(*args)
        except OSError as e:
            if e.filename is None and e.errno is not None:
                e = OSError(e.errno, e.strerror, str(self._path))
            if self.error is None:
                self.error = e
            raise e

    def write(self, data) -> int:
        return self._do(self._f.write, data)

    def seek(self, offset: int, whence: int = 0) -> int:
        return self._do(self._f.seek, offset, whence)

    def flush(self) -> None:
        self._do(self._f.flush)

    def tell(self) -> int:
        return self._f.tell()


class ChunkedMcapFile:
    """The file side of `TraceWriter`: flushing its chunks and failing cleanly.  A base
    class: the writer opens the file and foxglove's MCAP writer (`_file`, `_stream`, `_w`),
    keeps the rows (`_kept`, `_encode_rows`) and counts the bytes (`_pending`)."""

    def _call(self, fn, *args):
        """A call into the MCAP writer; a failed write to the file raises its OSError."""
        try:
            out = fn(*args)
        except RuntimeError as e:
            if self._stream.error is not None:
                raise self._stream.error from e
            raise
        if self._stream.error is not None:
            raise self._stream.error
        return out

    def flush(self) -> None:
        """Write the rows kept so far and flush the chunk to the file now."""
        self._flush()

    def _flush(self) -> None:
        self._write_kept()
        self._whole(lambda: self._call(self._w.flush))
        self._pending = 0
        self._last_flush = _time.monotonic()

    def _whole(self, write):
        """`write()`, which writes whole records to the file; if the file fails under it (a
        full disk) the file is cut back to where it started, so that it ends with whole
        records, and the error raised (the writer then writes nothing more).  Without a file
        (a live view alone) nothing is written."""
        if self._file is None:
            return None
        if self._stream.error is not None:
            raise self._stream.error
        start = self._file.tell()
        try:
            return write()
        except OSError:
            if self._stream.error is not None:
                try:
                    os.ftruncate(self._file.fileno(), start)
                    self._file.seek(start)
                except OSError:
                    pass
            raise

    def _write_kept(self) -> None:
        if self._encoding:  # (a hook's write_signals, or a flush from within a hook)
            return
        self._encoding = True
        try:
            self._encode_rows()
        finally:
            self._encoding = False

    def _maybe_flush(self, rows: bool = False) -> None:
        """Flush a chunk when one is full or due.  Only `write_rows` (rows=True) flushes
        while rows are kept: the events' calls, which may come from inside a step or a
        Ctrl-C's reach, never run the rows' encoding."""
        if self._encoding or (self._kept and not rows):
            return
        if (rows and self._first_rows) or self._pending >= self.chunk_size \
                or _time.monotonic() - self._last_flush >= self.flush_seconds:
            self._first_rows = self._first_rows and not rows
            self._flush()

    @property
    def current_path(self) -> Path:
        """Where the trace is on disk now: `path` once closed, else `<path>.part` (None: no file)."""
        return self.path if self.finished else self.part_path

    finished = False  # closed and renamed to `path`
