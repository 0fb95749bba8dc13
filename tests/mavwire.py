"""Shared test helper: real MAVLink 2 frames between two systems, without sockets."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

mavlink = mavutil.mavlink
if getattr(mavlink, "WIRE_PROTOCOL_VERSION", "1.0") != "2.0":  # pymavlink imported earlier without MAVLINK20
    from pymavlink.dialects.v20 import common as mavlink  # type: ignore[no-redef]


class Wire:
    """Packs messages as one MAVLink system and parses them back as the other side would."""

    def __init__(self, sysid: int, compid: int):
        self.tx = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.rx = mavlink.MAVLink(None)

    def __call__(self, msg):
        msgs = self.rx.parse_buffer(msg.pack(self.tx))
        assert msgs is not None and len(msgs) == 1
        return msgs[0]
