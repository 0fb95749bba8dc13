"""Shared helpers of the SITL tests: spawn ``fahex-sitl run`` with the test's own link options (most tests use the
public ``fahex_sitl`` fixture instead), warm the numba cache, and small raw-pymavlink client steps. Every wait is on a condition with a generous deadline, never a bare sleep.
"""

from __future__ import annotations

import contextlib
import math
import os
import socket
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from fahex_sitl import testing  # noqa: E402
from fahex_sitl.testing import free_udp_port, sitl_command  # noqa: E402,F401 - re-exported for the tests


ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "missions"
mavlink = mavutil.mavlink
if getattr(mavlink, "WIRE_PROTOCOL_VERSION", "1.0") != "2.0":  # pymavlink imported earlier without MAVLINK20
    from pymavlink.dialects.v20 import ardupilotmega as mavlink  # type: ignore[no-redef]


def test_controllers(vehicle):
    """The shipped controllers."""
    from fahex_sitl.control.artifact import load_cascade

    return load_cascade(vehicle_hash=vehicle.hash(), dt=0.002)


test_controllers.__test__ = False  # not a test


def warm_numba_cache() -> None:
    """Compile (or load) the closed loop in this process, so the daemons spawned next start in well under a second
    instead of compiling for ~15 s each."""
    from fahex_sitl.model.rotation import quat_to_euler
    from fahex_sitl.model.vehicle import default_vehicle
    from fahex_sitl.sim import ClosedLoop

    v = default_vehicle()
    loop = ClosedLoop(v, test_controllers(v))
    loop.arm(True)
    loop.advance_ticks(2)
    quat_to_euler(1.0, 0.0, 0.0, 0.0)


@contextlib.asynccontextmanager
async def mavsdk_autopilot(url: str):
    """A MAVSDK ground station on ``url`` (a vehicle's ``mavsdk_url``): yields the first autopilot it finds."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as sdk:
        await sdk.add_any_connection(url)
        system = await sdk.first_autopilot(timeout_s=30.0)
        assert system is not None, "MAVSDK found no autopilot"
        yield system


def udp_port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return False
        return True


def free_instance(lo: int = 20, hi: int = 200) -> int:
    """An ``--instance`` whose PX4 ports (18570+N, 14580+N, 14540+N, 14550) are free. Each pytest-xdist worker
    searches its own range, so two workers never pick the same instance before either SITL has bound it."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    k = int(worker[2:]) if worker[2:].isdigit() else 0
    lo = lo + 20 * k
    for n in range(lo, hi):
        if all(udp_port_free(p) for p in (18570 + n, 14580 + n, 14540 + n)):
            return n
    raise RuntimeError("no free instance ports")


class Sitl(testing.Sitl):
    """``fahex-sitl run ARGS`` as a subprocess (context manager) with the test's own link options: the public
    :class:`fahex_sitl.testing.Sitl` (waits for "ready", stops with SIGTERM, ``stats`` after exit) for tests that
    exercise the links themselves (PX4 ports, ``--listen``, ``--out``)."""

    def __init__(self, *args: str, tmp: Path, speedup: float = 10.0, ready_timeout: float = 120.0):
        super().__init__(speedup=speedup, sysid=1, workdir=tmp, links=list(args), ready_timeout=ready_timeout)

    @property
    def stderr(self) -> str:
        return self.log


# ---- raw pymavlink client steps ----------------------------------------------------------------------------------
def connect(url: str, sysid: int = 245, compid: int = 190):
    return mavutil.mavlink_connection(url, source_system=sysid, source_component=compid)


def wait_heartbeat(conn, timeout: float = 60.0, sysid: int | None = None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if hb is not None and hb.type != mavlink.MAV_TYPE_GCS and (sysid is None or hb.get_srcSystem() == sysid):
            conn.target_system, conn.target_component = hb.get_srcSystem(), hb.get_srcComponent()
            return hb
    raise TimeoutError("no vehicle heartbeat")


def wait_msg(conn, types, cond=lambda m: True, timeout: float = 30.0, keepalive: bool = False):
    """The first message of ``types`` satisfying ``cond`` (TimeoutError otherwise)."""
    deadline = time.monotonic() + timeout
    last_hb = 0.0
    while time.monotonic() < deadline:
        if keepalive and time.monotonic() - last_hb > 1.0:
            conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            last_hb = time.monotonic()
        m = conn.recv_match(type=types, blocking=True, timeout=0.2)
        if m is not None and m.get_srcSystem() == conn.target_system and cond(m):
            return m
    raise TimeoutError(f"no {types} within {timeout} s")


def drain(conn) -> int:
    """Read and drop everything already received (a client that stopped reading has a full socket buffer, and
    the kernel then drops what arrives next)."""
    n = 0
    while conn.recv_match(blocking=False) is not None:
        n += 1
    return n


def command(conn, cmd: int, *params: float, timeout: float = 5.0) -> int:
    """COMMAND_LONG (retried) → MAV_RESULT."""
    p = [float(x) for x in params] + [0.0] * (7 - len(params))
    for attempt in range(3):
        conn.mav.command_long_send(conn.target_system, conn.target_component, cmd, attempt, *p)
        try:
            ack = wait_msg(conn, "COMMAND_ACK", lambda m: m.command == cmd, timeout=timeout / 3)
            return ack.result
        except TimeoutError:
            continue
    raise TimeoutError(f"no COMMAND_ACK for {cmd}")


def read_all_params(conn, timeout: float = 30.0) -> dict[str, float]:
    conn.mav.param_request_list_send(conn.target_system, conn.target_component)
    got: dict[int, tuple[str, float]] = {}
    count = None
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and (count is None or len(got) < count):
        m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        if m is None:
            if count is not None:
                for i in [i for i in range(count) if i not in got][:10]:
                    conn.mav.param_request_read_send(conn.target_system, conn.target_component, b"", i)
            continue
        count = m.param_count
        got[m.param_index] = (m.param_id, m.param_value)
    assert count is not None and len(got) == count, f"params {len(got)}/{count}"
    return {n: v for n, v in got.values()}


def upload_mission(conn, mission, timeout: float = 20.0) -> int:
    """Upload with MISSION_ITEM_INT; returns the final MISSION_ACK type."""
    n = len(mission)
    drain(conn)
    conn.mav.mission_count_send(conn.target_system, conn.target_component, n, 0)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True,
                            timeout=0.5)
        if m is None or m.get_srcSystem() != conn.target_system or m.target_system != conn.mav.srcSystem:
            continue
        if m.get_type() == "MISSION_ACK":
            return m.type
        conn.mav.send(mission[m.seq].to_mission_item_int(conn.target_system, conn.target_component))
    raise TimeoutError("upload did not finish")


def download_mission(conn, timeout: float = 20.0):
    """Download the flight plan (MISSION_REQUEST_LIST / _INT); returns a Mission."""
    from fahex_sitl.mission.items import Mission, MissionItem

    drain(conn)
    conn.mav.mission_request_list_send(conn.target_system, conn.target_component, 0)
    cnt = wait_msg(conn, "MISSION_COUNT", lambda m: m.target_system == conn.mav.srcSystem, timeout=timeout)
    items = []
    for seq in range(cnt.count):
        for _ in range(5):
            conn.mav.mission_request_int_send(conn.target_system, conn.target_component, seq, 0)
            try:
                it = wait_msg(conn, "MISSION_ITEM_INT", lambda m: m.seq == seq, timeout=2.0)
                break
            except TimeoutError:
                continue
        else:
            raise TimeoutError(f"item {seq} not downloaded")
        items.append(MissionItem.from_mission_item_int(it).replace(current=0))
    conn.mav.mission_ack_send(conn.target_system, conn.target_component, 0, 0)
    return Mission(tuple(items))


def near(a: float, b: float, tol: float) -> bool:
    return math.isfinite(a) and abs(a - b) <= tol
