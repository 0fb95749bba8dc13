"""Shared helpers of the SITL tests: spawn ``fahex-sitl run`` with the test's own link options (most tests use the
public ``fahex_sitl`` fixture instead), warm the numba cache, and small raw-pymavlink client steps (the public
:class:`fahex_sitl.testing.gcs.Gcs` on a test's connection). Every wait is on a condition with a generous deadline,
never a bare sleep.
"""

from __future__ import annotations

import contextlib
import math
import os
import socket
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from fahex_sitl import testing  # noqa: E402
from fahex_sitl.testing import free_udp_port, sitl_command  # noqa: E402,F401 - re-exported for the tests
from fahex_sitl.testing.gcs import GCS_COMPID, GCS_SYSID, Gcs  # noqa: E402
from fahex_sitl.testing.gcs import mavlink  # noqa: E402,F401 - the MAVLink 2 dialect, re-exported for the tests


ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "missions"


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


# ---- raw pymavlink client steps: the public ground station (fahex_sitl.testing.gcs) on a test's connection --------
def connect(url: str, sysid: int = GCS_SYSID, compid: int = GCS_COMPID):
    return Gcs.connect(url, sysid, compid).conn


def wait_heartbeat(conn, timeout: float = 60.0, sysid: int | None = None):
    return Gcs(conn).wait_heartbeat(timeout, sysid)


def wait_msg(conn, types, cond=lambda m: True, timeout: float = 30.0, keepalive: bool = False):
    """The first message of ``types`` from the vehicle satisfying ``cond`` (TimeoutError otherwise), whoever it is
    addressed to; a GCS heartbeat every second with ``keepalive``."""
    return Gcs(conn, keepalive_s=1.0 if keepalive else None).wait(types, cond, timeout, to_me=False)


def drain(conn) -> int:
    """Read and drop everything already received (see :meth:`fahex_sitl.testing.gcs.Gcs.drain`)."""
    return Gcs(conn).drain()


def command(conn, cmd: int, *params: float, timeout: float = 5.0) -> int:
    """COMMAND_LONG (three sends, confirmation 0, 1, 2) → MAV_RESULT."""
    return Gcs(conn).command(cmd, *params, timeout=timeout)


def read_all_params(conn, timeout: float = 30.0) -> dict[str, float]:
    return Gcs(conn).read_params(timeout)


def upload_mission(conn, mission, timeout: float = 20.0) -> int:
    """Upload with MISSION_ITEM_INT; returns the final MISSION_ACK type."""
    return Gcs(conn).upload_mission(mission, timeout)


def download_mission(conn, timeout: float = 20.0):
    """Download the flight plan (MISSION_REQUEST_LIST / _INT); returns a Mission."""
    return Gcs(conn).download_mission(timeout)


def near(a: float, b: float, tol: float) -> bool:
    return math.isfinite(a) and abs(a - b) <= tol


def fahex_cli(args, *, cwd=None, env=None, timeout: float = 300.0):
    """``fahex-sitl ARGS`` with its output (as ``subprocess.run(..., capture_output=True, text=True)``): a child of
    the test process's pre-loaded launcher (:mod:`fahex_sitl.testing.launcher`, the same command in its own
    process, without the ~0.6-1.7 s of imports), or a fresh process where the launcher cannot stand in for one."""
    import subprocess
    import sys

    from fahex_sitl.testing.launcher import launcher_for

    args = [str(a) for a in args]
    launcher = launcher_for(env)
    if launcher is not None:
        return launcher.run(["fahex-sitl", *args], cwd=cwd, env=env, timeout=timeout)
    return subprocess.run([sys.executable, "-m", "fahex_sitl.cli", *args], capture_output=True, text=True, cwd=cwd,
                          env=env, timeout=timeout)
