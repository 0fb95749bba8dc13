"""The telemetry producers: every message the vehicle can make, by message id, at a wall instant.

:class:`Producers` holds the snapshot builder and the pure encoders of the snapshot (:mod:`.telemetry`,
:mod:`.telemetry_streams`), and the few messages not made from it: ``MISSION_CURRENT`` (the mission server's),
``AUTOPILOT_VERSION`` and, with a winch, ``WINCH_STATUS``. The vehicle's telemetry schedules, REQUEST_MESSAGE and
the extra broadcasts after an event all ask it.
"""

from __future__ import annotations

from collections import Counter
from typing import Any, Callable

from pymavlink.dialects.v20 import common as mavlink

from ...mavlink.mission_server import MissionServer
from ..autopilot import Autopilot
from .clock import BootClock
from .telemetry import ENCODERS, SnapshotBuilder, VehicleSnapshot
from .telemetry_streams import STREAM_ENCODERS
from .winch import Winch

__all__ = ["Producers", "CAPABILITIES", "FLIGHT_SW_VERSION"]

C = M = mavlink

#: What AUTOPILOT_VERSION advertises (docs/mavlink.md: MISSION_INT is mandatory for MAVSDK; FTP is the read-only
#: subset of mavlink/ftp_server.py).
CAPABILITIES = (C.MAV_PROTOCOL_CAPABILITY_MISSION_INT | C.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | C.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | C.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | C.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | C.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | C.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | C.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE)   # fence plans upload, download and are enforced
#: PX4-style version 1.15.0, official release (QGC's PX4 plugin wants >= 1.4.1 and a non-zero value).
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 0xFF
#: Encoders of the snapshot, for every message the vehicle streams from it.
_SNAPSHOT_ENCODERS = {**ENCODERS, **STREAM_ENCODERS}


class Producers:
    """Messages by id (module docstring).

    Parameters
    ----------
    autopilot, clock : what the snapshot is read from, and its timestamps.
    missions : the mission server (``MISSION_CURRENT``).
    uid : AUTOPILOT_VERSION uid.
    counters : the vehicle's counters (``rx_bad`` goes into the snapshot).
    winch : the payload winch (``WINCH_STATUS``), or None.

    Attributes
    ----------
    ftp : the vehicle serves MAVFTP (AUTOPILOT_VERSION then advertises it).
    """

    def __init__(self, autopilot: Autopilot, clock: BootClock, missions: MissionServer, uid: int,
                 counters: Counter, winch: Winch | None = None):
        self.uid = int(uid)
        self.ftp = False
        self.counters = counters
        self.missions = missions
        self.builder = SnapshotBuilder(autopilot, clock)
        self._sources: dict[int, Callable[[float], Any]] = {   # messages not made from the vehicle snapshot
            C.MAVLINK_MSG_ID_MISSION_CURRENT: self._mission_current,
            C.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
        }
        if winch is not None:
            self._sources[C.MAVLINK_MSG_ID_WINCH_STATUS] = winch.status

    def snapshot(self, now: float) -> VehicleSnapshot:
        """The frozen state of the vehicle telemetry is encoded from, at wall time ``now``."""
        return self.builder.build(now, int(self.counters["rx_bad"]))

    def __call__(self, msg_id: int, now: float, snap: VehicleSnapshot | None = None) -> Any:
        """Message ``msg_id`` as of ``now`` (from ``snap`` when given), or None for one the vehicle cannot make."""
        encoder = _SNAPSHOT_ENCODERS.get(msg_id)
        if encoder is not None:
            return encoder(self.snapshot(now) if snap is None else snap)
        source = self._sources.get(msg_id)
        return None if source is None else source(now)

    def _mission_current(self, now: float) -> Any:
        return self.missions.mission_current()

    def autopilot_version(self, now: float) -> Any:
        """AUTOPILOT_VERSION (capabilities, PX4-style version, non-zero uid)."""
        caps = CAPABILITIES | (C.MAV_PROTOCOL_CAPABILITY_FTP if self.ftp else 0)
        return M.MAVLink_autopilot_version_message(caps, FLIGHT_SW_VERSION, 0, 0, 0, list(b"fahexsit"),
                                                   [0] * 8, [0] * 8, 0, 0, self.uid, [0] * 18)
