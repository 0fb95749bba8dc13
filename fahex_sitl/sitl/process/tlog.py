"""The daemon's ``.tlog`` telemetry logs, MAVProxy's format: for every packet, an 8-byte big-endian µs Unix time and
then the raw packet (pymavlink ``mavutil.mavlink_connection(PATH)``, ``mavlogdump.py`` read it).

``--tlog PATH``: one file, one record per packet per direction, as MAVProxy writes it: the same message sent on
several links at once (a broadcast, or the same telemetry due on each link) is recorded once, as packed for the
first of them. ``--tlog-per-link``: one file per link instead (``PATH`` with the link's name before the suffix,
``sitl.gcs.tlog``), each with everything that link sent and received. :meth:`Tlogs.flush` after every loop
iteration (it costs nothing when nothing new was written), so that a killed process leaves a readable file.
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Callable, Sequence

__all__ = ["TlogWriter", "Tlogs", "packet_key"]


def packet_key(buf: bytes) -> bytes:
    """A packet without its sequence number, checksum and signature: equal for one message packed on two links."""
    if buf[0] == 0xFD:                  # MAVLink 2: magic len incompat compat SEQ sys comp msgid[3] payload
        return bytes(buf[:4]) + bytes(buf[5:10 + buf[1]])
    return bytes(buf[:2]) + bytes(buf[3:6 + buf[1]])     # MAVLink 1: magic len SEQ sys comp msgid payload


class TlogWriter:
    """MAVProxy ``.tlog``: for every packet, 8-byte big-endian µs Unix timestamp then the raw bytes."""

    def __init__(self, path: Path, unix_usec):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "wb")
        self._unix_usec = unix_usec
        self.packets = 0

    def write(self, buf: bytes) -> None:
        self._f.write(struct.pack(">Q", self._unix_usec()) + bytes(buf))
        self.packets += 1

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            self._f.close()


class Tlogs:
    """The tlog files of one daemon: none, one for every link, or one per link.

    Parameters
    ----------
    path : the ``--tlog`` path (None: no tlog; :attr:`active` is False).
    per_link : one file per link (named after ``path`` and the link's name) instead of one for all.
    link_names : the links' names, by link index.
    unix_usec : the clock of the records (µs since the Unix epoch).
    """

    def __init__(self, path: Path | None, per_link: bool, link_names: Sequence[str], unix_usec: Callable[[], int]):
        self.single: TlogWriter | None = None                   # one file: each packet once per direction
        self.per_link: list[TlogWriter] | None = None           # one file per link
        if path is not None and per_link:
            path = Path(path)
            self.per_link = [TlogWriter(path.with_name(f"{path.stem}.{name}{path.suffix or '.tlog'}"), unix_usec)
                             for name in link_names]
        elif path is not None:
            self.single = TlogWriter(path, unix_usec)
        self.writers = ([self.single] if self.single is not None else []) + (self.per_link or [])
        self.active = bool(self.writers)
        self._flushed = 0

    def sent(self, buf: bytes, link: int, batch: dict[bytes, int]) -> None:
        """``buf`` went out on link ``link``; ``batch`` (a dict the caller keeps for one batch of messages) tells
        the copies of one message packed for several links apart, so that the single file records it once."""
        if self.single is not None and batch.setdefault(packet_key(buf), link) == link:
            self.single.write(buf)
        if self.per_link is not None:
            self.per_link[link].write(buf)

    def received(self, buf: bytes, link: int) -> None:
        """``buf`` arrived on link ``link``."""
        if self.single is not None:
            self.single.write(buf)
        if self.per_link is not None:
            self.per_link[link].write(buf)

    def flush(self) -> None:
        """Flush the files, only if a packet was written since the last flush (no syscall per loop turn)."""
        written = sum(tl.packets for tl in self.writers)
        if written != self._flushed:
            for tl in self.writers:
                tl.flush()
            self._flushed = written

    def close(self) -> None:
        for tl in self.writers:
            tl.close()
