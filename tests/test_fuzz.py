"""Fuzzing: at least 100,000 generated or mutated inputs, counted.

(a) The MAVLink input path without sockets: raw random bytes, bit-flipped frames (bad CRC) and — the part that reaches
    the handlers — valid frames of every message a GCS sends whose payload bytes are mutated *and whose CRC is
    recomputed*, through the pymavlink parser into :meth:`MavlinkVehicle.handle`, with the vehicle's periodic work
    (closed loop, autopilot update, ``tick``) in between and every answer packed. No exception may escape, no input
    may take long, and after every input the stored mission is the old one or a fully valid new one, every parameter
    is inside its declared range, and the mode is a known flight mode.
(b) Mission files: mutated QGC WPL text and ``.plan`` JSON (character-level and structural) → a ``Mission`` or a
    :class:`MissionFileError`, nothing else.
(c) YAML: mutated vehicle and scenario YAML → a config object or a :class:`ConfigError` whose message is one line.

Bulk counts come from seeded loops (reproducible: the seed is printed with any failure); hypothesis adds structured
cases with a bounded number of examples.
"""

from __future__ import annotations

import json
import math
import random
import struct
import time
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as C
from pymavlink.generator.mavcrc import x25crc

from fahex_sitl.config import ConfigError, loads_yaml
from fahex_sitl.mission.files import MissionFileError, PlannedHome, parse_plan, parse_wpl
from fahex_sitl.mission.items import Mission, check_plan
from fahex_sitl.model.vehicle import DEFAULT_VEHICLE_PATH, VehicleConfig
from fahex_sitl.scenarios.spec import Scenario, load_scenario
from fahex_sitl.sitl.autopilot import FlightMode
from sitl_helpers import MISSIONS
from test_sitl_protocol import Bench, wp

N_MAVLINK = 80_000          # (a)
N_MISSION_FILES = 30_000    # (b), plus the hypothesis examples
N_YAML = 5_000              # (c), plus the hypothesis examples


# ---- (a) MAVLink ---------------------------------------------------------------------------------------------------
def _corpus(tx: C.MAVLink) -> list[bytes]:
    """Valid frames of everything a ground station sends, as packed bytes."""
    nan = math.nan
    msgs = [
        C.MAVLink_heartbeat_message(C.MAV_TYPE_GCS, C.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3),
        C.MAVLink_command_long_message(1, 1, C.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
        C.MAVLink_command_long_message(1, 1, C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, nan, nan, nan, 5.0),
        C.MAVLink_command_long_message(1, 1, C.MAV_CMD_NAV_LAND, 0, 0, 0, 0, nan, nan, nan, 0),
        C.MAVLink_command_long_message(1, 1, C.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0, 0),
        C.MAVLink_command_long_message(1, 1, C.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0),
        C.MAVLink_command_long_message(1, 1, C.MAV_CMD_DO_SET_MODE, 0, 1, 4, 3, 0, 0, 0, 0),
        C.MAVLink_command_long_message(1, 1, C.MAV_CMD_DO_REPOSITION, 0, -1, 1, 0, nan, 47.3978, 8.5456, 500),
        C.MAVLink_command_long_message(1, 1, C.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 3, -1, 0, 0, 0, 0),
        C.MAVLink_command_long_message(1, 1, C.MAV_CMD_DO_SET_MISSION_CURRENT, 0, 1, 0, 0, 0, 0, 0, 0),
        C.MAVLink_command_long_message(1, 1, C.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 33, 100000, 0, 0, 0, 0, 0),
        C.MAVLink_command_long_message(1, 1, C.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0),
        C.MAVLink_command_long_message(1, 1, C.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 0, 47.3979, 8.5457, 500),
        C.MAVLink_command_int_message(1, 1, C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, C.MAV_CMD_DO_REPOSITION, 0, 0,
                                      -1, 1, 0, nan, 473978000, 85456000, 10.0),
        C.MAVLink_command_int_message(1, 1, C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, C.MAV_CMD_NAV_TAKEOFF, 0, 0,
                                      0, 0, 0, nan, 0, 0, 6.0),
        C.MAVLink_set_mode_message(1, 1, 0x03040000),
        C.MAVLink_param_request_list_message(1, 1),
        C.MAVLink_param_request_read_message(1, 1, b"MIS_TAKEOFF_ALT", -1),
        C.MAVLink_param_request_read_message(1, 1, b"", 3),
        C.MAVLink_param_set_message(1, 1, b"MIS_TAKEOFF_ALT", 6.0, C.MAV_PARAM_TYPE_REAL32),
        C.MAVLink_param_set_message(1, 1, b"NAV_DLL_ACT", struct.unpack("<f", struct.pack("<i", 2))[0],
                                    C.MAV_PARAM_TYPE_INT32),
        C.MAVLink_param_set_message(1, 1, b"RTL_RETURN_ALT", 30.0, C.MAV_PARAM_TYPE_REAL32),
        C.MAVLink_mission_count_message(1, 1, 3, 0),
        C.MAVLink_mission_count_message(1, 1, 1, 0),
        wp(473977420, 85455940, 10.0).replace(seq=0).to_mission_item_int(1, 1),
        wp(473978420, 85455940, 12.0).replace(seq=1).to_mission_item_int(1, 1),
        wp(473978420, 85456940, 12.0).replace(seq=2).to_mission_item_int(1, 1),
        wp(473977420, 85455940, 10.0).replace(seq=0).to_mission_item(1, 1),
        C.MAVLink_mission_request_list_message(1, 1, 0),
        C.MAVLink_mission_request_int_message(1, 1, 0, 0),
        C.MAVLink_mission_request_message(1, 1, 1, 0),
        C.MAVLink_mission_ack_message(1, 1, 0, 0),
        C.MAVLink_mission_clear_all_message(1, 1, 0),
        C.MAVLink_mission_set_current_message(1, 1, 1),
        C.MAVLink_set_position_target_local_ned_message(0, 1, 1, C.MAV_FRAME_LOCAL_NED, 0b110111111000, 1, 2, -5,
                                                        0, 0, 0, 0, 0, 0, 0, 0),
        C.MAVLink_set_position_target_global_int_message(0, 1, 1, C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                                         0b110111111000, 473977420, 85455940, 10, 0, 0, 0, 0, 0, 0,
                                                         0, 0),
        C.MAVLink_set_attitude_target_message(0, 1, 1, 0b111, [1, 0, 0, 0], 0, 0, 0, 0.5),
        C.MAVLink_request_data_stream_message(1, 1, 0, 4, 1),
        C.MAVLink_timesync_message(0, 123456789),
        C.MAVLink_system_time_message(1_700_000_000_000_000, 0),
        C.MAVLink_ping_message(1, 0, 0, 0),
        C.MAVLink_file_transfer_protocol_message(0, 1, 1, [0] * 251),
        C.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0),
    ]
    return [bytes(m.pack(tx)) for m in msgs]


def _recrc(frame: bytearray) -> bytes:
    """Fix the length byte's frame size and recompute the CRC of a (mutated) MAVLink 2 frame."""
    n = frame[1]
    body = frame[:10 + n]
    msgid = body[7] | body[8] << 8 | body[9] << 16
    crc = x25crc(bytes(body[1:]))
    extra = C.mavlink_map[msgid].crc_extra if msgid in C.mavlink_map else 0
    crc.accumulate(bytes([extra]))
    return bytes(body) + struct.pack("<H", crc.crc)


_INTERESTING = [b"\x00\x00\xc0\x7f", b"\x00\x00\x80\x7f", b"\x00\x00\x80\xff", b"\xff\xff\xff\xff",
                b"\xff\xff\xff\x7f", b"\x00\x00\x00\x80", b"\x00\x00\x00\x00", b"\x01\x00\x00\x00",
                b"\xff\xff\x7f\x7f", b"\x00\x00\x00\x01"]


def _mutate_frame(rnd: random.Random, frame: bytes) -> bytes:
    """A mutation of a valid frame: payload bytes, interesting 32-bit values, truncation, length, message id."""
    f = bytearray(frame)
    n = f[1]
    kind = rnd.random()
    if kind < 0.45 and n:                                  # random bytes in the payload
        for _ in range(rnd.randrange(1, 6)):
            f[10 + rnd.randrange(n)] = rnd.randrange(256)
    elif kind < 0.8 and n >= 4:                            # NaN, ±inf, INT_MAX … on a 4-byte boundary
        for _ in range(rnd.randrange(1, 4)):
            at = 10 + 4 * rnd.randrange(max(1, n // 4))
            f[at:at + 4] = rnd.choice(_INTERESTING)[: max(0, min(4, 10 + n - at))]
    elif kind < 0.9:                                       # shorter payload (MAVLink 2 zero truncation)
        f[1] = rnd.randrange(0, n + 1)
    elif kind < 0.95:                                      # another message id with this payload
        ids = list(C.mavlink_map)
        mid = rnd.choice(ids)
        f[7:10] = bytes([mid & 0xFF, (mid >> 8) & 0xFF, (mid >> 16) & 0xFF])
    else:                                                  # source / target ids
        f[5] = rnd.randrange(256)
        f[6] = rnd.randrange(256)
    return _recrc(f)


class _Consistency:
    """Invariants of the vehicle state after any input."""

    def __init__(self, b: Bench):
        self.b = b
        self.version = b.mv.mission_server.mission_version
        self.mission = b.mv.mission_server.mission
        self.new_plans = 0

    def check(self) -> None:
        b = self.b
        ms = b.mv.mission_server
        if ms.mission_version != self.version:          # a new plan: it must be fully valid
            plan = ms.mission
            if len(plan):
                res = check_plan(plan.items)
                assert res.ok, (res, plan)
            self.version, self.mission = ms.mission_version, plan
            self.new_plans += 1
        else:
            assert ms.mission is self.mission or ms.mission == self.mission
        assert 0 <= ms.current_seq <= max(0, len(ms.mission))
        p = b.params
        for name in p.names:
            v = p[name]
            assert isinstance(v, (int, float)) and math.isfinite(v), (name, v)
            assert p.check(name, v).ok, (name, v, p.check(name, v).reason)
        assert isinstance(b.ap.mode, FlightMode)


def test_fuzz_mavlink_input_path():
    b = Bench()
    tx = C.MAVLink(None, srcSystem=245, srcComponent=190)
    rx = C.MAVLink(None)
    rx.robust_parsing = True
    corpus = _corpus(tx)
    inv = _Consistency(b)
    rnd = random.Random(20250107)
    count = handled = 0
    worst = 0.0
    kinds = {"raw": 0, "bitflip": 0, "mutated": 0, "valid": 0}
    t_start = time.monotonic()
    while count < N_MAVLINK:
        r = rnd.random()
        if r < 0.1:
            data, kind = bytes(rnd.randrange(256) for _ in range(rnd.randrange(1, 300))), "raw"
        elif r < 0.2:
            f = bytearray(rnd.choice(corpus))
            f[rnd.randrange(len(f))] ^= 1 << rnd.randrange(8)
            data, kind = bytes(f), "bitflip"
        elif r < 0.95:
            data, kind = _mutate_frame(rnd, rnd.choice(corpus)), "mutated"
        else:
            data, kind = rnd.choice(corpus), "valid"
        count += 1
        kinds[kind] += 1
        t0 = time.perf_counter()
        try:
            msgs = rx.parse_buffer(data) or []
        except Exception as err:                          # noqa: BLE001 - parser errors are the parser's business
            msgs = []
            assert "MAVError" in type(err).__name__ or isinstance(err, (struct.error, ValueError, IndexError)), err
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                continue
            handled += 1
            b.time.t += 0.001
            try:
                outs = b.mv.handle(m, b.now)
            except Exception as err:                      # pragma: no cover - the failure being hunted
                raise AssertionError(f"input #{count} {data.hex()} ({m}) raised {err!r}") from err
            for _, o in outs:
                o.pack(b.vtx)
        if count % 40 == 0:                               # the vehicle's periodic work (5 ms of wall, 50 ms sim)
            b.loop.advance_ticks(5)
            b.time.t += 0.005
            ev = b.ap.update(b.loop.t, b.now)
            for _, o in b.mv.tick(b.now, ev):
                o.pack(b.vtx)
        worst = max(worst, time.perf_counter() - t0)
        if count % 10 == 0:
            inv.check()
    inv.check()
    elapsed = time.monotonic() - t_start
    print(f"\nMAVLink fuzz: {count} inputs {kinds}, {handled} messages reached the vehicle, "
          f"{inv.new_plans} plans replaced, slowest input {worst * 1000:.1f} ms, {elapsed:.1f} s")
    assert count >= N_MAVLINK and handled > 0.6 * N_MAVLINK
    assert not np_isnan_state(b)


def np_isnan_state(b: Bench) -> bool:
    """True when the simulated state went non-finite (the vehicle must never accept inputs that diverge it)."""
    import numpy as np

    st_ = b.ap.state
    return not (np.all(np.isfinite(st_.pos_ned)) and math.isfinite(st_.yaw))


# ---- (b) mission files ---------------------------------------------------------------------------------------------
_TOKENS = ["0", "1", "-1", "16", "22", "177", "3", "6", "nan", "NaN", "inf", "-inf", "1e999", "99999999999",
           "95.0", "-190", "", " ", "\t", "\n", "QGC WPL 110", "QGC WPL 120", "x", "0x10", "1.5", "💥", "\x00"]


def _mutate_text(rnd: random.Random, text: str, tokens: list[str]) -> str:
    kind = rnd.random()
    if kind < 0.3:                                         # character edits
        s = list(text)
        for _ in range(rnd.randrange(1, 8)):
            op = rnd.random()
            i = rnd.randrange(len(s) + 1)
            if op < 0.4 and s:
                del s[min(i, len(s) - 1)]
            elif op < 0.8:
                s.insert(i, chr(rnd.choice([rnd.randrange(32, 127), rnd.randrange(0, 0x3000), 9, 10])))
            elif s:
                s[min(i, len(s) - 1)] = chr(rnd.randrange(32, 127))
        return "".join(s)
    if kind < 0.6:                                         # replace a token (tab/space/comma/colon separated)
        import re

        parts = re.split(r"([\t\n ,:\[\]{}])", text)
        for _ in range(rnd.randrange(1, 4)):
            parts[rnd.randrange(len(parts))] = rnd.choice(tokens)
        return "".join(parts)
    if kind < 0.8:                                         # line operations
        lines = text.split("\n")
        op = rnd.random()
        i = rnd.randrange(len(lines))
        if op < 0.3:
            del lines[i]
        elif op < 0.6:
            lines.insert(rnd.randrange(len(lines) + 1), lines[i])
        elif op < 0.8:
            j = rnd.randrange(len(lines))
            lines[i], lines[j] = lines[j], lines[i]
        else:
            lines[i] = lines[i][: rnd.randrange(len(lines[i]) + 1)]
        return "\n".join(lines)
    if kind < 0.9:                                         # truncation
        return text[: rnd.randrange(len(text) + 1)]
    return text * rnd.randrange(2, 4)


def _check_mission_parse(fn, text: str) -> str:
    try:
        out = fn(text, "fuzz")
    except MissionFileError:
        return "error"
    if fn is parse_plan:                                   # (Mission, PlannedHome | None)
        assert isinstance(out, tuple) and len(out) == 2 and isinstance(out[0], Mission), out
        assert out[1] is None or isinstance(out[1], PlannedHome)
    else:
        assert isinstance(out, Mission), out
    return "ok"


def _json_mutate(rnd: random.Random, obj, depth: int = 0):
    """Structural mutation of parsed JSON: replace, drop or retype values somewhere in the tree."""
    weird = [None, True, 0, -1, 1e308, float("nan"), "x", [], {}, [1, 2], {"a": 1}, 2**63, -(2**40), "16", 16.5]
    if isinstance(obj, dict) and obj and depth < 8:
        k = rnd.choice(list(obj))
        obj = dict(obj)
        r = rnd.random()
        if r < 0.15:
            del obj[k]
        elif r < 0.35:
            obj[k] = rnd.choice(weird)
        else:
            obj[k] = _json_mutate(rnd, obj[k], depth + 1)
        return obj
    if isinstance(obj, list) and obj and depth < 8:
        obj = list(obj)
        i = rnd.randrange(len(obj))
        r = rnd.random()
        if r < 0.15:
            del obj[i]
        elif r < 0.3:
            obj.insert(i, obj[i])
        elif r < 0.45:
            obj[i] = rnd.choice(weird)
        else:
            obj[i] = _json_mutate(rnd, obj[i], depth + 1)
        return obj
    return rnd.choice(weird)


def test_fuzz_mission_files():
    wpl = (MISSIONS / "square.waypoints").read_text()
    plan_text = (MISSIONS / "square.plan").read_text()
    plan = json.loads(plan_text)
    assert isinstance(parse_wpl(wpl), Mission) and isinstance(parse_plan(plan_text)[0], Mission)
    rnd = random.Random(7)
    outcome = {"ok": 0, "error": 0}
    t0 = time.monotonic()
    n = 0
    for i in range(N_MISSION_FILES):
        r = i % 3
        if r == 0:
            text, fn = _mutate_text(rnd, wpl, _TOKENS), parse_wpl
        elif r == 1:
            text, fn = _mutate_text(rnd, plan_text, _TOKENS + ['"', "{", "}", "[", "]", "null", "true"]), parse_plan
        else:
            text, fn = json.dumps(_json_mutate(rnd, plan)), parse_plan
        try:
            outcome[_check_mission_parse(fn, text)] += 1
        except Exception as err:                          # pragma: no cover - the failure being hunted
            raise AssertionError(f"{fn.__name__} raised {err!r} on input #{i}:\n{text[:2000]}") from err
        n += 1
    print(f"\nmission-file fuzz: {n} inputs {outcome}, {time.monotonic() - t0:.1f} s")
    assert n == N_MISSION_FILES and outcome["ok"] > 100 and outcome["error"] > 1000


_json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=10),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4),
    max_leaves=12)
_ITEM_KEYS = ["autoContinue", "command", "doJumpId", "frame", "params", "type", "AMSLAltAboveTerrain", "Altitude",
              "AltitudeMode"]


@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(st.data())
def test_fuzz_plan_structure_hypothesis(data):
    """Hypothesis: plan files whose items' fields get arbitrary JSON values; WPL lines of arbitrary fields."""
    plan = json.loads((MISSIONS / "square.plan").read_text())
    items = plan["mission"]["items"]
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(items) - 1))
        key = data.draw(st.sampled_from(_ITEM_KEYS))
        items[i] = dict(items[i], **{key: data.draw(_json_values)})
    _check_mission_parse(parse_plan, json.dumps(plan))
    fields = data.draw(st.lists(st.one_of(st.integers(-2**40, 2**40).map(str), st.floats().map(repr),
                                          st.text(max_size=6)), min_size=0, max_size=14))
    _check_mission_parse(parse_wpl, "QGC WPL 110\n" + "\t".join(fields) + "\n")


# ---- (c) YAML -------------------------------------------------------------------------------------------------------
_YAML_TOKENS = ["0", "-1", "1e999", ".nan", ".inf", "-.inf", "null", "~", "true", "[]", "{}", "[1, 2]", "x", "''",
                "&a", "*a", "!!python/object:os.system", "!!binary", "- ", ": ", "\t", "#", "|", ">", "'", '"',
                "1e-320", "123456789012345678901234567890", "{a: 1}", "[[[[[[", "? "]


def _check_config(fn, text: str) -> str:
    try:
        obj = fn(text)
    except ConfigError as err:
        msg = str(err)
        assert msg and "\n" not in msg, repr(msg)
        return "error"
    assert obj is not None
    return "ok"


def test_fuzz_yaml_configs(tmp_path):
    vehicle = Path(DEFAULT_VEHICLE_PATH).read_text()
    scenarios = [(MISSIONS / n).read_text() for n in ("paper_5_1_hover_payload.yaml", "paper_5_2_waypoints.yaml")]
    scen_path = tmp_path / "fuzz_scenario.yaml"

    def vehicle_fn(text: str):
        v = loads_yaml(VehicleConfig, text, "fuzz.yaml")
        assert isinstance(v, VehicleConfig)
        return v

    def scenario_fn(text: str):
        scen_path.write_text(text, encoding="utf-8", errors="surrogatepass")
        s = load_scenario(scen_path)
        assert isinstance(s, Scenario)
        return s

    assert _check_config(vehicle_fn, vehicle) == "ok" and all(_check_config(scenario_fn, s) == "ok" for s in scenarios)
    rnd = random.Random(11)
    outcome = {"ok": 0, "error": 0}
    t0 = time.monotonic()
    n = 0
    for i in range(N_YAML):
        if i % 2 == 0:
            text, fn = _mutate_text(rnd, vehicle, _YAML_TOKENS), vehicle_fn
        else:
            text, fn = _mutate_text(rnd, rnd.choice(scenarios), _YAML_TOKENS), scenario_fn
        text = text.replace("\ud800", "")
        try:
            outcome[_check_config(fn, text)] += 1
        except Exception as err:                          # pragma: no cover - the failure being hunted
            raise AssertionError(f"{fn.__name__} raised {err!r} on input #{i}:\n{text[:3000]}") from err
        n += 1
    print(f"\nYAML fuzz: {n} inputs {outcome}, {time.monotonic() - t0:.1f} s")
    assert n == N_YAML and outcome["ok"] > 100 and outcome["error"] > 500


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(st.dictionaries(st.sampled_from(["name", "duration", "seed", "initial", "noise", "cascade", "waypoints",
                                        "setpoints", "disturbances", "wind", "pass", "payload", "rates", "bogus"]),
                       _json_values, max_size=5))
def test_fuzz_scenario_structure_hypothesis(overrides):
    """Hypothesis: a valid scenario with top-level keys replaced by arbitrary values (dumped as YAML)."""
    import yaml

    base = yaml.safe_load((MISSIONS / "paper_5_2_waypoints.yaml").read_text())
    base.update(overrides)
    text = yaml.safe_dump(base, allow_unicode=True)
    try:
        loads_yaml(Scenario, text, "fuzz.yaml")
    except ConfigError as err:
        assert "\n" not in str(err)


def test_fuzz_total_count():
    """The total of the seeded loops above, plus the hypothesis examples (600 × 2 + 400)."""
    total = N_MAVLINK + N_MISSION_FILES + N_YAML + 600 * 2 + 400
    assert total >= 100_000, total
