"""The flight-log protocol: ``LOG_REQUEST_LIST`` / ``LOG_ENTRY``, ``LOG_REQUEST_DATA`` / ``LOG_DATA``, ``LOG_ERASE``
and ``LOG_REQUEST_END``, as PX4's ``mavlink_log_handler`` serves them (docs/mavlink.md, "Flight logs").

- The logs are the ``*.ulg`` files in the dated directories of the log directory (``LOG_DIR/YYYY-MM-DD/``), in
  name order (chronological); ids are 0-based, as PX4's. ``LOG_REQUEST_LIST`` takes a snapshot of that list (PX4's
  ``logdata.txt``) that the ids of later requests refer to; it is answered with one ``LOG_ENTRY`` per log in
  ``[start, end]`` (clamped to the logs there are), or, with no log, a single entry with ``num_logs`` 0.
- ``LOG_REQUEST_DATA`` streams ``LOG_DATA`` (90 bytes each, ``count`` < 90 only at the end of the file) from
  ``ofs`` for ``count`` bytes; a request for an unknown id is ignored, as PX4 does. A request without a listing
  first lists (PX4 ignores it).
- ``LOG_ERASE`` deletes every log but the one being written; ``LOG_REQUEST_END`` stops a transfer.
- The entries and the data are streamed at a bounded byte rate (PX4 sends what its link's buffer takes), from the
  protocol timer :meth:`LogServer.tick`.
"""

from __future__ import annotations

import calendar
import math
import time
from pathlib import Path
from typing import Any, Callable

from pymavlink.dialects.v20 import common as mavlink

__all__ = ["LogServer", "list_logs", "LOG_DATA_LEN", "RATE_BYTES_S"]

LOG_DATA_LEN = 90
RATE_BYTES_S = 300_000.0     # wall bytes/s of log data per link (about 3300 LOG_DATA/s)
_BURST_BYTES = 9_000         # most data one tick may send after a pause


def list_logs(log_dir: Path) -> list[Path]:
    """The ``*.ulg`` files of ``LOG_DIR/*/`` in name order (PX4's layout; symlinks are not followed)."""
    root = Path(log_dir)
    if not root.is_dir():
        return []
    out = []
    for day in sorted(root.iterdir()):
        if day.is_dir() and not day.is_symlink():
            out += [f for f in sorted(day.iterdir()) if f.suffix == ".ulg" and f.is_file() and not f.is_symlink()]
    return out


def _utc_of(path: Path) -> int:
    """UTC seconds of a log from its name (``YYYY-MM-DD/HH_MM_SS[_n].ulg``), else its modification time."""
    try:
        stamp = time.strptime(f"{path.parent.name} {path.stem[:8]}", "%Y-%m-%d %H_%M_%S")
        return int(calendar.timegm(stamp))
    except ValueError:
        try:
            return int(path.stat().st_mtime)
        except OSError:
            return 0


class LogServer:
    """Serve the logs of ``log_dir`` on one link.

    Parameters
    ----------
    log_dir : the log directory.
    active : returns the path of the log being written (never erased), or None.
    sync : called before a listing or a data request (the logger flushes the log it is writing).
    rate_bytes_s : streaming rate.
    """

    def __init__(self, log_dir: str | Path, active: Callable[[], Path | None] = lambda: None,
                 sync: Callable[[], None] = lambda: None, rate_bytes_s: float = RATE_BYTES_S):
        self.log_dir = Path(log_dir)
        self.active = active
        self.sync = sync
        self.rate = float(rate_bytes_s)
        self._logs: list[Path] | None = None
        self._list_next = self._list_last = -1     # entries still to send
        self._peer: tuple[int, int] = (0, 0)
        self._file = None
        self._file_id = -1
        self._size = 0
        self._ofs = self._remaining = 0
        self._budget = 0.0
        self._last_tick = -math.inf
        self.counters: dict[str, int] = {}

    def _count(self, key: str) -> None:
        self.counters[key] = self.counters.get(key, 0) + 1

    # ---- requests ------------------------------------------------------------------------------------------------
    def handle(self, msg: Any, now: float) -> list:
        """One request; the answers come from :meth:`tick`."""
        try:
            self._handle(msg)
        except OSError:       # an unreadable log directory: no logs (the vehicle keeps going)
            self._count("log_os_errors")
            self._stop_data()
            self._logs = []
            if msg.get_type() == "LOG_REQUEST_LIST":
                self._list_next = self._list_last = 0      # the "no logs" entry
        return []

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        self._peer = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        if kind in ("LOG_REQUEST_LIST", "LOG_REQUEST_DATA"):
            self.sync()
        if kind == "LOG_REQUEST_LIST":
            self._stop_data()
            self._logs = list_logs(self.log_dir)
            n = len(self._logs)
            start, end = int(msg.start), int(msg.end)
            if n == 0:
                self._list_next, self._list_last = 0, 0
            else:
                self._list_next, self._list_last = min(start, n - 1), min(end, n - 1)
                if self._list_last < self._list_next:
                    self._list_last = self._list_next
        elif kind == "LOG_REQUEST_DATA":
            self._request_data(int(msg.id), int(msg.ofs), int(msg.count))
        elif kind == "LOG_ERASE":
            self._erase()
        elif kind == "LOG_REQUEST_END":
            self._stop_data()
            self._list_next = self._list_last = -1
            self._logs = None

    def _request_data(self, log_id: int, ofs: int, count: int) -> None:
        if self._logs is None:
            self._logs = list_logs(self.log_dir)
        self._list_next = self._list_last = -1     # a data request ends a listing (PX4)
        if not 0 <= log_id < len(self._logs):
            self._count("log_data_bad_id")
            return
        if log_id != self._file_id or self._file is None:
            self._stop_data()
            try:
                self._file = open(self._logs[log_id], "rb")
            except OSError:
                self._count("log_open_failed")
                return
            self._file_id = log_id
        try:
            self._size = self._logs[log_id].stat().st_size
        except OSError:
            self._size = 0
        self._ofs = max(0, ofs)
        self._remaining = max(0, min(count, self._size - self._ofs))
        if self._remaining == 0:     # past the end: one empty LOG_DATA says so
            self._remaining = -1

    def _stop_data(self) -> None:
        if self._file is not None:
            self._file.close()
        self._file, self._file_id, self._remaining = None, -1, 0

    def _erase(self) -> None:
        self._stop_data()
        self._list_next = self._list_last = -1
        self._logs = None
        keep = self.active()
        keep = keep.resolve() if keep is not None else None
        for f in list_logs(self.log_dir):
            if keep is not None and f.resolve() == keep:
                continue
            try:
                f.unlink()
            except OSError:
                self._count("log_erase_failed")
        for day in self.log_dir.iterdir() if self.log_dir.is_dir() else ():
            if day.is_dir() and not day.is_symlink():
                try:
                    day.rmdir()       # only if now empty
                except OSError:
                    pass

    # ---- streaming -------------------------------------------------------------------------------------------------
    def busy(self) -> bool:
        return self._list_next >= 0 or self._remaining != 0

    def tick(self, now: float) -> list:
        """The entries and data that the byte budget allows now."""
        if not self.busy():
            self._last_tick = now
            return []
        self._budget = min(self._budget + max(0.0, now - self._last_tick) * self.rate, _BURST_BYTES)
        self._last_tick = now
        out = []
        while self._list_next >= 0 and self._budget > 0:
            out.append(self._entry(self._list_next))
            self._budget -= 14
            if self._list_next >= self._list_last:
                self._list_next = self._list_last = -1
            else:
                self._list_next += 1
        while self._remaining != 0 and self._budget > 0:
            out.append(self._data())
            self._budget -= LOG_DATA_LEN
        return out

    def _entry(self, i: int) -> Any:
        logs = self._logs or []
        if not logs:
            return mavlink.MAVLink_log_entry_message(0, 0, 0, 0, 0)
        path = logs[i]
        try:
            size = path.stat().st_size
        except OSError:
            size = 0
        return mavlink.MAVLink_log_entry_message(i, len(logs), self._list_last, _utc_of(path), size)

    def _data(self) -> Any:
        ofs = self._ofs
        data = b""
        if self._remaining > 0 and self._file is not None:
            try:
                self._file.seek(ofs)
                data = self._file.read(min(LOG_DATA_LEN, self._remaining))
            except OSError:
                data = b""
        self._ofs += len(data)
        self._remaining = self._remaining - len(data) if self._remaining > 0 else 0
        if len(data) < LOG_DATA_LEN and self._remaining > 0:    # the file ended early (truncated under us)
            self._remaining = 0
        return mavlink.MAVLink_log_data_message(max(self._file_id, 0), ofs, len(data),
                                                list(data.ljust(LOG_DATA_LEN, b"\0")))
