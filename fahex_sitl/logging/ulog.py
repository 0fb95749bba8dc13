"""A PX4 ULog writer: the file format of PX4's logger, version 1 (docs/mavlink.md, "Flight logs").

The layout:

- a 16-byte header: the magic ``ULog\\x01\\x12\\x35``, the version byte 1 and the start time (µs, uint64);
- the definitions: the flag bits (``B``, first), the message formats (``F``), information (``I``) and the
  parameters (``P``);
- the data: subscriptions (``A``), the data records (``D``), log strings (``L``) and sync markers (``S``).

Every message is ``uint16 size, uint8 type, payload`` (little-endian). A topic is declared with :meth:`add_topic`
(its fields as ``(type, name)`` pairs; the first must be ``uint64_t timestamp``, as the specification requires) and
written with :meth:`write`; the fields are packed in declaration order without padding, so a reader needs no
alignment rules. The writer owns no policy (which topics, how often): see :mod:`fahex_sitl.logging.flight_log`.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Sequence

import numpy as np

__all__ = ["ULogWriter", "Topic", "ULOG_MAGIC", "SYNC_MAGIC", "TYPE_CODES", "NUMPY_TYPES"]

ULOG_MAGIC = b"ULog\x01\x12\x35"
SYNC_MAGIC = bytes([0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12])

#: ULog field types -> struct codes (little-endian, no padding)
TYPE_CODES = {"int8_t": "b", "uint8_t": "B", "int16_t": "h", "uint16_t": "H", "int32_t": "i", "uint32_t": "I",
              "int64_t": "q", "uint64_t": "Q", "float": "f", "double": "d", "bool": "?", "char": "c"}
#: write buffer: one write syscall per 64 KiB (about 5 s of a flight log), not per 8 KiB
_BUFFER_BYTES = 1 << 16
#: log levels of ``L`` messages (the syslog levels, as ASCII digits)
LOG_LEVELS = {"EMERG": 0, "ALERT": 1, "CRIT": 2, "ERR": 3, "WARNING": 4, "NOTICE": 5, "INFO": 6, "DEBUG": 7}


def _field(spec: str) -> tuple[str, int]:
    """``"float[4]"`` -> (``"float"``, 4); ``"float"`` -> (``"float"``, 0)."""
    if spec.endswith("]"):
        base, _, n = spec[:-1].partition("[")
        count = int(n)
        if count < 1:
            raise ValueError(f"array length must be >= 1: {spec!r}")
        return base, count
    return spec, 0


#: ULog field types -> numpy types (little-endian; a ``char[N]`` string has no numpy column here)
NUMPY_TYPES = {"int8_t": "i1", "uint8_t": "u1", "int16_t": "<i2", "uint16_t": "<u2", "int32_t": "<i4",
               "uint32_t": "<u4", "int64_t": "<i8", "uint64_t": "<u8", "float": "<f4", "double": "<f8", "bool": "?"}
_HEADER_FIELDS = [("_msg_size", "<u2"), ("_msg_type", "u1"), ("_msg_id", "<u2")]


@dataclass(frozen=True)
class Topic:
    """A subscribed message: its id in the file, its packer and its value count (an array field counts once per
    element, a ``char[N]`` string once), and the numpy record of one whole ``D`` message (None when a field is a
    string), with which :meth:`records` packs many samples at once."""

    name: str
    msg_id: int
    packer: struct.Struct       # the whole ``D`` message: header (size, type, msg_id), then the fields
    n_values: int
    header: tuple[int, int, int]   # (payload size, ord("D"), msg_id)
    dtype: np.dtype | None = None  # the same message as a packed numpy record (fields by name)

    def records(self, columns: Sequence) -> np.ndarray:
        """``D`` messages of many samples at once: one column per field, in field order (an array field's column
        has one row per sample and one column per element; a scalar broadcasts). Returns the packed records
        (``.tobytes()`` is what :meth:`ULogWriter.write_raw` takes)."""
        if self.dtype is None:
            raise TypeError(f"topic {self.name!r} has a string field: write it with ULogWriter.write")
        n = len(columns[0])
        rec = np.empty(n, self.dtype)
        rec["_msg_size"], rec["_msg_type"], rec["_msg_id"] = self.header
        names = self.dtype.names[len(_HEADER_FIELDS):]
        if len(columns) != len(names):
            raise ValueError(f"topic {self.name!r}: {len(columns)} columns for {len(names)} fields")
        for name, col in zip(names, columns):
            rec[name] = col
        return rec


class ULogWriter:
    """Write one ULog file.

    Parameters
    ----------
    path : the file (its directory must exist).
    start_us : the header's timestamp (µs, the clock of the data records).

    Order of use: :meth:`add_topic`, :meth:`add_info`, :meth:`add_param` (the definitions), then :meth:`write` and
    :meth:`log` (the data; the first data call ends the definitions); :meth:`close` at the end.
    """

    def __init__(self, path: str | Path, start_us: int):
        self.path = Path(path)
        self._f: BinaryIO = open(self.path, "wb", buffering=_BUFFER_BYTES)
        self._f.write(ULOG_MAGIC + bytes([1]) + struct.pack("<Q", int(start_us)))
        # flag bits: no compat/incompat flags, no appended data
        self._msg(b"B", bytes(8) + bytes(8) + struct.pack("<3Q", 0, 0, 0))
        self._topics: dict[str, Topic] = {}
        self._formats: set[str] = set()
        self._in_data = False
        self.bytes_written = self._f.tell()

    # ---- definitions ---------------------------------------------------------------------------------------------
    def _msg(self, kind: bytes, payload: bytes) -> None:
        if len(payload) > 0xFFFF:
            raise ValueError(f"ULog message of {len(payload)} bytes (at most 65535)")
        self._f.write(struct.pack("<HB", len(payload), kind[0]) + payload)

    def _definitions_only(self, what: str) -> None:
        if self._in_data:
            raise RuntimeError(f"{what} after the first data record (definitions come first)")

    def add_topic(self, name: str, fields: Sequence[tuple[str, str]]) -> Topic:
        """Declare a message format and subscribe to it (multi id 0). ``fields``: ``(type, name)`` with ULog types
        (``float``, ``uint8_t``, ``float[3]``, ``bool``, ...)."""
        self._definitions_only("add_topic")
        if not name or not all(c.isalnum() or c == "_" for c in name):
            raise ValueError(f"bad topic name {name!r}")
        if name in self._topics:
            raise ValueError(f"topic {name!r} declared twice")
        if not fields or fields[0] != ("uint64_t", "timestamp"):
            raise ValueError(f"topic {name!r}: the first field must be ('uint64_t', 'timestamp')")
        codes, n_values = ["<HBH"], 0
        for ftype, fname in fields:
            base, count = _field(ftype)
            if base not in TYPE_CODES:
                raise ValueError(f"topic {name!r}: unknown field type {ftype!r}")
            if base == "char":      # a string: one bytes value, zero-padded
                codes.append(f"{max(count, 1)}s")
                n_values += 1
            else:
                codes.append(f"{count}{TYPE_CODES[base]}" if count else TYPE_CODES[base])
                n_values += max(count, 1)
        fmt = f"{name}:" + "".join(f"{t} {n};" for t, n in fields)
        self._msg(b"F", fmt.encode())
        self._formats.add(name)
        packer = struct.Struct("".join(codes))
        msg_id = len(self._topics)
        dtype = None
        if all(_field(t)[0] != "char" for t, _ in fields):
            dtype = np.dtype(_HEADER_FIELDS + [(n, NUMPY_TYPES[_field(t)[0]], (_field(t)[1],)) if _field(t)[1]
                                               else (n, NUMPY_TYPES[t]) for t, n in fields])
            assert dtype.itemsize == packer.size, (name, dtype.itemsize, packer.size)
        topic = Topic(name, msg_id, packer, n_values, (packer.size - 3, ord("D"), msg_id), dtype)
        self._topics[name] = topic
        return topic

    def _key_value(self, kind: bytes, ftype: str, key: str, value) -> None:
        self._definitions_only("info and parameters")
        if ftype == "char[]":
            data = str(value).encode()
            ftype = f"char[{len(data)}]"
        else:
            data = struct.pack("<" + TYPE_CODES[ftype], value)
        k = f"{ftype} {key}".encode()
        self._msg(kind, bytes([len(k)]) + k + data)

    def add_info(self, key: str, value, ftype: str = "char[]") -> None:
        """An information message (``I``): a string by default, else ``ftype`` (``int32_t``, ``uint64_t``, ...)."""
        self._key_value(b"I", ftype, key, value)

    def add_param(self, name: str, value: float | int, is_int: bool) -> None:
        """A parameter (``P``): ``int32_t`` or ``float``, as PX4 logs them."""
        self._key_value(b"P", "int32_t" if is_int else "float", name, int(value) if is_int else float(value))

    # ---- data ------------------------------------------------------------------------------------------------------
    def _start_data(self) -> None:
        if self._in_data:
            return
        self._in_data = True
        for t in self._topics.values():
            self._msg(b"A", struct.pack("<BH", 0, t.msg_id) + t.name.encode())
        self._f.write(struct.pack("<HB", len(SYNC_MAGIC), ord("S")) + SYNC_MAGIC)

    def write(self, topic: Topic, values: Sequence) -> None:
        """One data record of ``topic`` (``values`` flat, in field order, arrays expanded; timestamp first)."""
        if not self._in_data:
            self._start_data()
        self._f.write(topic.packer.pack(*topic.header, *values))

    def write_raw(self, data: bytes) -> None:
        """Data records already packed (:meth:`Topic.records`), written as they are."""
        if not self._in_data:
            self._start_data()
        self._f.write(data)

    def log(self, level: str | int, text: str, timestamp_us: int) -> None:
        """A logged string (``L``), as PX4's console messages appear in a log."""
        if not self._in_data:
            self._start_data()
        lvl = LOG_LEVELS.get(level, 6) if isinstance(level, str) else max(0, min(int(level), 7))
        self._msg(b"L", bytes([ord("0") + lvl]) + struct.pack("<Q", int(timestamp_us)) + text.encode()[:1000])

    def sync(self) -> None:
        """A sync marker (lets a reader resynchronise after a damaged part)."""
        if not self._in_data:
            self._start_data()
        self._f.write(struct.pack("<HB", len(SYNC_MAGIC), ord("S")) + SYNC_MAGIC)

    def flush(self) -> None:
        self._f.flush()
        self.bytes_written = self._f.tell()

    def close(self) -> None:
        if not self._f.closed:
            if not self._in_data:
                self._start_data()
            self._f.flush()
            self.bytes_written = self._f.tell()
            self._f.close()

    @property
    def closed(self) -> bool:
        return self._f.closed
