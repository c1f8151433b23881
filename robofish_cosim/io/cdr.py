"""ROS 2 CDR messages of a fixed layout, encoded for a batch at once with numpy.

A message whose strings and sequence lengths never change (the trace's /tf: six
transforms between named frames; /joint_states: four named joints) has every field at
the same byte offset in every message.  `CdrLayout` lays such a message out once, as
plain little-endian CDR (XCDR1, the encoding of ROS 2 and of mcap-ros2-support: each
primitive aligned to its size from the end of the 4-byte encapsulation header, a string
as a uint32 length with its NUL then its bytes), and `encode` writes n messages from n
values per field in a few numpy calls: what costs the trace is the Python work per
message (BENCHMARKS.md, "Trace"), and this leaves one bytes object per message.
"""
from __future__ import annotations

import numpy as np

CDR_LE = b"\x00\x01\x00\x00"  # encapsulation header of little-endian plain CDR (ROS 2)


class CdrLayout:
    """A fixed CDR message built field by field, in the order of its schema."""

    def __init__(self):
        self._body = bytearray()  # the message after the encapsulation header, constants filled in
        self._fields: dict[str, list[tuple[int, np.dtype]]] = {}  # name -> (offset in the message, type) of its slots
        self._scatter_cache: dict | None = None

    def _slot(self, fmt: str) -> tuple[int, np.dtype]:
        dtype = np.dtype(fmt)
        self._body += bytes(-len(self._body) % dtype.itemsize)  # aligned to its size
        offset = len(CDR_LE) + len(self._body)
        self._body += bytes(dtype.itemsize)
        return offset, dtype

    def field(self, fmt: str, name: str) -> None:
        """A primitive (numpy format: '<f8', '<i4', '<u4') filled from the column `name`
        when encoding; one column may fill several fields (e.g. one stamp for six transforms)."""
        self._fields.setdefault(name, []).append(self._slot(fmt))
        self._scatter_cache = None

    def constant(self, fmt: str, value) -> None:
        """A primitive that every message has with the same value."""
        offset, dtype = self._slot(fmt)
        start = offset - len(CDR_LE)
        self._body[start:start + dtype.itemsize] = np.array(value, dtype).tobytes()

    def string(self, text: str) -> None:
        data = text.encode() + b"\0"
        self.constant("<u4", len(data))
        self._body += data

    @property
    def size(self) -> int:
        return len(CDR_LE) + len(self._body)

    def encode(self, columns: dict[str, np.ndarray]) -> list[bytes]:
        """n messages, one bytes object each, from n values of every named field."""
        if set(columns) != set(self._fields):
            raise ValueError(f"CDR columns {sorted(columns)} do not match the layout's {sorted(self._fields)}")
        n = len(next(iter(columns.values())))
        out = np.empty((n, self.size), np.uint8)
        out[:] = np.frombuffer(CDR_LE + bytes(self._body), np.uint8)
        for dtype, (names, source, target) in self._scatter().items():
            block = np.empty((n, len(names)), dtype)  # the columns of one type side by side, then their bytes
            for i, name in enumerate(names):
                block[:, i] = columns[name]
            out[:, target] = block.view(np.uint8)[:, source]
        raw, size = out.tobytes(), self.size
        return [raw[i:i + size] for i in range(0, len(raw), size)]

    def _scatter(self) -> dict:
        """Per type: its column names, and which bytes of their block go to which bytes of
        a message (the fields in a few numpy calls, not one each)."""
        if self._scatter_cache is None:
            groups: dict = {}
            for name, slots in self._fields.items():
                for offset, dtype in slots:
                    names, source, target = groups.setdefault(dtype, ([], [], []))
                    if name not in names:
                        names.append(name)
                    source.append(names.index(name) * dtype.itemsize + np.arange(dtype.itemsize))
                    target.append(offset + np.arange(dtype.itemsize))
            self._scatter_cache = {d: (names, np.concatenate(src), np.concatenate(tgt))
                                   for d, (names, src, tgt) in groups.items()}
        return self._scatter_cache
