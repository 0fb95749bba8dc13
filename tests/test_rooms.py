"""The SITL's rooms at work, in process: the console and the flight log read what the vehicle announced as typed
events (never a STATUSTEXT decoded back), the mission plan has one owner, no module writes into another object's
private attributes, and a COMMAND_LONG walks down the rooms without climbing back (the call tracer of
``tools/walk_trace.py`` over an in-process daemon)."""

from __future__ import annotations

import ast
import importlib.util
import io
import sys
from pathlib import Path

from test_sitl_protocol import Bench, M, _hop, of_type, wp

from fahex_sitl.mavlink.messages import StatusText
from fahex_sitl.sitl.autopilot import ItemReached, LandedChanged
from fahex_sitl.sitl.process.console import Console

ROOT = Path(__file__).resolve().parent.parent


def _texts(said) -> list[str]:
    return [e.text for e in said if isinstance(e, StatusText)]


def test_every_text_the_vehicle_broadcasts_is_announced_as_said():
    b = Bench()
    b.tick()
    b.mv.take_announcements()                                              # whatever the start-up said
    long_refusal = "x" * 80
    r, out = b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 7)                 # the MAVLink side's own refusal
    said = _texts(b.mv.take_announcements())
    assert r == M.MAV_RESULT_DENIED and said == ["Arm/disarm: param1 7.0 must be 0 or 1"]
    assert [m.text for m in of_type(out, "STATUSTEXT")] == said
    b.send(M.MAVLink_mission_count_message(1, 1, 5000, 0))                  # the mission server's text
    assert _texts(b.mv.take_announcements()) == ["Mission rejected: 5000 items, max 1000"]
    b.ap.events.say(long_refusal, M.MAV_SEVERITY_CRITICAL)                 # an autopilot text longer than the field
    out = b.tick()
    said = b.mv.take_announcements()
    assert said == [StatusText(long_refusal, M.MAV_SEVERITY_CRITICAL)]      # whole, with its severity
    assert [m.text for m in of_type(out, "STATUSTEXT")] == [long_refusal[:50]]
    assert b.mv.take_announcements() == []                                 # taken once


def test_the_console_prints_the_events_not_the_packets():
    stream = io.StringIO()
    Console(stream=stream).show([StatusText("y" * 60, M.MAV_SEVERITY_WARNING), ItemReached(3),
                                 LandedChanged(M.MAV_LANDED_STATE_TAKEOFF), LandedChanged(M.MAV_LANDED_STATE_LANDING)],
                                12.5)
    assert stream.getvalue().splitlines() == [f"fahex-sitl: WARN  [   12.50 s] {'y' * 60}",
                                              "fahex-sitl: INFO  [   12.50 s] Mission item 3 reached",
                                              "fahex-sitl: INFO  [   12.50 s] Takeoff detected"]
    quiet = io.StringIO()
    Console(quiet=True, stream=quiet).show([StatusText("Armed")], 0.0)
    assert quiet.getvalue() == ""


def test_the_mission_plan_has_one_owner():
    b = Bench()
    store = b.ap.missions
    assert b.mv.mission_server.store is store and b.ap.executor.store is store
    assert b.upload([wp(*_hop(3 * i, 0), 3.0) for i in range(3)]) == M.MAV_MISSION_ACCEPTED
    assert b.ap.mission is store.mission is b.mv.mission_server.mission
    assert b.ap.set_current(2).ok and store.current_seq == 2 == b.mv.mission_server.mission_current().seq
    assert not hasattr(b.ap.executor, "_own_plan") and not hasattr(b.mv.mission_server, "_plans")


def _private_writes(path: Path) -> list[str]:
    """Assignments to ``<x>._name`` or ``<x>._name[...]`` where ``x`` is not ``self`` / ``cls``."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        targets = node.targets if isinstance(node, ast.Assign) else (
            [node.target] if isinstance(node, (ast.AugAssign, ast.AnnAssign)) else [])
        for t in targets:
            while isinstance(t, ast.Subscript):
                t = t.value
            if (isinstance(t, ast.Attribute) and t.attr.startswith("_") and not t.attr.startswith("__")
                    and not (isinstance(t.value, ast.Name) and t.value.id in ("self", "cls"))):
                out.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    return out


def test_no_module_of_the_sitl_writes_another_objects_private_attributes():
    found = [w for p in sorted((ROOT / "fahex_sitl" / "sitl").rglob("*.py")) for w in _private_writes(p)]
    assert found == []


def test_the_private_write_check_sees_one(tmp_path):
    p = tmp_path / "fahex_sitl" / "x.py"
    p.parent.mkdir()
    p.write_text("def install(mv):\n    mv._handlers['A'] = 1\n    self_like = mv\n    self_like._n += 1\n")
    global ROOT
    root, ROOT = ROOT, tmp_path
    try:
        assert _private_writes(p) == ["fahex_sitl/x.py:2", "fahex_sitl/x.py:4"]
    finally:
        ROOT = root


def _walk_trace():
    spec = importlib.util.spec_from_file_location("walk_trace", ROOT / "tools" / "walk_trace.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("walk_trace", mod)
    spec.loader.exec_module(mod)
    return mod


def test_a_command_long_walks_down_the_rooms():
    """The arm command through an in-process daemon: between packages no call climbs back up (floors from the import
    graph); the console line comes from the arming's event."""
    wt = _walk_trace()
    walk = wt.command_walk()
    g = wt.import_graph
    rooms = g.package_of()
    floors = g.heights(g.graph(g.arrows(), rooms))
    assert walk.coarse(rooms).climbs(floors) == []
    assert "Armed" in walk.console
    entered = {b for _a, _fa, b, _fb in walk.doors}
    assert "fahex_sitl.sitl.process.console" in entered and "fahex_sitl.mavlink.command_server" in entered
