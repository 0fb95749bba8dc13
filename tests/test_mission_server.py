"""Mission protocol, vehicle side (devguide mission.md, PX4 semantics), exercised without sockets.

Every message a test sends is packed by a GCS-side ``MAVLink`` instance and parsed back, and every message the server
returns is packed by a vehicle-side instance and parsed back, so the bytes are real MAVLink 2 frames.
"""

from __future__ import annotations

import math
import os

os.environ.setdefault("MAVLINK20", "1")

import pytest  # noqa: E402
from hypothesis import HealthCheck, event, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from fahex_sitl.mavlink.messages import mission_current_msg  # noqa: E402
from fahex_sitl.mavlink.mission_server import MissionServer  # noqa: E402
from fahex_sitl.mission.items import Mission, MissionItem  # noqa: E402

mavlink = mavutil.mavlink
if getattr(mavlink, "WIRE_PROTOCOL_VERSION", "1.0") != "2.0":  # pymavlink imported earlier without MAVLINK20
    from pymavlink.dialects.v20 import common as mavlink  # type: ignore[no-redef]

M = mavlink
GCS = (255, 190)
OTHER_GCS = (245, 1)
LAT, LON = 473977420, 85455940


from mavwire import Wire  # noqa: E402  (shared with the other protocol tests)


VEHICLE = Wire(1, 1)


class Gcs:
    """A scripted ground station talking to one server through real bytes."""

    def __init__(self, server: MissionServer, peer=GCS):
        self.server = server
        self.peer = peer
        self.wire = Wire(*peer)

    def send(self, msg, t: float = 0.0) -> list:
        out = self.server.handle(self.wire(msg), t)
        return [VEHICLE(m) for m in out]

    def tick(self, t: float) -> list:
        return [VEHICLE(m) for m in self.server.tick(t)]

    def count(self, n, mission_type=0, t=0.0, target=(1, 1)):
        return self.send(M.MAVLink_mission_count_message(*target, n, mission_type), t)

    def item(self, it: MissionItem, t=0.0, target=(1, 1), legacy=False):
        msg = it.to_mission_item(*target) if legacy else it.to_mission_item_int(*target)
        return self.send(msg, t)

    def upload(self, items, mission_type=0, t=0.0, legacy=False) -> list:
        """Answer requests until an ACK comes back; returns every message received."""
        received = self.count(len(items), mission_type, t)
        log = list(received)
        while True:
            acks = [m for m in received if m.get_type() == "MISSION_ACK"]
            if acks:
                return log
            (req,) = [m for m in received if m.get_type() == "MISSION_REQUEST_INT"]
            assert (req.target_system, req.target_component) == self.peer
            assert req.mission_type == mission_type
            received = self.item(items[req.seq], t, legacy=legacy)
            log += received

    def download(self, mission_type=0, legacy=False, t=0.0) -> list[MissionItem]:
        (cnt,) = self.send(M.MAVLink_mission_request_list_message(1, 1, mission_type), t)
        assert cnt.get_type() == "MISSION_COUNT" and (cnt.target_system, cnt.target_component) == self.peer
        got = []
        for seq in range(cnt.count):
            req = (M.MAVLink_mission_request_message if legacy else M.MAVLink_mission_request_int_message)
            (msg,) = self.send(req(1, 1, seq, mission_type), t)
            assert msg.get_type() == ("MISSION_ITEM" if legacy else "MISSION_ITEM_INT")
            assert (msg.target_system, msg.target_component) == self.peer
            got.append(msg)
        assert self.send(M.MAVLink_mission_ack_message(1, 1, 0, mission_type), t) == []
        return got


def ack_of(msgs) -> int:
    (ack,) = [m for m in msgs if m.get_type() == "MISSION_ACK"]
    return ack.type


def waypoints(n: int, mission_type: int = 0) -> list[MissionItem]:
    items = [MissionItem(0, 3, 22, x=LAT, y=LON, z=10.0)]
    for i in range(1, n):
        items.append(MissionItem(i, 6, 16, param1=1.0, param2=1.0, param4=math.nan,
                                 x=LAT + 100 * i, y=LON - 50 * i, z=10.0 + (i % 6)))
    return list(Mission.from_items(items[:n], mission_type))


def uploaded(server, n=3) -> Mission:
    log = Gcs(server).upload(waypoints(n))
    assert ack_of(log) == M.MAV_MISSION_ACCEPTED
    return server.mission


# --- normal upload and download ----------------------------------------------------------------------------------
@pytest.mark.parametrize("n", [1, 200])
def test_upload_then_download_gives_the_same_items(n: int):
    server = MissionServer(1, 1)
    gcs = Gcs(server)
    items = waypoints(n)
    log = gcs.upload(items)
    assert ack_of(log) == M.MAV_MISSION_ACCEPTED
    ack = next(m for m in log if m.get_type() == "MISSION_ACK")
    assert (ack.target_system, ack.target_component) == GCS
    requests = [m.seq for m in log if m.get_type() == "MISSION_REQUEST_INT"]
    assert requests == list(range(n))  # MISSION_REQUEST_INT only, never legacy MISSION_REQUEST
    assert list(server.mission) == items
    assert server.mission_version == 1 and server.current_seq == 0
    current = [m for m in log if m.get_type() == "MISSION_CURRENT"]
    assert current[-1].total == n and current[-1].mission_state == M.MISSION_STATE_NOT_STARTED

    got = gcs.download()
    assert [MissionItem.from_mission_item_int(m).replace(current=0) for m in got] == items
    assert [m.current for m in got] == [1] + [0] * (n - 1)


def test_legacy_mission_item_upload_and_float_download():
    server = MissionServer()
    gcs = Gcs(server)
    assert ack_of(gcs.upload(waypoints(3), legacy=True)) == M.MAV_MISSION_ACCEPTED
    # float32 latitude carries ~1 m; the stored item is within a few 1e-7 degrees
    for sent, stored in zip(waypoints(3), server.mission):
        assert abs(stored.x - sent.x) < 50 and abs(stored.y - sent.y) < 50 and stored.z == sent.z
    got = gcs.download(legacy=True)
    assert got[1].x == pytest.approx(server.mission[1].lat_deg, abs=1e-5)
    assert math.isnan(got[1].param4)


def test_count_zero_clears():
    server = MissionServer()
    uploaded(server)
    out = Gcs(server).count(0)
    assert ack_of(out) == M.MAV_MISSION_ACCEPTED
    assert len(server.mission) == 0 and server.current_seq == 0
    (cur,) = [m for m in out if m.get_type() == "MISSION_CURRENT"]
    assert cur.total == 65535 and cur.mission_state == M.MISSION_STATE_NO_MISSION   # the spec: UINT16_MAX = none


def test_clear_all():
    server = MissionServer()
    uploaded(server)
    out = Gcs(server).send(M.MAVLink_mission_clear_all_message(1, 1, 0))
    assert ack_of(out) == M.MAV_MISSION_ACCEPTED and len(server.mission) == 0


# --- sequencing ----------------------------------------------------------------------------------------------------
def test_out_of_order_and_duplicate_items_are_re_requested():
    server = MissionServer()
    gcs = Gcs(server)
    items = waypoints(3)
    (req,) = gcs.count(3)
    assert req.seq == 0
    (req,) = gcs.item(items[1])  # skipped ahead
    assert req.get_type() == "MISSION_REQUEST_INT" and req.seq == 0
    (req,) = gcs.item(items[0])
    assert req.seq == 1
    (req,) = gcs.item(items[0])  # duplicate
    assert req.seq == 1
    (req,) = gcs.item(items[2])
    assert req.seq == 1
    (req,) = gcs.item(items[1])
    assert req.seq == 2
    assert ack_of(gcs.item(items[2])) == M.MAV_MISSION_ACCEPTED
    assert list(server.mission) == items


def test_new_count_from_the_same_gcs_restarts():
    server = MissionServer()
    gcs = Gcs(server)
    gcs.count(5)
    gcs.item(waypoints(5)[0])
    (req,) = gcs.count(2)
    assert req.seq == 0
    assert ack_of(gcs.upload(waypoints(2))) == M.MAV_MISSION_ACCEPTED
    assert len(server.mission) == 2


def test_lost_final_ack_is_repeated_when_the_last_item_comes_again():
    server = MissionServer()
    gcs = Gcs(server)
    items = waypoints(3)
    gcs.upload(items)
    assert ack_of(gcs.item(items[2])) == M.MAV_MISSION_ACCEPTED
    assert server.mission_version == 1  # not re-installed
    assert ack_of(gcs.item(items[1])) == M.MAV_MISSION_ERROR  # not in an upload


# --- rejected items: proper code, old mission kept -----------------------------------------------------------------
BAD_ITEMS = [
    ("nan latitude (float MISSION_ITEM)", "legacy-nan-lat", M.MAV_MISSION_INVALID_PARAM5_X),
    ("latitude 95 deg", MissionItem(1, 6, 16, x=950_000_000, y=LON, z=10.0), M.MAV_MISSION_INVALID_PARAM5_X),
    ("longitude 190 deg", MissionItem(1, 6, 16, x=LAT, y=1_900_000_000, z=10.0), M.MAV_MISSION_INVALID_PARAM6_Y),
    ("nan altitude", MissionItem(1, 6, 16, x=LAT, y=LON, z=math.nan), M.MAV_MISSION_INVALID_PARAM7),
    ("altitude 1e6 m", MissionItem(1, 6, 16, x=LAT, y=LON, z=1e6), M.MAV_MISSION_INVALID_PARAM7),
    ("negative hold time", MissionItem(1, 6, 16, param1=-1, x=LAT, y=LON, z=10), M.MAV_MISSION_INVALID_PARAM1),
    ("negative acceptance", MissionItem(1, 6, 16, param2=-2, x=LAT, y=LON, z=10), M.MAV_MISSION_INVALID_PARAM2),
    ("negative loiter time", MissionItem(1, 6, 19, param1=-5, x=LAT, y=LON, z=10), M.MAV_MISSION_INVALID_PARAM1),
    ("local frame", MissionItem(1, M.MAV_FRAME_LOCAL_NED, 16, x=10, y=10, z=-5),
     M.MAV_MISSION_UNSUPPORTED_FRAME),
    ("unknown command", MissionItem(1, 2, M.MAV_CMD_DO_SET_SERVO, param1=5, param2=1500),
     M.MAV_MISSION_UNSUPPORTED),
    ("fence command in a mission", MissionItem(1, 6, 5001, param1=4, x=LAT, y=LON), M.MAV_MISSION_UNSUPPORTED),
]


@pytest.mark.parametrize("label, bad, result", BAD_ITEMS, ids=[b[0] for b in BAD_ITEMS])
def test_bad_item_is_rejected_with_its_code_and_old_mission_kept(label, bad, result):
    server = MissionServer()
    old = uploaded(server, 4)
    gcs = Gcs(server)
    items = waypoints(3)
    gcs.count(3)
    gcs.item(items[0])
    if bad == "legacy-nan-lat":
        msg = M.MAVLink_mission_item_message(1, 1, 1, 6, 16, 0, 1, 0, 0, 0, 0, math.nan, 8.5, 10.0, 0)
        out = gcs.send(msg)
    else:
        out = gcs.item(bad)
    assert ack_of(out) == result
    assert any(m.get_type() == "STATUSTEXT" for m in out)
    assert server.mission is old and not server.upload_in_progress
    assert ack_of(gcs.item(items[2])) == M.MAV_MISSION_ERROR  # the upload is over


def test_do_jump_to_missing_item_rejected_on_the_whole_plan():
    server = MissionServer()
    old = uploaded(server)
    items = waypoints(2) + [MissionItem(2, 2, 177, param1=7, param2=1)]
    log = Gcs(server).upload(items)
    assert ack_of(log) == M.MAV_MISSION_INVALID_SEQUENCE
    assert server.mission is old


def test_too_many_items_no_space():
    server = MissionServer(max_items=1000)
    old = uploaded(server)
    assert ack_of(Gcs(server).count(1001)) == M.MAV_MISSION_NO_SPACE
    assert server.mission is old and not server.upload_in_progress


# --- timeouts ------------------------------------------------------------------------------------------------------
def test_abandoned_upload_retries_then_cancels_keeping_the_old_mission():
    server = MissionServer()
    old = uploaded(server)
    gcs = Gcs(server)
    items = waypoints(5)
    gcs.count(5, t=10.0)
    gcs.item(items[0], t=10.1)
    gcs.item(items[1], t=10.2)  # request for seq 2 sent at 10.2; then the GCS goes silent
    events = []
    t = 10.2
    while t < 13.0:
        t = round(t + 0.01, 2)
        for m in gcs.tick(t):
            events.append((t, m.get_type(), getattr(m, "seq", None), getattr(m, "type", None)))
    resent = [e for e in events if e[1] == "MISSION_REQUEST_INT"]
    assert [e[2] for e in resent] == [2] * 5
    assert [e[0] for e in resent] == pytest.approx([10.45, 10.7, 10.95, 11.2, 11.45], abs=0.011)
    (cancel,) = [e for e in events if e[1] == "MISSION_ACK"]
    assert cancel[3] == M.MAV_MISSION_OPERATION_CANCELLED and cancel[0] == pytest.approx(11.7, abs=0.011)
    assert server.mission is old and not server.upload_in_progress
    assert ack_of(gcs.upload(waypoints(2), t=20.0)) == M.MAV_MISSION_ACCEPTED  # idle again, works


def test_slow_but_alive_gcs_completes():
    server = MissionServer()
    gcs = Gcs(server)
    items = waypoints(3)
    gcs.count(3, t=0.0)
    assert [m.seq for m in gcs.tick(0.3)] == [0]  # one re-request
    gcs.item(items[0], t=0.4)
    gcs.item(items[1], t=0.5)
    assert ack_of(gcs.item(items[2], t=0.6)) == M.MAV_MISSION_ACCEPTED


def test_gcs_cancel_ends_the_upload():
    server = MissionServer()
    old = uploaded(server)
    gcs = Gcs(server)
    gcs.count(3)
    gcs.item(waypoints(3)[0])
    assert gcs.send(M.MAVLink_mission_ack_message(1, 1, M.MAV_MISSION_OPERATION_CANCELLED, 0)) == []
    assert not server.upload_in_progress and server.mission is old
    assert gcs.tick(5.0) == []


# --- several GCSes -------------------------------------------------------------------------------------------------
def test_second_uploader_is_denied_and_never_interleaves():
    server = MissionServer()
    a, b = Gcs(server, GCS), Gcs(server, OTHER_GCS)
    items_a = waypoints(3)
    a.count(3)
    a.item(items_a[0])
    out = b.count(2)
    assert ack_of(out) == M.MAV_MISSION_DENIED
    assert (out[0].target_system, out[0].target_component) == OTHER_GCS
    assert ack_of(b.item(waypoints(2)[0])) == M.MAV_MISSION_DENIED
    assert ack_of(b.send(M.MAVLink_mission_clear_all_message(1, 1, 0))) == M.MAV_MISSION_DENIED
    a.item(items_a[1])
    assert ack_of(a.item(items_a[2])) == M.MAV_MISSION_ACCEPTED
    assert list(server.mission) == items_a
    assert ack_of(b.upload(waypoints(2))) == M.MAV_MISSION_ACCEPTED  # free again


def test_download_overlapping_another_upload_stays_consistent():
    server = MissionServer()
    old = uploaded(server, 2)
    a, b = Gcs(server, GCS), Gcs(server, OTHER_GCS)
    (cnt,) = a.send(M.MAVLink_mission_request_list_message(1, 1, 0))
    assert cnt.count == 2
    new = [it.replace(z=30.0) for it in waypoints(3)]
    assert ack_of(b.upload(new)) == M.MAV_MISSION_ACCEPTED
    (item1,) = a.send(M.MAVLink_mission_request_int_message(1, 1, 1, 0))
    assert MissionItem.from_mission_item_int(item1).replace(current=0) == old[1]
    a.send(M.MAVLink_mission_ack_message(1, 1, 0, 0))
    (item1,) = a.send(M.MAVLink_mission_request_int_message(1, 1, 1, 0))
    assert item1.z == 30.0  # snapshot released by the GCS's ACK


def test_gcs_sees_its_own_new_plan_even_without_acking_its_download():
    server = MissionServer()
    uploaded(server, 2)
    gcs = Gcs(server)
    gcs.send(M.MAVLink_mission_request_list_message(1, 1, 0))  # a script that never ACKs its download
    assert ack_of(gcs.upload([it.replace(z=33.0) for it in waypoints(2)])) == M.MAV_MISSION_ACCEPTED
    (item,) = gcs.send(M.MAVLink_mission_request_int_message(1, 1, 1, 0))
    assert item.z == 33.0


# --- download errors, set current, addressing ----------------------------------------------------------------------
def test_request_beyond_count_is_invalid_sequence():
    server = MissionServer()
    uploaded(server, 3)
    gcs = Gcs(server)
    for req in (M.MAVLink_mission_request_int_message, M.MAVLink_mission_request_message):
        out = gcs.send(req(1, 1, 3, 0))
        assert ack_of(out) == M.MAV_MISSION_INVALID_SEQUENCE


def test_set_current_broadcasts_mission_current_and_marks_the_item():
    server = MissionServer()
    uploaded(server, 4)
    gcs = Gcs(server)
    (cur,) = gcs.send(M.MAVLink_mission_set_current_message(1, 1, 2))
    assert cur.get_type() == "MISSION_CURRENT" and cur.seq == 2 and cur.total == 4
    assert server.current_seq == 2 and server.store.current_seq == 2
    assert [m.current for m in gcs.download()] == [0, 0, 1, 0]
    (txt,) = gcs.send(M.MAVLink_mission_set_current_message(1, 1, 4))
    assert txt.get_type() == "STATUSTEXT" and "4" in txt.text
    assert server.current_seq == 2 and server.store.current_seq == 2
    ok, msgs = server.set_current(0)  # MAV_CMD_DO_SET_MISSION_CURRENT / executor path
    assert ok and msgs[0].seq == 0


def test_target_zero_accepted_other_targets_ignored():
    server = MissionServer(1, 1)
    gcs = Gcs(server)
    (req,) = gcs.count(1, target=(0, 0))
    assert req.seq == 0 and (req.target_system, req.target_component) == GCS
    assert ack_of(gcs.item(waypoints(1)[0], target=(0, 0))) == M.MAV_MISSION_ACCEPTED
    assert gcs.count(1, target=(2, 1)) == []
    assert gcs.count(1, target=(1, 2)) == []
    assert gcs.send(M.MAVLink_mission_request_list_message(2, 0, 0)) == []
    assert gcs.send(M.MAVLink_mission_clear_all_message(1, 5, 0)) == []
    assert len(server.mission) == 1 and not server.upload_in_progress
    assert gcs.send(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)) == []  # not a mission message


# --- plan types ----------------------------------------------------------------------------------------------------
def test_fence_and_rally_are_separate_plans_unknown_type_unsupported():
    server = MissionServer()
    mission = uploaded(server, 3)
    gcs = Gcs(server)
    fence = [MissionItem(i, 6, 5001, param1=4, x=LAT + d[0], y=LON + d[1], mission_type=1)
             for i, d in enumerate([(1000, 1000), (1000, -1000), (-1000, -1000), (-1000, 1000)])]
    assert ack_of(gcs.upload(fence, mission_type=1)) == M.MAV_MISSION_ACCEPTED
    assert server.mission is mission and list(server.plan(1)) == fence
    assert len(gcs.download(mission_type=1)) == 4
    assert gcs.download(mission_type=2) == []  # empty rally plan: MISSION_COUNT(0)
    assert ack_of(gcs.count(1, mission_type=7)) == M.MAV_MISSION_UNSUPPORTED
    assert ack_of(gcs.send(M.MAVLink_mission_request_list_message(1, 1, 7))) == M.MAV_MISSION_UNSUPPORTED
    out = gcs.send(M.MAVLink_mission_clear_all_message(1, 1, M.MAV_MISSION_TYPE_ALL))
    assert ack_of(out) == M.MAV_MISSION_ACCEPTED
    assert all(len(server.plan(t)) == 0 for t in (0, 1, 2))


def test_plan_changes_reach_the_store_and_set_plan():
    server = MissionServer()
    store, changes = server.store, []

    def look():     # each replaced plan, as a reader of the store sees it: (revision of the MISSION plan, length)
        changes.append((store.revision[0], len(store.mission)))

    uploaded(server, 3)
    look()
    verdict, msgs = server.set_plan(Mission.from_items(waypoints(2)))
    assert verdict.ok and msgs[0].total == 2
    look()
    verdict, msgs = server.set_plan(Mission.from_items([MissionItem(0, 1, 16)]))
    assert not verdict.ok and msgs == [] and len(server.mission) == 2
    look()
    Gcs(server).count(0)
    look()
    assert changes == [(1, 3), (2, 2), (2, 2), (3, 0)] and server.mission_version == 3


def test_mission_current_builder():
    m = VEHICLE(mission_current_msg(7, 5, M.MISSION_STATE_ACTIVE, 1))
    assert (m.seq, m.total, m.mission_state, m.mission_mode) == (4, 5, 3, 1)
    m = VEHICLE(mission_current_msg(0, 0))     # no mission: total UINT16_MAX, mission_mode 2 (suspended)
    assert (m.seq, m.total, m.mission_state, m.mission_mode) == (0, 65535, M.MISSION_STATE_NO_MISSION, 2)


# --- property: random traffic never crashes and never corrupts -----------------------------------------------------
_peers = st.sampled_from([GCS, OTHER_GCS])
_targets = st.sampled_from([(1, 1), (1, 1), (1, 1), (0, 0), (2, 1)])
_types = st.sampled_from([0, 0, 0, 1, 2, 9])
_f32 = st.floats(width=32)


@st.composite
def _item_fields(draw, seq=None):
    return dict(
        seq=draw(st.integers(0, 6)) if seq is None else seq,
        frame=draw(st.sampled_from([0, 1, 2, 3, 5, 6, 11])),
        command=draw(st.sampled_from([16, 17, 19, 20, 21, 22, 93, 177, 178, 179, 183, 5001, 5100])),
        params=[draw(st.one_of(_f32, st.sampled_from([0.0, 1.0, 2.0, -1.0]))) for _ in range(4)],
        x=draw(st.one_of(st.integers(-2**31, 2**31 - 1), st.just(LAT))),
        y=draw(st.one_of(st.integers(-2**31, 2**31 - 1), st.just(LON))),
        z=draw(st.one_of(_f32, st.just(10.0))),
    )


_op = st.one_of(
    st.tuples(st.just("count"), _peers, _targets, st.integers(0, 6), _types),
    st.tuples(st.just("item_int"), _peers, _targets, _item_fields(), _types),
    st.tuples(st.just("item_float"), _peers, _targets, _item_fields(), _types),
    st.tuples(st.just("next"), _peers, st.just((1, 1)), st.sampled_from(["good", "good", "nan", "far_jump"]),
              st.just(0)),
    st.tuples(st.just("request_list"), _peers, _targets, st.just(0), _types),
    st.tuples(st.just("request_int"), _peers, _targets, st.integers(0, 7), _types),
    st.tuples(st.just("ack"), _peers, _targets, st.integers(0, 15), _types),
    st.tuples(st.just("clear"), _peers, _targets, st.just(0), st.sampled_from([0, 1, 255, 9])),
    st.tuples(st.just("set_current"), _peers, _targets, st.integers(0, 7), st.just(0)),
    st.tuples(st.just("tick"), _peers, st.just((1, 1)), st.floats(0.0, 0.7), st.just(0)),
    # a whole upload (COUNT then the requested items), interleaved with whatever comes next in the list
    st.tuples(st.just("upload"), _peers, st.just((1, 1)),
              st.lists(st.sampled_from(["good", "good", "good", "nan", "far_jump"]), min_size=1, max_size=6),
              st.sampled_from([0, 0, 1, 2])),
)


def _expand(ops):
    for op in ops:
        if op[0] == "upload":
            _, peer, target, kinds, mt = op
            yield ("count", peer, target, len(kinds), mt)
            for k in kinds:
                yield ("next", peer, target, k, 0)
        else:
            yield op


def _good_item(seq: int, mission_type: int) -> MissionItem:
    if mission_type == 1:
        return MissionItem(seq, 6, 5003, param1=50.0, x=LAT, y=LON, mission_type=1)
    if mission_type == 2:
        return MissionItem(seq, 6, 5100, x=LAT, y=LON, z=20.0, mission_type=2)
    return MissionItem(seq, 6, 16, param1=1.0, x=LAT + seq, y=LON, z=10.0)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(_op, min_size=1, max_size=40))
def test_random_traffic_never_crashes_or_corrupts(ops):
    server = MissionServer(max_items=5)
    wires = {GCS: Wire(*GCS), OTHER_GCS: Wire(*OTHER_GCS)}
    last_request: dict = {}  # peer -> (seq, mission_type) of the last MISSION_REQUEST_INT to it
    t = 0.0
    for kind, peer, target, arg, mt in _expand(ops):
        before = {k: server.plan(k) for k in (0, 1, 2)}
        t += 0.01
        if kind == "tick":
            t += arg
            out = server.tick(t)
        else:
            if kind == "count":
                msg = M.MAVLink_mission_count_message(*target, arg, mt)
            elif kind in ("item_int", "item_float"):
                f = arg
                p = f["params"]
                if kind == "item_int":
                    msg = M.MAVLink_mission_item_int_message(*target, f["seq"], f["frame"], f["command"], 0, 1,
                                                             *p, f["x"], f["y"], f["z"], mt)
                else:
                    msg = M.MAVLink_mission_item_message(*target, f["seq"], f["frame"], f["command"], 0, 1, *p,
                                                         f["x"] / 1e7, f["y"] / 1e7, f["z"], mt)
            elif kind == "next":  # the item the server asked this peer for: valid, invalid, or plan-invalid
                seq, req_type = last_request.get(peer, (0, 0))
                item = _good_item(seq, req_type)
                if arg == "nan":
                    item = item.replace(z=math.nan)
                elif arg == "far_jump" and req_type == 0:
                    item = MissionItem(seq, 2, 177, param1=9, param2=1)  # valid alone, invalid in the plan
                msg = item.to_mission_item_int(*target)
            elif kind == "request_list":
                msg = M.MAVLink_mission_request_list_message(*target, mt)
            elif kind == "request_int":
                msg = M.MAVLink_mission_request_int_message(*target, arg, mt)
            elif kind == "ack":
                msg = M.MAVLink_mission_ack_message(*target, arg, mt)
            elif kind == "clear":
                msg = M.MAVLink_mission_clear_all_message(*target, mt)
            else:
                msg = M.MAVLink_mission_set_current_message(*target, arg)
            out = server.handle(wires[peer](msg), t)
        out = [VEHICLE(m) for m in out]  # every reply is a valid MAVLink 2 frame
        for m in out:
            if m.get_type() == "MISSION_REQUEST_INT":
                last_request[(m.target_system, m.target_component)] = (m.seq, m.mission_type)
        accepted = {m.mission_type for m in out if m.get_type() == "MISSION_ACK" and m.type == 0}
        for k in (0, 1, 2):
            plan = server.plan(k)
            assert plan.validate(5).ok, plan.validate(5)
            assert plan.mission_type == k
            if plan is not before[k]:
                assert k in accepted or 255 in accepted  # replaced only with an ACCEPTED answer
                event(f"plan {k} replaced")
        n = len(server.mission)
        assert (n == 0 and server.current_seq == 0) or 0 <= server.current_seq < n
