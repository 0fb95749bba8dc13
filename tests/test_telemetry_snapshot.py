"""Telemetry as pure encoders of a frozen snapshot (:mod:`fahex_sitl.sitl.vehicle.telemetry`): a snapshot cannot be changed,
an encoder gives the same bytes for the same snapshot however the vehicle flew on, the streamed messages are the
encoders of the snapshot of their step, and one snapshot is built per step with a message due (none otherwise),
shared by every link. One in-process vehicle (the protocol bench) serves every check."""

from __future__ import annotations

import dataclasses

import pytest

from fahex_sitl.sitl.vehicle.telemetry import ENCODERS, VehicleSnapshot
from fahex_sitl.sitl.vehicle.telemetry_streams import STREAM_ENCODERS

from test_sitl_protocol import Bench, M, of_type

_ALL = {**ENCODERS, **STREAM_ENCODERS}


@pytest.fixture(scope="module")
def bench():
    b = Bench(n_links=2)
    b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    b.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), float("nan"), float("nan"), 5.0)
    b.fly(2.0)                                      # climbing: position, velocity and rotor speeds change
    return b


def _packed(b, snap: VehicleSnapshot) -> dict[int, bytes]:
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    return {mid: enc(snap).pack(mav)[10:-2] for mid, enc in _ALL.items()}   # payload only: no seq, no CRC


def test_snapshot_is_frozen_and_encoders_are_pure(bench):
    snap = bench.mv.snapshot(bench.now)
    with pytest.raises(dataclasses.FrozenInstanceError):
        snap.armed = False
    assert not hasattr(snap, "__dict__")            # slots: no attribute can be added either
    same = VehicleSnapshot(*(getattr(snap, f.name) for f in dataclasses.fields(snap)))
    assert same == snap and same is not snap        # the builder's fast constructor makes a regular instance
    assert snap.armed and snap.vel_ned[2] < -0.1    # climbing, NED: z velocity negative
    before = _packed(bench, snap)
    bench.fly(0.5)
    assert _packed(bench, snap) == before           # the vehicle flew on; the old snapshot encodes the same
    now = _packed(bench, bench.mv.snapshot(bench.now))
    moved = {mid for mid in before if before[mid] != now[mid]}
    assert {M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
            M.MAVLINK_MSG_ID_ODOMETRY} <= moved


def test_streamed_messages_are_the_snapshot_of_their_step(bench):
    b = bench
    mv = b.mv
    built = []
    build = mv.snapshot
    mv.snapshot = lambda now: built.append(build(now)) or built[-1]
    try:
        mv.tick(b.now)                              # what is due now goes out ...
        built.clear()
        quiet = mv.tick(b.now)                      # ... so at the same instant nothing is due, nothing is built
        assert not [o for o in quiet if o.msg.get_type() == "ATTITUDE"] and built == []
        b.time.t += 1.0                             # a second later: every default stream is due on both links
        out = mv.tick(b.now)
    finally:
        del mv.snapshot
    assert len(built) == 1                          # one snapshot for the step, shared by the two links
    snap = built[0]
    att = [o for o in out if o.msg.get_type() == "ATTITUDE"]
    assert sorted(o.link for o in att) == [0, 1]
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    want = ENCODERS[M.MAVLINK_MSG_ID_ATTITUDE](snap).pack(mav)[10:-2]
    assert all(o.msg.pack(mav)[10:-2] == want for o in att)
    assert of_type([o.msg for o in out], "SYS_STATUS") and of_type([o.msg for o in out], "MISSION_CURRENT")
