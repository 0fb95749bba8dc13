"""Mission files: QGC WPL 110 plain text and QGroundControl ``.plan`` JSON, both read into a :class:`Mission`.

QGC WPL 110 (devguide file_formats): a header line ``QGC WPL 110`` then one item per line, tab-separated::

    <seq> <current> <frame> <command> <p1> <p2> <p3> <p4> <lat|x> <lon|y> <alt|z> <autocontinue>

Latitude/longitude are degrees for global frames. Fields may be separated by any whitespace on reading (as
pymavlink's ``mavwp`` does); we write tabs. Lines starting with ``#`` and blank lines are skipped. Sequence numbers
must run 0, 1, 2, … (a file that skips or repeats one is rejected rather than silently renumbered).

Home line. Our vehicle follows PX4: seq 0 is the first real item, so by default *every* line is an item. Files
made for ArduPilot (QGC, Mission Planner, MAVProxy) usually start with a home line: seq 0, frame 0 (GLOBAL),
command 16 (NAV_WAYPOINT). Pass ``drop_home=True`` to remove that line; the other items are then renumbered from 0
and every DO_JUMP target is decremented so it still points at the same item. ``drop_home=True`` on a file whose
line 0 is not such a home line raises :class:`MissionFileError` (we never drop a real item by guessing).

``.plan`` (QGC dev guide, "Plan File Format"): JSON with ``fileType: "Plan"`` and ``mission.items`` (mission
``version`` 2). Each ``SimpleItem`` has ``command``, ``frame``, ``params`` (seven numbers; ``null`` = NaN),
``autoContinue`` and an optional ``doJumpId``. QGC numbers ``doJumpId`` from 1 and stores a DO_JUMP's target as the
*doJumpId* of the target item; we translate it to the target's 0-based seq on reading and back on writing.
``ComplexItem`` entries (survey, corridor scan, structure scan) are rejected with a clear error: QGC expands them
into simple items only when it uploads. A ``.plan`` has no ``current`` flag; item 0 gets ``current=1``, as in the
WPL files QGC writes. ``plannedHomePosition`` (lat, lon, AMSL alt) is available through
:func:`read_plan_home`; geofence and rally sections are ignored.

Errors are :class:`MissionFileError` (a ``ValueError``) whose message is one line naming the file and the line
(WPL) or item (``.plan``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from .items import (
    DEFAULT_MAX_ITEMS, GLOBAL_FRAMES, INT32_MAX, LOCAL_FRAMES, Mission, MissionItem, check_plan, result_name,
)

__all__ = [
    "MissionFileError", "PlannedHome", "WPL_HEADER",
    "parse_wpl", "read_wpl", "format_wpl", "write_wpl",
    "parse_plan", "read_plan", "read_plan_home", "format_plan", "write_plan",
    "load_mission", "save_mission",
]

WPL_HEADER = "QGC WPL 110"
_JUMP = mavlink.MAV_CMD_DO_JUMP


class MissionFileError(ValueError):
    """A mission file is wrong. ``str(err)`` is one line: ``file: line N: what is wrong`` (or ``items[i]``)."""

    def __init__(self, source: str, where: str, message: str):
        self.source = source
        self.where = where
        self.detail = message
        super().__init__(f"{source}: {where}: {message}" if where else f"{source}: {message}")

    def __reduce__(self):  # picklable (worker processes)
        return type(self), (self.source, self.where, self.detail)


@dataclass(frozen=True)
class PlannedHome:
    """QGC's planned home position: latitude, longitude (deg) and altitude AMSL (m)."""

    lat_deg: float
    lon_deg: float
    alt_m: float


# --------------------------------------------------------------------------------------------------------------
# QGC WPL 110
# --------------------------------------------------------------------------------------------------------------
def _is_home_line(item: MissionItem) -> bool:
    return item.seq == 0 and item.frame == mavlink.MAV_FRAME_GLOBAL and item.command == mavlink.MAV_CMD_NAV_WAYPOINT


def _validate(mission: Mission, source: str, where_of: list[str], max_items: int) -> None:
    verdict = check_plan(mission.items, mission.mission_type, max_items)
    if verdict.ok:
        return
    where = where_of[verdict.seq] if verdict.seq is not None and verdict.seq < len(where_of) else ""
    raise MissionFileError(source, where, f"{verdict.reason} ({result_name(verdict.result)})")


def parse_wpl(text: str, source: str = "<string>", *, drop_home: bool = False, validate: bool = True,
              mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION,
              max_items: int = DEFAULT_MAX_ITEMS) -> Mission:
    """Parse QGC WPL 110 text.

    Parameters
    ----------
    text : file contents.
    source : name used in error messages (the file path).
    drop_home : drop an ArduPilot-style home line 0 and renumber (see module docstring).
    validate : also check every item and the plan (supported commands, frames, ranges, DO_JUMP targets).
    mission_type : ``MAV_MISSION_TYPE`` given to the items.
    max_items : plan capacity used by the validation.

    Raises
    ------
    MissionFileError
        On a missing header, a malformed line, a sequence gap or (with ``validate``) an invalid item.
    """
    lines = text.lstrip("\ufeff").splitlines()
    n = 0
    while n < len(lines) and not lines[n].strip():
        n += 1
    if n == len(lines) or lines[n].strip() != WPL_HEADER:
        got = lines[n].strip()[:40] if n < len(lines) else "an empty file"
        raise MissionFileError(source, f"line {n + 1}", f"expected header {WPL_HEADER!r}, got {got!r}")
    items: list[MissionItem] = []
    where_of: list[str] = []
    for lineno, raw in enumerate(lines[n + 1:], start=n + 2):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        where = f"line {lineno}"
        fields = line.split()
        if len(fields) != 12:
            raise MissionFileError(source, where, f"expected 12 tab-separated fields, got {len(fields)}")
        try:
            seq, current, frame, command = (int(f) for f in fields[0:4])
            autocontinue = int(fields[11])
        except ValueError:
            raise MissionFileError(source, where, "seq, current, frame, command and autocontinue must be integers "
                                                  f"(got {fields[0:4] + fields[11:12]})") from None
        try:
            params = [float(f) for f in fields[4:11]]
        except ValueError:
            raise MissionFileError(source, where, f"params 1-7 must be numbers (got {fields[4:11]})") from None
        if seq != len(items):
            raise MissionFileError(source, where, f"sequence number {seq}, expected {len(items)}")
        if current not in (0, 1) or autocontinue not in (0, 1):
            raise MissionFileError(source, where, "current and autocontinue must be 0 or 1")
        if not (0 <= frame <= 255 and 0 <= command <= 65535):
            raise MissionFileError(source, where, f"frame {frame} or command {command} out of range")
        items.append(MissionItem.from_floats(seq, frame, command, params, current=current,
                                             autocontinue=autocontinue, mission_type=mission_type))
        where_of.append(where)
    if drop_home:
        if not items or not _is_home_line(items[0]):
            where = where_of[0] if where_of else f"line {n + 1}"
            raise MissionFileError(source, where, "drop_home=True but the first item is not a home line "
                                                  "(seq 0, frame 0, command 16)")
        rest = []
        for it, where in zip(items[1:], where_of[1:]):
            if it.command == _JUMP and math.isfinite(it.param1):
                if it.param1 < 1:
                    raise MissionFileError(source, where, "DO_JUMP targets the dropped home line")
                it = it.replace(param1=it.param1 - 1)
            rest.append(it.replace(seq=it.seq - 1))
        items, where_of = rest, where_of[1:]
    mission = Mission(tuple(items), mission_type)
    if validate:
        _validate(mission, source, where_of, max_items)
    return mission


def read_wpl(path: str | Path, *, drop_home: bool = False, validate: bool = True,
             max_items: int = DEFAULT_MAX_ITEMS) -> Mission:
    """Read a QGC WPL 110 file (see :func:`parse_wpl`)."""
    path = Path(path)
    return parse_wpl(_read_text(path), str(path), drop_home=drop_home, validate=validate, max_items=max_items)


def _fmt(v: float) -> str:
    if math.isnan(v):
        return "nan"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return format(v, ".9g")  # 9 significant digits round-trip any float32


def _fmt_xy(value: int, frame: int) -> str:
    if value == INT32_MAX:
        return "nan"
    if frame in GLOBAL_FRAMES:
        return f"{value / 1e7:.7f}"
    if frame in LOCAL_FRAMES:
        return f"{value / 1e4:.4f}"
    return str(value)


def format_wpl(mission: Mission) -> str:
    """QGC WPL 110 text for a plan (tab-separated, one line per item, PX4 semantics: no home line)."""
    out = [WPL_HEADER]
    for it in mission:
        out.append("\t".join([
            str(it.seq), str(it.current), str(it.frame), str(it.command),
            _fmt(it.param1), _fmt(it.param2), _fmt(it.param3), _fmt(it.param4),
            _fmt_xy(it.x, it.frame), _fmt_xy(it.y, it.frame), _fmt(it.z), str(it.autocontinue),
        ]))
    return "\n".join(out) + "\n"


def write_wpl(mission: Mission, path: str | Path) -> None:
    """Write a plan as a QGC WPL 110 file."""
    Path(path).write_text(format_wpl(mission), encoding="utf-8")


# --------------------------------------------------------------------------------------------------------------
# QGroundControl .plan
# --------------------------------------------------------------------------------------------------------------
def _as_int(value: Any, source: str, where: str, key: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not float(value).is_integer():
        raise MissionFileError(source, where, f"{key}: expected an integer, got {value!r}")
    return int(value)


def _as_float(value: Any, source: str, where: str, key: str) -> float:
    if value is None:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MissionFileError(source, where, f"{key}: expected a number or null, got {value!r}")
    return float(value)


def _plan_items(text: str, source: str) -> tuple[list, dict]:
    """The ``mission.items`` list and the ``mission`` object of a ``.plan`` document, its header checked."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as err:
        raise MissionFileError(source, f"line {err.lineno}", f"invalid JSON: {err.msg}") from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        got = doc.get("fileType") if isinstance(doc, dict) else type(doc).__name__
        raise MissionFileError(source, "fileType", f"expected 'Plan', got {got!r}")
    mission_doc = doc.get("mission")
    if not isinstance(mission_doc, dict):
        raise MissionFileError(source, "mission", "missing or not an object")
    version = mission_doc.get("version", 2)
    if version != 2:
        raise MissionFileError(source, "mission.version", f"version {version!r} not supported (expected 2; "
                                                          "re-save the plan with a current QGroundControl)")
    raw_items = mission_doc.get("items")
    if not isinstance(raw_items, list):
        raise MissionFileError(source, "mission.items", "missing or not a list")
    return raw_items, mission_doc


def _plan_item(raw: Any, seq: int, source: str, where: str) -> tuple[MissionItem, int | None]:
    """One ``SimpleItem`` as item ``seq``, and its ``doJumpId`` (None if it has none)."""
    if not isinstance(raw, dict):
        raise MissionFileError(source, where, "expected an object")
    kind = raw.get("type")
    if kind == "ComplexItem":
        raise MissionFileError(source, where, f"ComplexItem {raw.get('complexItemType', '?')!r} is not "
                                              "supported; only SimpleItem (expand it in QGroundControl)")
    if kind != "SimpleItem":
        raise MissionFileError(source, where, f"type: expected 'SimpleItem', got {kind!r}")
    for key in ("command", "frame", "params"):
        if key not in raw:
            raise MissionFileError(source, where, f"missing {key!r}")
    command = _as_int(raw["command"], source, where, "command")
    frame = _as_int(raw["frame"], source, where, "frame")
    if not (0 <= frame <= 255 and 0 <= command <= 65535):
        raise MissionFileError(source, where, f"frame {frame} or command {command} out of range")
    params = raw["params"]
    if not isinstance(params, list) or len(params) != 7:
        raise MissionFileError(source, where, "params: expected a list of 7 numbers/null")
    values = [_as_float(v, source, where, f"params[{k}]") for k, v in enumerate(params)]
    auto = raw.get("autoContinue", True)
    if auto not in (True, False, 0, 1):
        raise MissionFileError(source, where, f"autoContinue: expected true/false, got {auto!r}")
    jid = None
    if "doJumpId" in raw and raw["doJumpId"] is not None:
        jid = _as_int(raw["doJumpId"], source, where, "doJumpId")
    item = MissionItem.from_floats(seq, frame, command, values, current=int(seq == 0), autocontinue=int(bool(auto)))
    return item, jid


def _resolve_jumps(items: list[MissionItem], where_of: list[str], jump_ids: dict[int, int],
                   source: str) -> list[MissionItem]:
    """The items with each DO_JUMP's target turned from a ``doJumpId`` into the sequence number of that item."""
    resolved = []
    for it, where in zip(items, where_of):
        if it.command == _JUMP:
            if not (math.isfinite(it.param1) and it.param1.is_integer()):
                raise MissionFileError(source, where, f"DO_JUMP target {it.param1!r} is not a doJumpId")
            target = jump_ids.get(int(it.param1))
            if target is None:
                raise MissionFileError(source, where, f"DO_JUMP to doJumpId {int(it.param1)}, which no item has")
            it = it.replace(param1=float(target))
        resolved.append(it)
    return resolved


def _planned_home(mission_doc: dict, source: str) -> PlannedHome | None:
    raw_home = mission_doc.get("plannedHomePosition")
    if raw_home is None:
        return None
    if not isinstance(raw_home, list) or len(raw_home) != 3:
        raise MissionFileError(source, "mission.plannedHomePosition", "expected [lat, lon, alt]")
    lat, lon, alt = (_as_float(v, source, "mission.plannedHomePosition", "value") for v in raw_home)
    return PlannedHome(lat, lon, alt)


def parse_plan(text: str, source: str = "<string>", *, validate: bool = True,
               max_items: int = DEFAULT_MAX_ITEMS) -> tuple[Mission, PlannedHome | None]:
    """Parse QGC ``.plan`` JSON into the flight plan and the planned home position.

    Raises
    ------
    MissionFileError
        On invalid JSON, a wrong ``fileType``/``version``, a ``ComplexItem``, a malformed item, a DO_JUMP to an
        unknown ``doJumpId`` or (with ``validate``) an invalid item.
    """
    raw_items, mission_doc = _plan_items(text, source)
    items: list[MissionItem] = []
    where_of: list[str] = []
    jump_ids: dict[int, int] = {}
    for i, raw in enumerate(raw_items):
        where = f"mission.items[{i}]"
        item, jid = _plan_item(raw, len(items), source, where)
        if jid is not None:
            if jid in jump_ids:
                raise MissionFileError(source, where, f"doJumpId {jid} repeated (also items[{jump_ids[jid]}])")
            jump_ids[jid] = item.seq
        items.append(item)
        where_of.append(where)
    mission = Mission(tuple(_resolve_jumps(items, where_of, jump_ids, source)))
    if validate:
        _validate(mission, source, where_of, max_items)
    return mission, _planned_home(mission_doc, source)


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except OSError as err:     # strerror only: str(err) names the file again
        raise MissionFileError(str(path), "", f"cannot read: {err.strerror or err}") from None
    except UnicodeDecodeError as err:
        raise MissionFileError(str(path), "", f"cannot read: not UTF-8 text (byte {err.start})") from None


def read_plan(path: str | Path, *, validate: bool = True, max_items: int = DEFAULT_MAX_ITEMS) -> Mission:
    """Read the flight plan of a QGC ``.plan`` file (see :func:`parse_plan`)."""
    path = Path(path)
    return parse_plan(_read_text(path), str(path), validate=validate, max_items=max_items)[0]


def read_plan_home(path: str | Path) -> PlannedHome | None:
    """The ``plannedHomePosition`` of a QGC ``.plan`` file, or None if it has none."""
    path = Path(path)
    return parse_plan(_read_text(path), str(path), validate=False)[1]


def _json_float(v: float) -> float | None:
    return v if math.isfinite(v) else None


def format_plan(mission: Mission, home: PlannedHome | None = None, *, hover_speed_m_s: float = 5.0) -> str:
    """QGC ``.plan`` JSON for a flight plan (PX4 firmware type, hexarotor vehicle type, SimpleItems only).

    ``doJumpId`` is ``seq + 1`` and a DO_JUMP's param1 is written as its target's doJumpId, as QGC does.
    """
    items = []
    for it in mission:
        p = list(it.float_params())
        if it.command == _JUMP and math.isfinite(p[0]):
            p[0] = p[0] + 1.0
        items.append({
            "autoContinue": bool(it.autocontinue),
            "command": it.command,
            "doJumpId": it.seq + 1,
            "frame": it.frame,
            "params": [_json_float(v) for v in p],
            "type": "SimpleItem",
        })
    mission_doc: dict[str, Any] = {
        "cruiseSpeed": 15,
        "firmwareType": mavlink.MAV_AUTOPILOT_PX4,
        "globalPlanAltitudeMode": 1,
        "hoverSpeed": hover_speed_m_s,
        "items": items,
        "vehicleType": mavlink.MAV_TYPE_HEXAROTOR,
        "version": 2,
    }
    if home is not None:
        mission_doc["plannedHomePosition"] = [home.lat_deg, home.lon_deg, home.alt_m]
    doc = {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "fahex_sitl",
        "mission": mission_doc,
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }
    return json.dumps(doc, indent=4, sort_keys=True, allow_nan=False) + "\n"


def write_plan(mission: Mission, path: str | Path, home: PlannedHome | None = None) -> None:
    """Write a flight plan as a QGC ``.plan`` file."""
    Path(path).write_text(format_plan(mission, home), encoding="utf-8")


# --------------------------------------------------------------------------------------------------------------
def load_mission(path: str | Path, *, drop_home: bool = False, validate: bool = True,
                 max_items: int = DEFAULT_MAX_ITEMS) -> Mission:
    """Read a WPL or ``.plan`` file, recognised by its content (``QGC WPL`` header or a JSON object).

    ``drop_home`` applies to WPL files only (a ``.plan`` never holds a home item).
    """
    path = Path(path)
    text = _read_text(path)
    if text.lstrip("\ufeff \t\r\n").startswith("{"):
        return parse_plan(text, str(path), validate=validate, max_items=max_items)[0]
    return parse_wpl(text, str(path), drop_home=drop_home, validate=validate, max_items=max_items)


def save_mission(mission: Mission, path: str | Path, home: PlannedHome | None = None) -> None:
    """Write ``.plan`` JSON if ``path`` ends in ``.plan``, QGC WPL 110 otherwise."""
    if Path(path).suffix.lower() == ".plan":
        write_plan(mission, path, home)
    else:
        write_wpl(mission, path)
