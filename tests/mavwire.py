"""Shared test helper: real MAVLink 2 frames between two systems, without sockets."""

from __future__ import annotations

from fahex_sitl.testing.gcs import mavlink  # the MAVLink 2 dialect, whatever imported pymavlink first


class Wire:
    """Packs messages as one MAVLink system and parses them back as the other side would."""

    def __init__(self, sysid: int, compid: int):
        self.tx = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.rx = mavlink.MAVLink(None)

    def __call__(self, msg):
        msgs = self.rx.parse_buffer(msg.pack(self.tx))
        assert msgs is not None and len(msgs) == 1
        return msgs[0]
