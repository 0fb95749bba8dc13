#!/usr/bin/env python3
"""Fly a mission file against a MAVLink vehicle with raw pymavlink — a short ground-control example.

Connects (default ``udpin:0.0.0.0:14550``, where ``fahex-sitl run`` sends its GCS link), waits for the vehicle's
heartbeat, reads its parameters, uploads a mission (QGC WPL 110 ``.waypoints`` or QGC ``.plan``), arms, starts it,
prints each MISSION_ITEM_REACHED, returns home if the mission does not end with Return or Land, and waits for the
landing and the disarm. Exit status 0 when every item was reached and the vehicle disarmed, 1 otherwise, 2 for a
mistake (an unreadable or bad mission file, an unknown ``--set`` parameter, no vehicle within ``--wait`` seconds),
always with one line saying what is wrong.

    fahex-sitl run &                                   # the SITL (PX4 ports)
    python tools/fly_mission.py missions/square.waypoints

The protocol steps are plain functions (``wait_vehicle``, ``read_params``, ``upload``, ``command``) so that they can
be read as a recipe: nothing here is specific to our SITL except the PX4 flavour (item 0 is a real item).
"""

from __future__ import annotations

import errno
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from fahex_sitl.cli import OneLineParser, positive_float  # noqa: E402
from fahex_sitl.mission.files import MissionFileError, load_mission  # noqa: E402

mavlink = mavutil.mavlink


def wait_vehicle(conn, timeout: float = 60.0):
    """Wait for an autopilot HEARTBEAT (not a GCS); sets the connection's target."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
        if hb is not None and hb.type != mavlink.MAV_TYPE_GCS and hb.autopilot != mavlink.MAV_AUTOPILOT_INVALID:
            conn.target_system, conn.target_component = hb.get_srcSystem(), hb.get_srcComponent()
            return hb
    raise TimeoutError("no vehicle heartbeat")


def read_params(conn, timeout: float = 30.0) -> dict[str, float]:
    """PARAM_REQUEST_LIST, then re-request missing indices until the set is complete."""
    conn.mav.param_request_list_send(conn.target_system, conn.target_component)
    values: dict[int, tuple[str, float]] = {}
    count = None
    deadline = time.monotonic() + timeout
    last = time.monotonic()
    while time.monotonic() < deadline:
        m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        if m is not None:
            count = m.param_count
            if 0 <= m.param_index < count:
                values[m.param_index] = (m.param_id, m.param_value)
            last = time.monotonic()
        if count is not None and len(values) >= count:
            break
        if count is not None and time.monotonic() - last > 0.5:
            for i in [i for i in range(count) if i not in values][:20]:
                conn.mav.param_request_read_send(conn.target_system, conn.target_component, b"", i)
            last = time.monotonic()
    if count is None or len(values) < count:
        raise TimeoutError(f"parameters incomplete: {len(values)}/{count}")
    return {name: v for name, v in values.values()}


def upload(conn, mission, timeout: float = 30.0) -> None:
    """Mission upload: MISSION_COUNT, answer each MISSION_REQUEST(_INT), until MISSION_ACK."""
    n = len(mission)
    conn.mav.mission_count_send(conn.target_system, conn.target_component, n, mavlink.MAV_MISSION_TYPE_MISSION)
    deadline = time.monotonic() + timeout
    sent_at = time.monotonic()
    while time.monotonic() < deadline:
        m = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True,
                            timeout=0.5)
        if m is None:
            if time.monotonic() - sent_at > 1.5:   # nothing asked for: restart
                conn.mav.mission_count_send(conn.target_system, conn.target_component, n,
                                            mavlink.MAV_MISSION_TYPE_MISSION)
                sent_at = time.monotonic()
            continue
        if m.get_type() == "MISSION_ACK":
            if m.type != mavlink.MAV_MISSION_ACCEPTED:
                raise RuntimeError(f"mission rejected: {mavlink.enums['MAV_MISSION_RESULT'][m.type].name}")
            return
        if 0 <= m.seq < n:
            item = mission[m.seq]
            if m.get_type() == "MISSION_REQUEST_INT":
                conn.mav.send(item.to_mission_item_int(conn.target_system, conn.target_component))
            else:
                conn.mav.send(item.to_mission_item(conn.target_system, conn.target_component))
            sent_at = time.monotonic()
    raise TimeoutError("mission upload timed out")


def command(conn, cmd: int, *params: float, timeout: float = 5.0, retries: int = 3) -> int:
    """COMMAND_LONG with retries (confirmation 0, 1, …); returns the MAV_RESULT of its COMMAND_ACK."""
    p = list(params) + [0.0] * (7 - len(params))
    for attempt in range(retries):
        conn.mav.command_long_send(conn.target_system, conn.target_component, cmd, attempt, *p)
        deadline = time.monotonic() + timeout / retries
        while time.monotonic() < deadline:
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
            if ack is not None and ack.command == cmd:
                return ack.result
    raise TimeoutError(f"no COMMAND_ACK for command {cmd}")


def fly(conn, mission, *, timeout: float = 600.0, log=print) -> bool:
    """Arm, start, follow the mission to the disarm. True if every item was reached and the vehicle disarmed."""
    n = len(mission)
    last = mission[n - 1].command
    ends_home = last in (mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, mavlink.MAV_CMD_NAV_LAND)
    res = command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    if res != mavlink.MAV_RESULT_ACCEPTED:
        log(f"arming refused (result {res})")
        return False
    log("armed")
    res = command(conn, mavlink.MAV_CMD_MISSION_START, 0, 0)
    if res != mavlink.MAV_RESULT_ACCEPTED:
        log(f"mission start refused (result {res})")
        return False
    log("mission started")
    reached: set[int] = set()
    armed, rtl_sent = True, False
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = conn.recv_match(type=["MISSION_ITEM_REACHED", "HEARTBEAT", "STATUSTEXT", "MISSION_CURRENT"],
                            blocking=True, timeout=1.0)
        if m is None or m.get_srcSystem() != conn.target_system:
            continue
        kind = m.get_type()
        if kind == "MISSION_ITEM_REACHED" and m.seq not in reached:
            reached.add(m.seq)
            log(f"item {m.seq} reached ({len(reached)}/{n})")
        elif kind == "STATUSTEXT":
            log(f"vehicle: {m.text}")
        elif kind == "MISSION_CURRENT" and not ends_home and not rtl_sent and \
                getattr(m, "mission_state", 0) == mavlink.MISSION_STATE_COMPLETE:
            log("mission complete: return to launch")
            rtl_sent = command(conn, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH) == mavlink.MAV_RESULT_ACCEPTED
        elif kind == "HEARTBEAT" and m.get_srcComponent() == conn.target_component:
            armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            if not armed:
                log("disarmed")
                break
    ok = not armed and len(reached) == n
    log(f"{'success' if ok else 'FAILED'}: {len(reached)}/{n} items reached, "
        f"{'disarmed' if not armed else 'still armed'}")
    return ok


class Mistake(Exception):
    """A user's mistake: printed as one line, exit status 2."""


def parse_sets(specs: list[str]) -> list[tuple[str, float]]:
    """``--set NAME=VALUE`` options, checked before anything is sent."""
    out = []
    for spec in specs:
        name, eq, value = spec.partition("=")
        try:
            if not eq or not name.strip():
                raise ValueError
            out.append((name.strip(), float(value)))
        except ValueError:
            raise Mistake(f"--set {spec}: expected NAME=VALUE with a number") from None
    return out


def set_param(conn, name: str, value: float, timeout: float = 3.0) -> float:
    """PARAM_SET, then the vehicle's PARAM_VALUE for it (re-sent until it comes)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        conn.mav.param_set_send(conn.target_system, conn.target_component, name.encode(), value,
                                mavlink.MAV_PARAM_TYPE_REAL32)
        m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5,
                            condition=f"PARAM_VALUE.param_id=={name!r}")
        if m is not None:
            return m.param_value
    raise TimeoutError(f"the vehicle did not confirm {name}")


CONNECT_EXAMPLE = "e.g. --connect udpin:0.0.0.0:14550 (what fahex-sitl run sends to) or udpout:127.0.0.1:14600"


def connect(url: str):
    """A pymavlink connection to ``url``; a Mistake naming ``--connect`` if the string cannot be opened."""
    kind, _, rest = url.partition(":")
    if kind in ("udpin", "udpout", "udp", "udpbcast", "tcp", "tcpin"):
        port = rest.rpartition(":")[2]
        if not port.isdigit() or not 0 <= int(port) <= 65535:
            raise Mistake(f"--connect {url}: the port must be 0..65535, got {port!r}; {CONNECT_EXAMPLE}")
    try:
        return mavutil.mavlink_connection(url, source_system=245, source_component=190)
    except (OSError, OverflowError, ValueError) as err:
        if getattr(err, "errno", None) == errno.EADDRINUSE:
            raise Mistake(f"--connect {url}: the port is in use (another ground station, e.g. QGC or MAVProxy, "
                          f"listens there): close it, or use --connect udpin:0.0.0.0:14551 with "
                          f"fahex-sitl run --gcs-remote 127.0.0.1:14551") from None
        why = getattr(err, "strerror", None) or str(err)
        raise Mistake(f"--connect {url}: {why}; {CONNECT_EXAMPLE}") from None


def run(args) -> int:
    sets = parse_sets(args.set)
    mission = load_mission(args.mission)
    conn = connect(args.connect)
    print(f"waiting up to {args.wait:g} s for a vehicle heartbeat on {args.connect} "
          f"(start one with: fahex-sitl run) ...", flush=True)
    try:
        hb = wait_vehicle(conn, timeout=args.wait)
    except TimeoutError:
        raise Mistake(f"no vehicle heartbeat on {args.connect} within {args.wait:g} s: is a vehicle running and "
                      f"sending there? (fahex-sitl run sends its GCS link to 14550; see --connect)") from None
    print(f"vehicle {conn.target_system}:{conn.target_component}, {mavutil.mode_string_v10(hb)}")
    params = read_params(conn)
    print(f"{len(params)} parameters, MIS_TAKEOFF_ALT {params.get('MIS_TAKEOFF_ALT', math.nan):.1f} m, "
          f"RTL_RETURN_ALT {params.get('RTL_RETURN_ALT', math.nan):.1f} m")
    unknown = [name for name, _ in sets if name not in params]
    if unknown:
        raise Mistake(f"--set {unknown[0]}: the vehicle has no such parameter; nothing was flown")
    for name, value in sets:
        got = set_param(conn, name, value)
        if not math.isclose(got, value, rel_tol=1e-6, abs_tol=1e-6):
            raise Mistake(f"--set {name}={value:g}: the vehicle kept {got:g} (out of range?); nothing was flown")
        print(f"set {name} -> {got:g}")
    upload(conn, mission)
    print(f"uploaded {len(mission)} items from {args.mission}")
    return 0 if fly(conn, mission, timeout=args.timeout) else 1


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(prog="fly_mission.py", description=__doc__.splitlines()[0])
    ap.add_argument("mission", type=Path, nargs="?", default=Path(__file__).resolve().parent.parent
                    / "missions" / "square.waypoints", help="QGC WPL 110 or .plan file (default: square)")
    ap.add_argument("--connect", default="udpin:0.0.0.0:14550", help="pymavlink connection string")
    ap.add_argument("--wait", type=positive_float, default=60.0, help="seconds to wait for the vehicle (default 60)")
    ap.add_argument("--timeout", type=positive_float, default=600.0, help="seconds for the whole flight")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="set a parameter before flying (e.g. RTL_RETURN_ALT=15); an unknown name stops here")
    args = ap.parse_args(argv)
    try:
        return run(args)
    except (Mistake, MissionFileError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except (TimeoutError, RuntimeError) as err:   # the vehicle stopped answering, or refused the mission
        print(f"error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
