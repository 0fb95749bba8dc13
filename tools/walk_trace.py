#!/usr/bin/env python3
"""The rooms a request walks through: a call tracer (``sys.setprofile``) over two walks of the ``fahex_sitl`` code.

``command``
    One COMMAND_LONG (arm) arriving at the daemon on a UDP link, from the datagram to the packets sent and the
    console line printed: :meth:`SitlDaemon._poll` of an in-process daemon, traced.
``scenario``
    ``fahex-sitl scenario`` on a short scenario (4 s: a waypoint, a force disturbance), traced from ``main``.

A room is a module of the package (with ``--packages``, a package: a folder, or a module directly in
``fahex_sitl/``). A call from one room into another goes through a door, (caller room, caller function, callee room,
callee function): a loop that calls the same function a thousand times uses one door, a room entered from three
places has three. Figures per walk: the rooms visited, the visits (doors taken), and the climbs back: doors into a
room on a higher floor than the caller's (floors from the import graph, ``import_graph.heights``: a module one
floor above the highest module it imports, so a call through a handler table or a callback into the module that
imports the caller's is a climb). Prints, per walk, the rooms and how many doors lead into each, the arrows between
rooms in the order first taken, and every climbing door::

    python tools/walk_trace.py                 # both walks
    python tools/walk_trace.py command --json  # one, as JSON
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))
os.environ.setdefault("MAVLINK20", "1")

import import_graph  # noqa: E402

SCENARIO = """\
name: walk
duration: 4.0
initial: {pos: [0.0, 0.0, -5.0], yaw_deg: 0.0, hover: true}
waypoints:
  - {pos: [1.0, 0.0, -5.0], hold: 0.5, acceptance: 0.3}
disturbances:
  - {kind: force, axis: y, value: 0.5, t_start: 1.0, duration: 1.0}
pass:
  end: [completed, timeout]
"""


Door = tuple[str, str, str, str]    # (caller room, caller function, callee room, callee function)


@dataclass
class Walk:
    """One traced walk: every door taken from one room into another, with the number of calls through it, in the
    order first taken. A door is (caller room, caller function, callee room, callee function): a loop that calls
    the same function a thousand times goes through one door, a room entered from three places has three doors."""

    name: str
    entry: str
    doors: dict[Door, int] = field(default_factory=dict)

    @property
    def arrows(self) -> dict[tuple[str, str], int]:
        """(caller room, callee room) → calls."""
        out: dict[tuple[str, str], int] = {}
        for (a, _fa, b, _fb), n in self.doors.items():
            out[(a, b)] = out.get((a, b), 0) + n
        return out

    def rooms(self) -> list[str]:
        seen = {self.entry: None}
        for a, b in self.arrows:
            seen.setdefault(a, None)
            seen.setdefault(b, None)
        return list(seen)

    def visits(self) -> dict[str, int]:
        """Room → the doors into it (how many times the walk enters it, each place it enters from counted once)."""
        out: dict[str, int] = {}
        for _a, _fa, b, _fb in self.doors:
            out[b] = out.get(b, 0) + 1
        return out

    def climbs(self, floors: dict[str, int]) -> list[Door]:
        """The doors into a room on a higher floor than the caller's."""
        return [d for d in self.doors if floors.get(d[2], -1) > floors.get(d[0], -1)]

    def coarse(self, room: dict[str, str]) -> "Walk":
        """The same walk between the rooms ``room`` maps modules to (packages)."""
        out = Walk(self.name, room[self.entry])
        for (a, fa, b, fb), n in self.doors.items():
            ra, rb = room[a], room[b]
            if ra != rb:
                key = (ra, fa, rb, fb)
                out.doors[key] = out.doors.get(key, 0) + n
        return out


def _name(code) -> str:
    """A function's name in its module (a lambda with its line: each is a function of its own)."""
    q = code.co_qualname
    return f"{q}:{code.co_firstlineno}" if "<lambda>" in q else q


def trace(name: str, fn) -> Walk:
    """Run ``fn()`` under a profiler that records the calls between modules of the package."""
    by_file = {str(p): m for m, p in import_graph.modules().items()}
    cache: dict[str, str | None] = {}

    def room(code) -> str | None:
        f = code.co_filename
        if f not in cache:
            cache[f] = by_file.get(str(Path(f).resolve())) if f and not f.startswith("<") else None
        return cache[f]

    entry = sys._getframe(0).f_code
    walk = Walk(name, room(fn.__code__) if hasattr(fn, "__code__") else "?")

    def profile(frame, event, arg):
        if event != "call":
            return
        callee = room(frame.f_code)
        if callee is None:
            return
        up = frame.f_back
        while up is not None and room(up.f_code) is None and up.f_code is not entry:
            up = up.f_back
        caller = room(up.f_code) if up is not None else None
        if caller is None or caller == callee:
            return
        key = (caller, _name(up.f_code), callee, _name(frame.f_code))
        walk.doors[key] = walk.doors.get(key, 0) + 1

    sys.setprofile(profile)
    try:
        fn()
    finally:
        sys.setprofile(None)
    return walk


# ---- the two walks ------------------------------------------------------------------------------------------------
def command_walk() -> Walk:
    """One COMMAND_LONG (MAV_CMD_COMPONENT_ARM_DISARM) through an in-process daemon."""
    import select

    from pymavlink import mavutil

    from fahex_sitl.cli import build_parser
    from fahex_sitl.sitl.process.daemon import SitlDaemon
    from fahex_sitl.sitl.process.run_args import config_from_args
    from fahex_sitl.testing import free_udp_port

    port = free_udp_port()
    with tempfile.TemporaryDirectory(prefix="fahex_walk_") as tmp:
        args = build_parser().parse_args(["run", "--no-gcs", "--no-api", "--listen", f"127.0.0.1:{port}",
                                          "--log-dir", tmp, "--speedup", "1"])
        with contextlib.redirect_stderr(io.StringIO()):
            daemon = SitlDaemon(config_from_args(args))
        gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=245, source_component=190)
        gcs.mav.heartbeat_send(6, 8, 0, 0, 0)           # MAV_TYPE_GCS: the daemon learns the peer
        sock = daemon.links[0].sock
        select.select([sock], [], [], 5.0)
        daemon._poll(daemon.clock.now())
        gcs.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)    # arm
        select.select([sock], [], [], 5.0)
        console = io.StringIO()
        with contextlib.redirect_stderr(console):
            walk = trace("command", lambda: daemon._poll(daemon.clock.now()))
        for ln in daemon.links:
            ln.close()
        daemon.flight_log.close()
        gcs.close()
    walk.entry = "fahex_sitl.sitl.process.daemon"
    walk.console = console.getvalue()   # type: ignore[attr-defined]
    return walk


def scenario_walk() -> Walk:
    """``fahex-sitl scenario`` on :data:`SCENARIO`."""
    from fahex_sitl.cli import main

    with tempfile.TemporaryDirectory(prefix="fahex_walk_") as tmp:
        path = Path(tmp) / "walk.yaml"
        path.write_text(SCENARIO)
        with contextlib.redirect_stdout(io.StringIO()):
            main(["scenario", str(path)])                  # once untraced: numba's cache loads, imports run
            walk = trace("scenario", lambda: main(["scenario", str(path)]))
    walk.entry = "fahex_sitl.cli"
    return walk


WALKS = {"command": command_walk, "scenario": scenario_walk}


def report(walk: Walk, floors: dict[str, int]) -> dict:
    climbs = walk.climbs(floors)
    visits = walk.visits()
    return {"walk": walk.name, "rooms": len(walk.rooms()), "visits": sum(visits.values()),
            "climbs": len(climbs), "climbing_arrows": len({(a, b) for a, _fa, b, _fb in climbs}),
            "room_visits": {r: visits.get(r, 0) for r in walk.rooms()},
            "arrows": [f"{a} -> {b} ({n} calls)" for (a, b), n in walk.arrows.items()],
            "climb_list": [f"{a}.{fa} (floor {floors.get(a)}) -> {b}.{fb} (floor {floors.get(b)})"
                           for a, fa, b, fb in climbs]}


def main(argv: list[str] | None = None) -> int:
    from fahex_sitl.argtypes import OneLineParser

    p = OneLineParser(prog="walk_trace.py", description=__doc__.split("\n\n")[0])
    p.add_argument("walks", nargs="*", help=f"which walks ({', '.join(WALKS)}; default all)")
    p.add_argument("--packages", action="store_true", help="rooms are packages (folders) instead of modules")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    unknown = [w for w in args.walks if w not in WALKS]
    if unknown:
        p.error(f"unknown walk {unknown[0]!r} (choose from {', '.join(WALKS)})")
    arrows = import_graph.arrows()
    rooms = import_graph.package_of() if args.packages else None
    floors = import_graph.heights(import_graph.graph(arrows, rooms))
    out = []
    for name in args.walks or list(WALKS):
        t0 = time.perf_counter()
        walk = WALKS[name]()
        if args.packages:
            walk = walk.coarse(rooms)
        rep = report(walk, floors)
        rep["seconds"] = round(time.perf_counter() - t0, 1)
        out.append(rep)
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    for rep in out:
        print(f"== {rep['walk']}: {rep['rooms']} rooms, {rep['visits']} visits, {rep['climbs']} climbs back up "
              f"({rep['climbing_arrows']} arrows)")
        for r, n in rep["room_visits"].items():
            print(f"   room {r}: entered through {n} doors")
        for a in rep["arrows"]:
            print(f"   {a}")
        for c in rep["climb_list"]:
            print(f"   climb: {c}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
