"""The vehicle's file services on every link: flight logs (``LOG_*``) and MAVFTP (docs/mavlink.md, "Flight logs",
"FTP").

:class:`FileServices` is what :class:`~.mavlink_vehicle.MavlinkVehicle` calls for the messages in :data:`MESSAGES`
and from its protocol timer; it keeps one :class:`~fahex_sitl.mavlink.log_server.LogServer` and one
:class:`~fahex_sitl.mavlink.ftp_server.FtpServer` per link (a transfer on one link never disturbs another, as PX4
runs one handler per MAVLink instance). The FTP root serves the log directory, the parameters (QGroundControl's
``.params`` format) and the mission (a QGroundControl ``.plan``). A vehicle without file services answers every
FTP request with a NAK (:func:`ftp_unavailable`: OpenFileRO FileNotFound, others UnknownCommand), so MAVProxy falls
back to PARAM_REQUEST_LIST at once.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

from ...mavlink.command_server import Out
from ...mavlink.ftp_server import FtpServer, ftp_message, unavailable
from ...mavlink.log_server import LogServer
from .context import VehicleContext

__all__ = ["FileServices", "MESSAGES", "params_file", "ftp_unavailable"]

MESSAGES = frozenset({"LOG_REQUEST_LIST", "LOG_REQUEST_DATA", "LOG_ERASE", "LOG_REQUEST_END",
                      "FILE_TRANSFER_PROTOCOL"})


def ftp_unavailable(ctx: VehicleContext, msg: Any, now: float, link: int) -> list[Out]:
    """FILE_TRANSFER_PROTOCOL without file services: the NAK of :func:`~fahex_sitl.mavlink.ftp_server.unavailable`."""
    if not ctx.for_us(msg):
        return []
    reply = unavailable(bytes(bytearray(msg.payload)))
    if reply is None:
        return []
    ctx.counters["ftp_nak"] += 1
    return [Out(link, ftp_message(reply, (msg.get_srcSystem(), msg.get_srcComponent())))]


def params_file(store, sysid: int, compid: int = 1) -> bytes:
    """The parameters in QGroundControl's parameter-file format (tab-separated: sysid, compid, name, value, type)."""
    lines = [f"# Onboard parameters for Vehicle {sysid}", "#", "# Stack: PX4 Pro", "# Vehicle: Multi-Rotor", "#",
             "# Vehicle-Id Component-Id Name Value Type"]
    for name in store:
        spec = store.spec(name)
        value = store[name]
        text = f"{int(value)}" if spec.param_type == 6 else f"{float(value):.18f}"
        lines.append(f"{sysid}\t{compid}\t{name}\t{text}\t{spec.param_type}")
    return ("\n".join(lines) + "\n").encode()


class FileServices:
    """Log and FTP servers for every link of one vehicle.

    Parameters
    ----------
    log_dir : the flight-log directory.
    sysid, compid : our address (requests for another are ignored).
    files : the generated files of the FTP root (name -> bytes function).
    active_log : the log being written (never erased), or None.
    sync_log : flushes the log being written (called before it is listed or read).
    """

    def __init__(self, log_dir: str | Path, sysid: int, compid: int = 1,
                 files: dict[str, Callable[[], bytes]] | None = None,
                 active_log: Callable[[], Path | None] = lambda: None, sync_log: Callable[[], None] = lambda: None):
        self.log_dir = Path(log_dir)
        self.sysid, self.compid = int(sysid), int(compid)
        self.files = dict(files or {})
        self.active_log = active_log
        self.sync_log = sync_log
        self._logs: dict[int, LogServer] = {}
        self._ftp: dict[int, FtpServer] = {}
        self._ftp_peer: dict[int, tuple[int, int]] = {}

    def _log_server(self, link: int) -> LogServer:
        if link not in self._logs:
            self._logs[link] = LogServer(self.log_dir, self.active_log, self.sync_log)
        return self._logs[link]

    def _ftp_server(self, link: int) -> FtpServer:
        if link not in self._ftp:
            self._ftp[link] = FtpServer({"log": self.log_dir}, self.files)
        return self._ftp[link]

    def _for_us(self, msg: Any) -> bool:
        return (getattr(msg, "target_system", 0) in (0, self.sysid)
                and getattr(msg, "target_component", 0) in (0, self.compid))

    def handle(self, msg: Any, now: float, link: int) -> list[tuple[int, Any]]:
        """One request from ``link``: (link, message) answers (burst and log data follow from :meth:`tick`)."""
        if not self._for_us(msg):
            return []
        if msg.get_type() != "FILE_TRANSFER_PROTOCOL":
            return [(link, m) for m in self._log_server(link).handle(msg, now)]
        peer = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        self._ftp_peer[link] = peer
        self.sync_log()     # a log being written is read as it is now
        reply = self._ftp_server(link).handle(bytes(bytearray(msg.payload)), now)
        return [] if reply is None else [(link, ftp_message(reply, peer))]

    def tick(self, now: float) -> list[tuple[int, Any]]:
        """Log entries, log data and FTP burst packets that are due on every link."""
        out = []
        for link, srv in self._logs.items():
            out += [(link, m) for m in srv.tick(now)]
        for link, srv in self._ftp.items():
            if srv.busy():
                peer = self._ftp_peer.get(link, (0, 0))
                out += [(link, ftp_message(p, peer)) for p in srv.tick(now)]
        return out

    def busy(self) -> bool:
        """A transfer is under way (the daemon then runs the protocol timer without sleeping long)."""
        return any(s.busy() for s in self._logs.values()) or any(s.busy() for s in self._ftp.values())
