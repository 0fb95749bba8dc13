"""Parameter protocol (devguide parameter.md, PX4 bytewise integers), exercised without sockets through real bytes."""

from __future__ import annotations

import math
import os
import struct

os.environ.setdefault("MAVLINK20", "1")

import pytest  # noqa: E402
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from fahex_sitl.mavlink.param_server import (  # noqa: E402
    INT32, REAL32, ParamServer, ParamSpec, ParamStore, decode_param_value, encode_param_value,
)

mavlink = mavutil.mavlink
if getattr(mavlink, "WIRE_PROTOCOL_VERSION", "1.0") != "2.0":
    from pymavlink.dialects.v20 import common as mavlink  # type: ignore[no-redef]
M = mavlink


from mavwire import Wire  # noqa: E402  (shared with the other protocol tests)


GCS, VEHICLE = Wire(255, 190), Wire(1, 1)


def send(server: ParamServer, msg, t: float = 0.0) -> list:
    return [VEHICLE(m) for m in server.handle(GCS(msg), t)]


def tick(server: ParamServer, t: float) -> list:
    return [VEHICLE(m) for m in server.tick(t)]


def value_of(msg):
    """Decode a PARAM_VALUE the way a PX4-aware GCS does (bytewise for integer types)."""
    return decode_param_value(msg.param_value, msg.param_type)


def px4ish_store() -> ParamStore:
    store = ParamStore()
    store.declare("SYS_AUTOSTART", INT32, 6001, min=0, max=9_999_999, description="airframe (6001: Hexa X)")
    store.declare("MAV_SYS_ID", INT32, 1, min=1, max=254)
    store.declare("MIS_TAKEOFF_ALT", REAL32, 2.5, min=0.0, max=80.0, unit="m")
    store.declare("MPC_XY_VEL_MAX", REAL32, 12.0, min=0.0, max=20.0, unit="m/s")
    store.declare("CAL_ACC0_ID", INT32, 1310988)
    store.declare("SIM_WIND_SPD", REAL32, 0.0, min=0.0, max=0.1, unit="m/s")
    return store


# --- store -------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, match", [
    (dict(name="A" * 17, param_type=REAL32, default=0.0), "1-16 printable ASCII"),
    (dict(name="", param_type=REAL32, default=0.0), "1-16 printable ASCII"),
    (dict(name="X", param_type=mavlink.MAV_PARAM_TYPE_UINT8, default=0), "REAL32"),
    (dict(name="X", param_type=REAL32, default=5.0, min=6.0), "below min"),
    (dict(name="X", param_type=REAL32, default=0.0, min=1.0, max=0.0), "min 1.0 > max 0.0"),
    (dict(name="X", param_type=INT32, default=1.5), "not an integer"),
    (dict(name="X", param_type=REAL32, default=math.nan), "not a finite float32"),
])
def test_bad_declarations_are_refused(kwargs, match):
    store = ParamStore()
    with pytest.raises(ValueError, match=match):
        store.declare(**kwargs)


def test_store_indices_types_and_duplicates():
    store = ParamStore([ParamSpec("B", INT32, 3), ParamSpec("A", REAL32, 0.1)])
    assert store.names == ("B", "A") and store.index("A") == 1 and "A" in store and len(store) == 2
    assert store["B"] == 3 and isinstance(store["B"], int)
    assert store["A"] == struct.unpack("<f", struct.pack("<f", 0.1))[0]  # float32 as on the wire
    with pytest.raises(ValueError, match="declared twice"):
        store.declare("A", REAL32, 0.0)
    assert store.set("B", 4.0).value == 4  # integral float accepted for INT32


# --- list streaming ------------------------------------------------------------------------------------------------
def test_request_list_streams_every_parameter_once_at_the_configured_pace():
    store = ParamStore([ParamSpec(f"P{i:03d}", REAL32 if i % 2 else INT32, i) for i in range(250)])
    server = ParamServer(store, rate_hz=100.0)
    got = [(0.0, m) for m in send(server, M.MAVLink_param_request_list_message(1, 1))]
    assert len(got) == 1 and got[0][1].param_index == 0  # the first one goes out at once
    t = 0.0
    while t < 4.0:
        t += 0.002
        got += [(t, m) for m in tick(server, t)]
    indices = [m.param_index for _, m in got]
    assert sorted(indices) == list(range(250)) and len(indices) == 250
    assert {m.param_count for _, m in got} == {250}
    assert all(value_of(m) == i and m.param_id == f"P{i:03d}" for i, (_, m) in zip(indices, got))
    assert got[-1][0] == pytest.approx(2.49, abs=0.01)  # 250 messages at 100/s
    times = [t for t, _ in got]
    assert max(sum(1 for u in times if s <= u < s + 0.1) for s in times) <= 11  # never faster than 100/s
    assert not server.streaming


def test_late_ticks_are_capped_by_burst():
    store = ParamStore([ParamSpec(f"P{i}", REAL32, 0.0) for i in range(40)])
    server = ParamServer(store, rate_hz=100.0, burst=5)
    send(server, M.MAVLink_param_request_list_message(1, 0))
    assert len(tick(server, 1.0)) == 5  # a tick 1 s late sends 5, not 99
    assert len(tick(server, 1.001)) == 0
    assert len(tick(server, 1.02)) == 2


def test_second_request_mid_stream_gives_everyone_a_complete_set():
    store = ParamStore([ParamSpec(f"P{i}", REAL32, float(i)) for i in range(30)])
    server = ParamServer(store, rate_hz=100.0)
    send(server, M.MAVLink_param_request_list_message(1, 1))
    t, first = 0.0, []
    while t < 0.1:
        t += 0.01
        first += tick(server, t)
    assert 5 < len(first) < 30 and server.streaming
    after = send(server, M.MAVLink_param_request_list_message(0, 0), t)
    while server.streaming:
        t += 0.01
        after += tick(server, t)
    assert sorted(m.param_index for m in after) == list(range(30))


# --- single read -------------------------------------------------------------------------------------------------
def test_read_by_name_and_by_index():
    server = ParamServer(px4ish_store())
    (m,) = send(server, M.MAVLink_param_request_read_message(1, 1, b"MIS_TAKEOFF_ALT", -1))
    assert m.get_type() == "PARAM_VALUE" and m.param_id == "MIS_TAKEOFF_ALT" and m.param_index == 2
    assert m.param_type == REAL32 and m.param_value == 2.5 and m.param_count == 6
    (m,) = send(server, M.MAVLink_param_request_read_message(1, 1, b"ignored", 0))
    assert m.param_id == "SYS_AUTOSTART" and m.param_type == INT32 and value_of(m) == 6001
    (txt,) = send(server, M.MAVLink_param_request_read_message(1, 1, b"NOPE", -1))
    assert txt.get_type() == "STATUSTEXT" and "NOPE" in txt.text
    (txt,) = send(server, M.MAVLink_param_request_read_message(1, 1, b"", 99))
    assert txt.get_type() == "STATUSTEXT" and "99" in txt.text
    assert send(server, M.MAVLink_param_request_read_message(1, 1, b"_HASH_CHECK", -1)) == []


def test_sixteen_character_names_travel_without_terminator():
    store = ParamStore()
    store.declare("ABCDEFGHIJKLMNOP", REAL32, 1.0)
    server = ParamServer(store)
    (m,) = send(server, M.MAVLink_param_request_read_message(1, 1, b"ABCDEFGHIJKLMNOP", -1))
    assert m.param_id == "ABCDEFGHIJKLMNOP"


def test_other_targets_ignored():
    server = ParamServer(px4ish_store(), sysid=1, compid=1)
    assert send(server, M.MAVLink_param_request_list_message(2, 0)) == []
    assert send(server, M.MAVLink_param_request_read_message(1, 5, b"MAV_SYS_ID", -1)) == []
    assert send(server, M.MAVLink_param_set_message(3, 1, b"MAV_SYS_ID", 2.0, REAL32)) == []
    assert send(server, M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)) == []


# --- set -----------------------------------------------------------------------------------------------------------
def test_set_real_accepted_answers_new_value_and_is_not_rebroadcast():
    store = px4ish_store()
    server = ParamServer(store)
    (m,) = send(server, M.MAVLink_param_set_message(1, 1, b"MIS_TAKEOFF_ALT", 10.0, REAL32))
    assert m.get_type() == "PARAM_VALUE" and m.param_value == 10.0 and store["MIS_TAKEOFF_ALT"] == 10.0
    assert tick(server, 0.1) == []


def test_set_int_bytewise():
    store = px4ish_store()
    server = ParamServer(store)
    (m,) = send(server, M.MAVLink_param_set_message(1, 1, b"SYS_AUTOSTART", encode_param_value(4001, INT32),
                                                       INT32))
    assert value_of(m) == 4001 and store["SYS_AUTOSTART"] == 4001


def test_real32_typed_set_of_an_int_param_is_tolerated_if_integral():
    store = px4ish_store()
    server = ParamServer(store)
    (m,) = send(server, M.MAVLink_param_set_message(1, 1, b"MAV_SYS_ID", 7.0, REAL32))
    assert m.param_type == INT32 and value_of(m) == 7 and store["MAV_SYS_ID"] == 7
    out = send(server, M.MAVLink_param_set_message(1, 1, b"MAV_SYS_ID", 7.5, REAL32))
    assert [x.get_type() for x in out] == ["PARAM_VALUE", "STATUSTEXT"]
    assert value_of(out[0]) == 7 and "not an integer" in out[1].text


@pytest.mark.parametrize("name, value, ptype, reason", [
    (b"MIS_TAKEOFF_ALT", 200.0, REAL32, "above max 80.0 m"),
    (b"MIS_TAKEOFF_ALT", -1.0, REAL32, "below min"),
    (b"MIS_TAKEOFF_ALT", math.inf, REAL32, "not a finite"),
    (b"MAV_SYS_ID", encode_param_value(0, INT32), INT32, "below min"),
    (b"MAV_SYS_ID", 1.0, mavlink.MAV_PARAM_TYPE_REAL64, "param_type 10 not supported"),
])
def test_rejected_set_answers_old_value_and_a_reason(name, value, ptype, reason):
    store = px4ish_store()
    server = ParamServer(store)
    old = store[name.decode()]
    out = send(server, M.MAVLink_param_set_message(1, 1, name, value, ptype))
    assert [x.get_type() for x in out] == ["PARAM_VALUE", "STATUSTEXT"]
    assert value_of(out[0]) == old and store[name.decode()] == old
    assert reason in out[1].text


def test_float32_bound_admits_the_nearest_float32():
    store = px4ish_store()
    server = ParamServer(store)
    (m,) = send(server, M.MAVLink_param_set_message(1, 1, b"SIM_WIND_SPD", 0.1, REAL32))
    assert m.param_value == pytest.approx(0.1) and store["SIM_WIND_SPD"] == pytest.approx(0.1)


def test_on_change_callback_can_veto():
    calls = []

    def only_even(name, old, new):
        calls.append((name, old, new))
        return None if new % 2 == 0 else "must be even"

    store = ParamStore()
    store.declare("EVEN", INT32, 2, on_change=only_even)
    server = ParamServer(store)
    (m,) = send(server, M.MAVLink_param_set_message(1, 1, b"EVEN", encode_param_value(4, INT32), INT32))
    assert value_of(m) == 4
    out = send(server, M.MAVLink_param_set_message(1, 1, b"EVEN", encode_param_value(5, INT32), INT32))
    assert value_of(out[0]) == 4 and out[1].text == "EVEN: must be even"
    assert calls == [("EVEN", 2, 4), ("EVEN", 4, 5)]


def test_unknown_parameter_set_gets_statustext():
    server = ParamServer(px4ish_store())
    (txt,) = send(server, M.MAVLink_param_set_message(1, 1, b"NOT_A_PARAM", 1.0, REAL32))
    assert txt.get_type() == "STATUSTEXT" and "NOT_A_PARAM" in txt.text


# --- vehicle-side changes --------------------------------------------------------------------------------------------
def test_vehicle_change_is_broadcast_on_every_link_once():
    store = px4ish_store()
    link_a, link_b = ParamServer(store), ParamServer(store)
    assert tick(link_a, 0.0) == [] and tick(link_b, 0.0) == []
    assert store.set("MPC_XY_VEL_MAX", 8.0).changed
    (a,) = tick(link_a, 0.1)
    (b,) = tick(link_b, 0.1)
    assert a.param_id == b.param_id == "MPC_XY_VEL_MAX" and a.param_value == 8.0
    assert tick(link_a, 0.2) == [] and tick(link_b, 0.2) == []
    result, msgs = link_a.set("MPC_XY_VEL_MAX", 9.0)
    assert result.ok and [m.param_value for m in msgs] == [9.0]
    assert [m.param_value for m in tick(link_b, 0.3)] == [9.0] and tick(link_a, 0.3) == []
    assert store.set("MPC_XY_VEL_MAX", 9.0).changed is False  # same value: nothing to broadcast
    assert tick(link_a, 0.4) == []


# --- bytewise integer encoding ---------------------------------------------------------------------------------------
def test_bytewise_encoding_known_values():
    assert encode_param_value(1, INT32) == struct.unpack("<f", b"\x01\x00\x00\x00")[0]  # 1.4e-45, not 1.0
    assert decode_param_value(struct.unpack("<f", struct.pack("<i", -20000))[0], INT32) == -20000
    assert decode_param_value(struct.unpack("<f", b"\xff\x00\x00\x00")[0], mavlink.MAV_PARAM_TYPE_UINT8) == 255
    assert decode_param_value(struct.unpack("<f", b"\xff\x00\x00\x00")[0], mavlink.MAV_PARAM_TYPE_INT8) == -1


_snan = (range(2139095041, 2143289344), range(-8388607, -4194304))
_ints = st.integers(-2**31, 2**31 - 1).filter(lambda i: not any(i in r for r in _snan))


@settings(max_examples=300, deadline=None)
@given(_ints)
def test_bytewise_int_round_trip_through_the_wire(value: int):
    store = ParamStore()
    store.declare("I", INT32, 0)
    server = ParamServer(store)
    (m,) = send(server, M.MAVLink_param_set_message(1, 1, b"I", encode_param_value(value, INT32), INT32))
    assert store["I"] == value
    assert m.param_type == INT32 and value_of(m) == value
    (m,) = send(server, M.MAVLink_param_request_read_message(1, 1, b"I", -1))
    assert value_of(m) == value


@pytest.mark.parametrize("value", [2139095041, 2143289343, -8388607, -4194305])
def test_signalling_nan_patterns_are_refused_not_corrupted(value: int):
    store = ParamStore()
    store.declare("I", INT32, 0)
    result = store.set("I", value)
    assert not result.ok and "bytewise" in result.reason and store["I"] == 0
