"""Mission files: QGC WPL 110 and QGC .plan read into the same Mission, with one-line errors naming file and line."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fahex_sitl.mission.files import (
    MissionFileError, PlannedHome, format_plan, format_wpl, load_mission, parse_plan, parse_wpl, read_plan,
    read_plan_home, read_wpl, save_mission,
)
from fahex_sitl.mission.items import Mission, MissionItem

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
HOME = (47.397742, 8.545594)  # PX4 SITL default home (PX4_HOME_LAT/LON)
NAN = math.nan


def _ground_distance_m(a: MissionItem, b: MissionItem) -> float:
    """Equirectangular distance, ample for 20 m."""
    r = 6378137.0
    dn = math.radians(b.lat_deg - a.lat_deg) * r
    de = math.radians(b.lon_deg - a.lon_deg) * r * math.cos(math.radians(a.lat_deg))
    return math.hypot(dn, de)


# --- the example files -----------------------------------------------------------------------------------------
def test_square_files_describe_the_same_valid_mission():
    wpl = read_wpl(MISSIONS / "square.waypoints")
    plan = read_plan(MISSIONS / "square.plan")
    assert wpl == plan
    assert wpl.validate().ok
    assert [it.command for it in wpl] == [22, 16, 16, 16, 16, 20]
    takeoff, *corners, rtl = wpl
    assert takeoff.frame == 3 and takeoff.z == 10.0  # relative altitude
    for wp in corners:
        assert wp.frame == 3 and 10.0 <= wp.z <= 15.0
        assert wp.param1 == 1.0 and wp.param2 == 1.0  # hold 1 s, acceptance radius 1 m
        centre = MissionItem(0, 3, 16, x=round(HOME[0] * 1e7), y=round(HOME[1] * 1e7))
        assert _ground_distance_m(centre, wp) == pytest.approx(10.0 * math.sqrt(2.0), abs=0.05)
    sides = [_ground_distance_m(corners[i], corners[(i + 1) % 4]) for i in range(4)]
    assert sides == pytest.approx([20.0] * 4, abs=0.05)
    home = read_plan_home(MISSIONS / "square.plan")
    assert home == PlannedHome(HOME[0], HOME[1], 488.0)


def test_square_waypoints_line_zero_is_takeoff_not_home():
    """PX4 semantics: a MAVProxy `wp load` uploads line 0 as item 0, so it must be NAV_TAKEOFF."""
    text = (MISSIONS / "square.waypoints").read_text()
    first = text.splitlines()[1].split("\t")
    assert first[0] == "0" and first[3] == "22"
    with pytest.raises(MissionFileError, match="not a home line"):
        read_wpl(MISSIONS / "square.waypoints", drop_home=True)


# --- round trips -----------------------------------------------------------------------------------------------
def _sample_mission() -> Mission:
    lat, lon = (round(v * 1e7) for v in HOME)
    return Mission.from_items([
        MissionItem(0, 3, 22, current=1, param4=NAN, x=lat, y=lon, z=10.0),
        MissionItem(0, 6, 16, param1=2.5, param2=0.7, param4=90.0, x=lat + 900, y=lon - 1300, z=12.25),
        MissionItem(0, 2, 178, param1=1, param2=3.5, param3=-1),
        MissionItem(0, 5, 19, param1=4.0, x=lat, y=lon + 10, z=500.5),
        MissionItem(0, 2, 177, param1=1, param2=2),
        MissionItem(0, 2, 93, param1=1.5, param2=-1, param3=-1, param4=-1),
        MissionItem(0, 0, 17, x=lat - 1, y=lon, z=480.0),
        MissionItem(0, 2, 179, param1=1),
        MissionItem(0, 3, 21, param4=NAN, x=lat, y=lon, z=0.0),
    ])


def test_wpl_round_trip_is_exact():
    m = _sample_mission()
    assert m.validate().ok
    text = format_wpl(m)
    assert text.startswith("QGC WPL 110\n")
    assert all(len(line.split("\t")) == 12 for line in text.splitlines()[1:])
    assert parse_wpl(text, "x.waypoints") == m


def test_plan_round_trip_is_exact_and_do_jump_uses_doJumpId():
    m = _sample_mission()
    text = format_plan(m, PlannedHome(47.0, 8.0, 400.0))
    doc = json.loads(text)
    items = doc["mission"]["items"]
    assert doc["fileType"] == "Plan" and doc["mission"]["firmwareType"] == 12
    assert [it["doJumpId"] for it in items] == list(range(1, len(m) + 1))
    assert items[4]["command"] == 177 and items[4]["params"][0] == 2  # doJumpId of seq 1
    assert items[0]["params"][3] is None  # NaN yaw is JSON null, as QGC writes it
    mission, home = parse_plan(text, "x.plan")
    assert mission == m and home == PlannedHome(47.0, 8.0, 400.0)


_float32 = st.floats(width=32, allow_nan=True, allow_infinity=False)


@st.composite
def _valid_missions(draw) -> Mission:
    n = draw(st.integers(1, 8))
    items = []
    for i in range(n):
        kind = draw(st.sampled_from(["wp", "takeoff", "speed", "jump", "rtl", "loiter"]))
        lat = draw(st.integers(-900_000_000, 900_000_000))
        lon = draw(st.integers(-1_800_000_000, 1_800_000_000))
        alt = draw(st.floats(-100, 5000, width=32))
        frame = draw(st.sampled_from([0, 3, 5, 6]))
        if kind == "wp":
            it = MissionItem(i, frame, 16, param1=draw(st.floats(0, 100, width=32)),
                             param2=draw(st.floats(0, 50, width=32)), param3=draw(_float32),
                             param4=draw(_float32), x=lat, y=lon, z=alt)
        elif kind == "takeoff":
            it = MissionItem(i, frame, 22, param4=draw(_float32), x=lat, y=lon, z=alt)
        elif kind == "loiter":
            it = MissionItem(i, frame, 19, param1=draw(st.floats(0, 600, width=32)), x=lat, y=lon, z=alt)
        elif kind == "speed":
            it = MissionItem(i, 2, 178, param1=1, param2=draw(st.floats(0, 20, width=32)), param3=-1)
        elif kind == "jump":
            it = MissionItem(i, 2, 177, param1=draw(st.integers(0, n - 1).filter(lambda t, i=i: t != i)),
                             param2=draw(st.integers(0, 5)))
        else:
            it = MissionItem(i, 2, 20)
        items.append(it.replace(current=int(i == 0), autocontinue=draw(st.sampled_from([0, 1]))))
    return Mission(tuple(items))


@settings(max_examples=60, deadline=None)
@given(_valid_missions())
def test_any_valid_mission_round_trips_through_both_formats(m: Mission):
    if len(m) == 1 and m[0].command == 177:
        return  # a lone DO_JUMP can only target itself, which is invalid; the strategy filters it out
    assert m.validate().ok, m.validate()
    assert parse_wpl(format_wpl(m)) == m
    assert parse_plan(format_plan(m))[0] == m


# --- home line ---------------------------------------------------------------------------------------------------
ARDUPILOT_FILE = """QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488.0\t1
1\t0\t3\t22\t0\t0\t0\t0\t47.397742\t8.545594\t10\t1
2\t0\t3\t16\t0\t0\t0\t0\t47.3978\t8.5457\t10\t1
3\t0\t2\t177\t2\t1\t0\t0\t0\t0\t0\t1
4\t0\t2\t20\t0\t0\t0\t0\t0\t0\t0\t1
"""


def test_home_line_kept_by_default_px4_semantics():
    m = parse_wpl(ARDUPILOT_FILE, "ap.waypoints")
    assert len(m) == 5 and m[0].command == 16 and m[0].frame == 0 and m[0].z == 488.0


def test_drop_home_renumbers_and_retargets_do_jump():
    m = parse_wpl(ARDUPILOT_FILE, "ap.waypoints", drop_home=True)
    assert [it.seq for it in m] == [0, 1, 2, 3]
    assert [it.command for it in m] == [22, 16, 177, 20]
    assert m[2].param1 == 1.0  # still points at the waypoint
    assert m.validate().ok


def test_drop_home_refuses_a_jump_to_the_home_line():
    text = ARDUPILOT_FILE.replace("3\t0\t2\t177\t2", "3\t0\t2\t177\t0")
    with pytest.raises(MissionFileError, match=r"ap\.waypoints: line 5: DO_JUMP targets the dropped home line"):
        parse_wpl(text, "ap.waypoints", drop_home=True)


# --- bad files ---------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("text, match", [
    ("", r"bad\.txt: line 1: expected header 'QGC WPL 110'"),
    ("QGC WPL 100\n", r"line 1: expected header"),
    ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t1\t2\n", r"line 2: expected 12 tab-separated fields, got 10"),
    ("QGC WPL 110\n0\t1\t3\tX\t0\t0\t0\t0\t47\t8\t10\t1\n", r"line 2: .*must be integers"),
    ("QGC WPL 110\n0\t1\t3\t16\t0\t0\t0\t0\t47\tE\t10\t1\n", r"line 2: params 1-7 must be numbers"),
    ("QGC WPL 110\n# comment\n\n1\t1\t3\t16\t0\t0\t0\t0\t47\t8\t10\t1\n", r"line 4: sequence number 1, expected 0"),
    ("QGC WPL 110\n0\t1\t3\t16\t0\t0\t0\t0\t47\t8\t10\t1\n0\t0\t3\t16\t0\t0\t0\t0\t47\t8\t10\t1\n",
     r"line 3: sequence number 0, expected 1"),
    ("QGC WPL 110\n0\t1\t3\t183\t0\t0\t0\t0\t47\t8\t10\t1\n", r"line 2: command 183 not supported "
                                                             r"\(MAV_MISSION_UNSUPPORTED\)"),
    ("QGC WPL 110\n0\t1\t1\t16\t0\t0\t0\t0\t47\t8\t10\t1\n", r"line 2: .*MAV_MISSION_UNSUPPORTED_FRAME"),
    ("QGC WPL 110\n0\t1\t3\t16\t0\t0\t0\t0\t97\t8\t10\t1\n", r"line 2: latitude 97.0 out of range"),
    ("QGC WPL 110\n0\t1\t3\t16\t0\t0\t0\t0\tnan\t8\t10\t1\n", r"line 2: latitude nan out of range"),
    ("QGC WPL 110\n0\t1\t3\t16\t0\t0\t0\t0\t47\t8\t10\t1\n1\t0\t2\t177\t7\t1\t0\t0\t0\t0\t0\t1\n",
     r"line 3: DO_JUMP to item 7 .*MAV_MISSION_INVALID_SEQUENCE"),
])
def test_bad_wpl_names_file_and_line(text: str, match: str):
    with pytest.raises(MissionFileError, match=match) as info:
        parse_wpl(text, "bad.txt")
    assert isinstance(info.value, ValueError)
    assert "\n" not in str(info.value) and str(info.value).startswith("bad.txt: ")


def test_validate_false_reads_unsupported_commands():
    m = parse_wpl("QGC WPL 110\n0\t1\t3\t183\t0\t0\t0\t0\t47\t8\t10\t1\n", validate=False)
    assert m[0].command == 183 and not m.validate().ok


def _plan(items, **mission) -> str:
    doc = {"fileType": "Plan", "version": 1, "mission": {"version": 2, "items": items, **mission}}
    return json.dumps(doc)


def _simple(command=16, frame=3, params=(0, 0, 0, None, 47.3, 8.5, 10), **extra):
    return {"type": "SimpleItem", "command": command, "frame": frame, "params": list(params),
            "autoContinue": True, **extra}


@pytest.mark.parametrize("text, match", [
    ("{not json", r"p\.plan: line 1: invalid JSON"),
    (json.dumps({"fileType": "Mission"}), r"p\.plan: fileType: expected 'Plan', got 'Mission'"),
    (json.dumps({"fileType": "Plan"}), r"p\.plan: mission: missing"),
    (_plan([_simple()], version=1) .replace('"version": 2, ', ''), r"mission\.version: version 1 not supported"),
    (_plan([_simple(), {"type": "ComplexItem", "complexItemType": "survey"}]),
     r"p\.plan: mission\.items\[1\]: ComplexItem 'survey' is not supported"),
    (_plan([_simple(params=(0, 0, 0))]), r"mission\.items\[0\]: params: expected a list of 7"),
    (_plan([_simple(command="16")]), r"mission\.items\[0\]: command: expected an integer"),
    (_plan([_simple(params=(0, 0, 0, "x", 47, 8, 10))]), r"items\[0\]: params\[3\]: expected a number or null"),
    (_plan([_simple(doJumpId=1), _simple(177, 2, (5, 1, 0, 0, 0, 0, 0), doJumpId=2)]),
     r"mission\.items\[1\]: DO_JUMP to doJumpId 5, which no item has"),
    (_plan([_simple(params=(0, -3, 0, None, 47.3, 8.5, 10))]),
     r"mission\.items\[0\]: acceptance radius -3.0 m must be >= 0 \(MAV_MISSION_INVALID_PARAM2\)"),
    (_plan([_simple()], plannedHomePosition=[47.3, 8.5]), r"mission\.plannedHomePosition: expected \[lat"),
])
def test_bad_plan_names_file_and_item(text: str, match: str):
    with pytest.raises(MissionFileError, match=match) as info:
        parse_plan(text, "p.plan")
    assert "\n" not in str(info.value)


def test_plan_do_jump_is_translated_from_doJumpId_to_seq():
    items = [_simple(doJumpId=10), _simple(doJumpId=20), _simple(177, 2, (10, 3, 0, 0, 0, 0, 0), doJumpId=30)]
    mission, home = parse_plan(_plan(items), "p.plan")
    assert home is None
    assert mission[2].param1 == 0.0 and mission[2].param2 == 3.0
    assert mission.validate().ok


def test_load_and_save_pick_the_format(tmp_path: Path):
    m = _sample_mission()
    save_mission(m, tmp_path / "a.plan", PlannedHome(*HOME, 488.0))
    save_mission(m, tmp_path / "a.waypoints")
    assert (tmp_path / "a.plan").read_text().lstrip().startswith("{")
    assert (tmp_path / "a.waypoints").read_text().startswith("QGC WPL 110")
    assert load_mission(tmp_path / "a.plan") == m == load_mission(tmp_path / "a.waypoints")


def test_unreadable_file_is_a_mission_file_error(tmp_path: Path):
    with pytest.raises(MissionFileError, match="cannot read"):
        read_wpl(tmp_path / "missing.waypoints")
