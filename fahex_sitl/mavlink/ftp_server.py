"""MAVLink FTP, the read-only subset PX4's clients use (docs/mavlink.md, "FTP").

Served tree (the root ``/``; PX4's ``/fs/microsd`` prefix is accepted as the same root)::

    /log/YYYY-MM-DD/HH_MM_SS.ulg     the flight logs (a real directory)
    /parameters.params               the parameters now, in QGroundControl's parameter-file format
    /mission.plan                    the mission now, as a QGroundControl plan

Opcodes: ListDirectory, ListDirectoryWithTime (as PX4 answers it: ``<type><name>\t<size>\t<mtime>`` for files and
directories, directories with size 0, the modification time in Unix seconds, 0 when unknown), OpenFileRO, ReadFile,
BurstReadFile, CalcFileCRC32, TerminateSession, ResetSessions (and None). Everything that writes (CreateFile,
WriteFile, RemoveFile, CreateDirectory, RemoveDirectory, OpenFileWO, TruncateFile, Rename) is answered NAK
``FileProtected``; an unknown opcode NAK ``UnknownCommand``. The payload
header is PX4's (``seq_number`` u16, ``session``, ``opcode``, ``size``, ``req_opcode``, ``burst_complete``, pad,
``offset`` u32, then 239 data bytes); a reply carries ``seq_number + 1``, ``req_opcode`` = the request's opcode and
ACK (128) or NAK (129) with the error code in ``data[0]``. As in PX4 there is one session (id 0): an open while it
is in use is NAK ``NoSessionsAvailable``; a file's size is fixed when it is opened.

Names are bytes, as PX4 lists and opens them: a listing carries each name's bytes (UTF-8 or not), and a request
path is the file system's bytes (decoded with :func:`os.fsdecode`).

Path confinement (:meth:`FtpServer.resolve`): the path is the data up to the first NUL; ``.`` and empty
parts are dropped; a ``..`` part is refused (NAK ``FileProtected``); the first part must name an entry of the root
(anything else, e.g. ``/etc/passwd``, is NAK ``FileNotFound``); below ``/log`` the resolved real path (symlinks
followed) must stay inside the log directory, else NAK ``FileProtected``. Listings show symlinks, like PX4 shows
anything that is not a regular file or a directory, as skip entries.

CRC32 is PX4's ``crc32part`` (the reflected 0xEDB88320 table, initial value 0, no final inversion), which MAVSDK's
``are_files_identical`` compares with.
"""

from __future__ import annotations

import math
import os
import stat
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from pymavlink.dialects.v20 import common as mavlink

__all__ = ["FtpServer", "FtpError", "px4_crc32", "unavailable", "ftp_message", "MAX_DATA", "OP", "ERR"]

MAX_DATA = 239
_HDR = struct.Struct("<HBBBBBBI")
BURST_CHUNK = 35_000          # bytes per burst before burst_complete (PX4's empirical value)
RATE_BYTES_S = 400_000.0      # wall bytes/s of burst data
_BURST_BYTES = 12_000

OP = {"None": 0, "TerminateSession": 1, "ResetSessions": 2, "ListDirectory": 3, "OpenFileRO": 4, "ReadFile": 5,
      "CreateFile": 6, "WriteFile": 7, "RemoveFile": 8, "CreateDirectory": 9, "RemoveDirectory": 10,
      "OpenFileWO": 11, "TruncateFile": 12, "Rename": 13, "CalcFileCRC32": 14, "BurstReadFile": 15,
      "ListDirectoryWithTime": 16,
      "ACK": 128, "NAK": 129}
ERR = {"None": 0, "Fail": 1, "FailErrno": 2, "InvalidDataSize": 3, "InvalidSession": 4, "NoSessionsAvailable": 5,
       "EOF": 6, "UnknownCommand": 7, "FileExists": 8, "FileProtected": 9, "FileNotFound": 10}
_WRITE_OPS = frozenset(OP[k] for k in ("CreateFile", "WriteFile", "RemoveFile", "CreateDirectory",
                                       "RemoveDirectory", "OpenFileWO", "TruncateFile", "Rename"))
_PX4_ROOT = ("fs", "microsd")


class FtpError(Exception):
    """A request that gets a NAK with ``code``."""

    def __init__(self, code: str):
        super().__init__(code)
        self.code = ERR[code]


def px4_crc32(data: bytes, crc: int = 0) -> int:
    """PX4's ``crc32part``: table CRC-32 without the pre- and post-inversion of zlib's (chainable)."""
    return (~zlib.crc32(data, (~crc) & 0xFFFFFFFF)) & 0xFFFFFFFF


@dataclass(frozen=True)
class Node:
    """A resolved path: the root, a virtual file (``name``), or a real file or directory (``path``)."""

    kind: str                   # "root", "virtual", "real"
    name: str = ""
    path: Path | None = None


@dataclass
class _Session:
    data: bytes | None          # a virtual file's snapshot
    file: Any                   # or an open real file
    size: int


class FtpServer:
    """A read-only MAVFTP server for one link.

    Parameters
    ----------
    dirs : root entries that are real directories (name -> path), e.g. ``{"log": log_dir}``.
    files : root entries that are generated files (name -> function returning the bytes).
    rate_bytes_s : burst streaming rate.
    """

    def __init__(self, dirs: dict[str, Path], files: dict[str, Callable[[], bytes]] | None = None,
                 rate_bytes_s: float = RATE_BYTES_S):
        self.dirs = {k: Path(v) for k, v in dirs.items()}
        self.files = dict(files or {})
        self.rate = float(rate_bytes_s)
        self._session: _Session | None = None
        self._burst: dict | None = None
        self._budget = 0.0
        self._last_tick = -math.inf
        self.counters: dict[str, int] = {}

    # ---- paths -----------------------------------------------------------------------------------------------------
    def resolve(self, raw: bytes) -> Node:
        """The node a request path names, or :class:`FtpError` (module docstring, "Path confinement")."""
        raw = bytes(raw).split(b"\0", 1)[0]
        text = os.fsdecode(raw)         # any bytes: a listed name that is not UTF-8 can be opened as listed
        parts = [p for p in text.split("/") if p not in ("", ".")]
        if any(p == ".." for p in parts):
            raise FtpError("FileProtected")
        if tuple(parts[:2]) == _PX4_ROOT:
            parts = parts[2:]
        if not parts:
            return Node("root")
        head, rest = parts[0], parts[1:]
        if head in self.files and not rest:
            return Node("virtual", name=head)
        base = self.dirs.get(head)
        if base is None:
            raise FtpError("FileNotFound")
        real_base = os.path.realpath(base)
        target = os.path.realpath(os.path.join(real_base, *rest))
        if os.path.commonpath([real_base, target]) != real_base:
            raise FtpError("FileProtected")
        if not os.path.exists(target):
            raise FtpError("FileNotFound")
        return Node("real", name=head, path=Path(target))

    # ---- requests --------------------------------------------------------------------------------------------------
    def handle(self, payload: bytes, now: float) -> bytes | None:
        """One request payload (251 bytes) -> the reply payload, or None when the answer is a burst stream."""
        payload = bytes(payload).ljust(12 + MAX_DATA, b"\0")
        seq, session, opcode, size, _req, _bc, _pad, offset = _HDR.unpack_from(payload, 0)
        data = payload[12:12 + MAX_DATA]
        try:
            if size > MAX_DATA:
                raise FtpError("InvalidDataSize")
            reply = self._dispatch(opcode, session, size, offset, data[:size], seq, now)
        except FtpError as err:
            self.counters["nak"] = self.counters.get("nak", 0) + 1
            return _pack(seq + 1, session, OP["NAK"], opcode, offset, bytes([err.code]))
        except OSError as err:      # the file system said no (permissions, a file gone): FailErrno, as PX4
            self.counters["nak"] = self.counters.get("nak", 0) + 1
            return _pack(seq + 1, session, OP["NAK"], opcode, offset,
                         bytes([ERR["FailErrno"], (err.errno or 0) & 0xFF]))
        if reply is None:
            return None
        return _pack(seq + 1, session, OP["ACK"], opcode, offset, reply)

    def _dispatch(self, opcode: int, session: int, size: int, offset: int, data: bytes, seq: int,
                  now: float) -> bytes | None:
        if opcode == OP["None"]:
            return b""
        if opcode in (OP["ListDirectory"], OP["ListDirectoryWithTime"]):
            return self._list(self.resolve(data), offset, with_time=opcode == OP["ListDirectoryWithTime"])
        if opcode == OP["OpenFileRO"]:
            return self._open(self.resolve(data))
        if opcode == OP["CalcFileCRC32"]:
            return struct.pack("<I", self._crc(self.resolve(data)))
        if opcode == OP["ReadFile"]:
            return self._read(session, offset, size)
        if opcode == OP["BurstReadFile"]:
            self._check_session(session)
            self._burst = {"offset": offset, "seq": (seq + 1) & 0xFFFF, "sent": 0, "session": session}
            return None
        if opcode == OP["TerminateSession"]:
            self._check_session(session)
            self._close()
            return b""
        if opcode == OP["ResetSessions"]:
            self._close()
            return b""
        if opcode in _WRITE_OPS:
            raise FtpError("FileProtected")
        raise FtpError("UnknownCommand")

    def _check_session(self, session: int) -> None:
        if session != 0 or self._session is None:
            raise FtpError("InvalidSession")

    def _close(self) -> None:
        if self._session is not None and self._session.file is not None:
            self._session.file.close()
        self._session, self._burst = None, None

    def _entries(self, node: Node, with_time: bool = False) -> list[bytes]:
        def item(kind: str, name: str | bytes, size: int = 0, mtime: float = 0.0) -> bytes:
            raw = os.fsencode(name)         # the name's bytes, whatever they are (PX4 lists names as bytes)
            if with_time:
                return kind.encode() + raw + f"\t{size}\t{int(mtime)}".encode()
            return kind.encode() + raw + (f"\t{size}".encode() if kind == "F" else b"")

        if node.kind == "virtual":
            raise FtpError("FileNotFound")      # a file, not a directory
        if node.kind == "root":
            out = [item("D", name, 0, _mtime(path)) for name, path in sorted(self.dirs.items())]
            return out + [item("F", name, len(self.files[name]())) for name in sorted(self.files)]
        if not node.path.is_dir():
            raise FtpError("FileNotFound")
        out = []
        with os.scandir(os.fsencode(node.path)) as it:     # bytes names: a name that is not UTF-8 is listed too
            entries = sorted(it, key=lambda e: e.name)
        for entry in entries:
            name = entry.name
            if entry.is_symlink():
                out.append(b"S")
            elif entry.is_dir(follow_symlinks=False):
                st = entry.stat(follow_symlinks=False)
                out.append(b"S" if name.startswith(b".") else item("D", name, 0, st.st_mtime))
            elif entry.is_file(follow_symlinks=False):
                st = entry.stat(follow_symlinks=False)
                out.append(item("F", name, st.st_size, st.st_mtime))
            else:
                out.append(b"S")
        return out

    def _list(self, node: Node, offset: int, with_time: bool = False) -> bytes:
        entries = self._entries(node, with_time)
        if offset > 0 and offset >= len(entries) or (offset == 0 and not entries):
            raise FtpError("EOF")
        out = b""
        for e in entries[offset:]:
            if len(out) + len(e) + 1 > MAX_DATA:
                break
            out += e + b"\0"
        return out

    def _open(self, node: Node) -> bytes:
        if self._session is not None:
            raise FtpError("NoSessionsAvailable")
        if node.kind == "virtual":
            blob = self.files[node.name]()
            self._session = _Session(blob, None, len(blob))
        elif node.kind == "real" and stat.S_ISREG(os.stat(node.path).st_mode):
            f = open(node.path, "rb")       # an OSError is NAK FailErrno (handle)
            self._session = _Session(None, f, os.fstat(f.fileno()).st_size)
        else:
            raise FtpError("FileNotFound")
        return struct.pack("<I", self._session.size)

    def _chunk(self, offset: int, n: int = MAX_DATA) -> bytes:
        s = self._session
        if offset >= s.size:
            raise FtpError("EOF")
        n = min(n, s.size - offset)
        if s.data is not None:
            return s.data[offset:offset + n]
        s.file.seek(offset)
        return s.file.read(n)

    def _read(self, session: int, offset: int, size: int) -> bytes:
        self._check_session(session)
        return self._chunk(offset)

    def _crc(self, node: Node) -> int:
        if node.kind == "virtual":
            return px4_crc32(self.files[node.name]())
        if node.kind != "real" or not node.path.is_file():
            raise FtpError("FileNotFound")
        crc = 0
        with open(node.path, "rb") as f:
            while block := f.read(1 << 16):
                crc = px4_crc32(block, crc)
        return crc

    # ---- burst streaming -------------------------------------------------------------------------------------------
    def busy(self) -> bool:
        return self._burst is not None

    def tick(self, now: float) -> list[bytes]:
        """The burst packets the byte budget allows now (the last of a burst has ``burst_complete`` set)."""
        if self._burst is None:
            self._last_tick = now
            return []
        self._budget = min(self._budget + max(0.0, now - self._last_tick) * self.rate, _BURST_BYTES)
        self._last_tick = now
        out = []
        b = self._burst
        while self._burst is not None and self._budget > 0:
            seq, offset = b["seq"], b["offset"]
            b["seq"] = (seq + 1) & 0xFFFF
            try:
                chunk = self._chunk(offset)
            except (FtpError, OSError) as err:      # EOF (or a read error): the burst ends with a NAK, as in PX4
                code = bytes([err.code]) if isinstance(err, FtpError) else bytes([ERR["FailErrno"], (err.errno or 0)
                                                                                 & 0xFF])
                out.append(_pack(seq, 0, OP["NAK"], OP["BurstReadFile"], offset, code))
                self._burst = None
                break
            b["offset"] += len(chunk)
            b["sent"] += len(chunk)
            last = b["offset"] >= self._session.size or b["sent"] >= BURST_CHUNK
            out.append(_pack(seq, 0, OP["ACK"], OP["BurstReadFile"], offset, chunk, burst_complete=last))
            self._budget -= len(chunk) + 12
            if last:
                self._burst = None
        return out


def _mtime(path: Path) -> float:
    try:
        return os.stat(path).st_mtime
    except OSError:
        return 0.0


def _pack(seq: int, session: int, opcode: int, req_opcode: int, offset: int, data: bytes,
          burst_complete: bool = False) -> bytes:
    data = bytes(data)[:MAX_DATA]
    return _HDR.pack(seq & 0xFFFF, session & 0xFF, opcode, len(data), req_opcode & 0xFF, int(burst_complete), 0,
                     offset & 0xFFFFFFFF) + data.ljust(MAX_DATA, b"\0")


def unavailable(payload: bytes) -> bytes | None:
    """The NAK of a vehicle that serves no files, for a request ``payload``: OpenFileRO ``FileNotFound``, anything
    else ``UnknownCommand`` (MAVProxy then falls back to PARAM_REQUEST_LIST at once); None for a payload too short
    to hold a header."""
    if len(payload) < _HDR.size:
        return None
    seq, session, opcode = struct.unpack_from("<HBB", payload, 0)
    err = ERR["FileNotFound"] if opcode == OP["OpenFileRO"] else ERR["UnknownCommand"]
    return _pack(seq + 1, session, OP["NAK"], opcode, 0, bytes([err]))


def ftp_message(payload: bytes, target: tuple[int, int]) -> Any:
    """A FILE_TRANSFER_PROTOCOL message carrying ``payload`` to ``target`` (system, component)."""
    return mavlink.MAVLink_file_transfer_protocol_message(0, target[0], target[1], list(payload))
