"""The SITL as the benchmarks and the soak measure it: ``fahex-sitl run --listen PORT`` in a subprocess, quiet and
without a tlog (so that neither the log writer nor the reading of its output is counted), and the missions flown.

:class:`fahex_sitl.testing.Sitl` is the harness for tests (it waits for "ready", writes a tlog and keeps the log);
this one starts as the command line does and leaves waiting to the client (:meth:`~fahex_sitl.testing.gcs.Gcs.
wait_heartbeat`), so that a measured run starts when the process does.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ..testing import free_udp_port
from ..testing.gcs import Gcs

__all__ = ["SitlProcess", "grid_mission", "looping_mission"]


class SitlProcess:
    """``fahex-sitl run --listen PORT …`` as a subprocess (context manager); ``stats`` (``--stats-json``) after it
    exits, ``t_start`` the wall clock (``perf_counter``) at its start."""

    def __init__(self, *args: str, speedup: float = 1.0):
        self.port = free_udp_port()      # below the kernel's ephemeral range: no client socket takes it meanwhile
        self.tmp = tempfile.TemporaryDirectory(prefix="fahex_bench_")
        self.stats_path = Path(self.tmp.name) / "stats.json"
        cmd = [sys.executable, "-m", "fahex_sitl.cli", "run", "--no-gcs", "--no-api", "--quiet",
               "--listen", f"127.0.0.1:{self.port}", "--speedup", str(speedup), "--stats-json", str(self.stats_path),
               "--log-dir", str(Path(self.tmp.name) / "log")]     # the flight logs go with the rest, not to ./log
        self.cmd = cmd + list(args)
        self.stats: dict = {}

    def client(self) -> Gcs:
        """A ground station on this vehicle's ``--listen`` link (it answers once the client's heartbeat arrives)."""
        return Gcs.connect(f"udpout:127.0.0.1:{self.port}")

    def __enter__(self) -> "SitlProcess":
        env = dict(os.environ, MAVLINK20="1")
        self.t_start = time.perf_counter()
        self.proc = subprocess.Popen(self.cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
        return self

    def __exit__(self, *exc) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
        try:
            _, err = self.proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, err = self.proc.communicate()
        if self.stats_path.exists():
            self.stats = json.loads(self.stats_path.read_text())
        elif exc[0] is not None or self.proc.returncode:
            sys.stderr.write(err.decode(errors="replace"))
        self.tmp.cleanup()


def grid_mission(n: int) -> list:
    """``n`` valid items: a takeoff, then waypoints on a small grid around PX4's default home (QGC-style relative
    altitudes)."""
    from ..mission.items import Mission, MissionItem
    from ..testing.gcs import mavlink as m

    out = [MissionItem(0, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, m.MAV_CMD_NAV_TAKEOFF, 0, 1, 0, 0, 0, math.nan,
                       473977420, 85455940, 10.0)]
    for i in range(1, n):
        out.append(MissionItem(0, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, m.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 2.0, 0,
                               math.nan, 473977420 + 900 * (i % 10), 85455940 + 1300 * (i // 10 % 10), 10.0))
    return list(Mission.from_items(out))


def looping_mission(n_items: int = 12) -> list:
    """:func:`grid_mission` of ``n_items``, then DO_JUMP to item 1 repeated forever (param2 = −1): the
    MISSION_ITEM_REACHED of item ``n_items - 1`` counts one loop."""
    from ..mission.items import Mission
    from ..testing.gcs import mavlink as m

    items = grid_mission(n_items)
    jump = items[0].replace(command=m.MAV_CMD_DO_JUMP, frame=m.MAV_FRAME_MISSION, param1=1.0, param2=-1.0,
                            param4=0.0, x=0, y=0, z=0.0)
    return list(Mission.from_items(items + [jump]))
