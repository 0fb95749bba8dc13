"""End to end with MAVProxy run non-interactively, on a vehicle of the ``fahex_sitl`` fixture: commands are piped into its shell, each sent when
MAVProxy's output shows the previous step finished (no fixed delays). MAVProxy reads the parameters, sets one,
uploads the shipped square mission with ``wp load``, arms with ``arm throttle``, starts with ``long MISSION_START``;
the assertions read MAVProxy's own telemetry log (what MAVProxy received) and the SITL's log (what it was sent)."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from sitl_helpers import MISSIONS, mavlink, warm_numba_cache

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", autouse=True)
def _warm():
    warm_numba_cache()


def mavproxy_command() -> list[str]:
    exe = Path(sys.executable).parent / "mavproxy.py"
    if exe.exists():
        return [sys.executable, str(exe)]
    found = shutil.which("mavproxy.py")
    assert found, "MAVProxy is a test dependency (pip install -e '.[test]')"
    return [sys.executable, found]


class Shell:
    """A process whose stdout is collected by a thread; ``expect`` waits for a regex after a position."""

    def __init__(self, args: list[str], cwd: Path):
        self.proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     cwd=cwd, bufsize=0)
        self.text = ""
        self.terminated = False
        self._lock = threading.Lock()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        while True:
            chunk = self.proc.stdout.read1(4096) if hasattr(self.proc.stdout, "read1") else self.proc.stdout.read(1)
            if not chunk:
                return
            with self._lock:
                self.text += chunk.decode(errors="replace")

    def send(self, line: str) -> int:
        """Write a command line; returns the output position before it (for ``expect``)."""
        pos = len(self.text)
        self.proc.stdin.write((line + "\n").encode())
        self.proc.stdin.flush()
        return pos

    def expect(self, pattern: str, timeout: float, after: int = 0) -> re.Match:
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                m = rx.search(self.text, after)
            if m:
                return m
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"MAVProxy output never matched {pattern!r}; output:\n{self.text[-4000:]}")

    def close(self, timeout: float = 30.0) -> int:
        try:
            self.proc.stdin.close()          # EOF ends MAVProxy's shell
        except OSError:
            pass
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.terminated = True
            self.proc.terminate()
            try:
                return self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                return self.proc.wait(5)


def read_tlog(path: Path) -> list:
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(path))
    out = []
    while (m := log.recv_match()) is not None:
        out.append(m)
    return out


def documented_mavproxy_options() -> list[str]:
    """The options of the MAVProxy command docs/sitl.md gives (``mavproxy.py --master=URL OPTIONS``), but --master."""
    from sitl_helpers import ROOT

    text = (ROOT / "docs" / "sitl.md").read_text(encoding="utf-8")
    m = re.search(r"^\$ mavproxy\.py (--master=udpin:0\.0\.0\.0:14550)(.*)$", text, re.M)
    assert m, "docs/sitl.md gives no 'mavproxy.py --master=udpin:0.0.0.0:14550 ...' command"
    return m.group(2).split()


def test_square_mission_with_mavproxy(fahex_sitl, tmp_path):
    """MAVProxy run as docs/sitl.md says (its --master pointed at the fixture's vehicle), from a directory it must
    leave as it found it but for log/: its state (mav.tlog, mav.tlog.raw, mav.parm) goes under --state-basedir."""
    options = documented_mavproxy_options()
    assert any(o.startswith("--state-basedir=") for o in options), options
    state = tmp_path / options[[o.startswith("--state-basedir=") for o in options].index(True)].split("=", 1)[1]
    square = MISSIONS / "square.waypoints"
    sitl = fahex_sitl(speedup=10)
    before = set(tmp_path.iterdir())
    mp = Shell([*mavproxy_command(), f"--master={sitl.pymavlink_url}", *options], cwd=tmp_path)
    try:
        mp.expect(r"Detected vehicle 1:1", 60)
        mp.expect(r"Received \d+ parameters", 60)          # the FTP attempt is NAKed: straight to the list
        pos = mp.send("param show MIS_TAKEOFF_ALT")
        mp.expect(r"MIS_TAKEOFF_ALT\s+2\.5", 20, pos)
        mp.send("param set RTL_RETURN_ALT 15")             # MAVProxy queues the set: poll until applied
        for attempt in range(20):
            pos = mp.send("param fetch RTL_RETURN_ALT")    # prints the value the vehicle reports
            mp.expect(r"RTL_RETURN_ALT = [0-9.]+", 10, pos)
            if re.search(r"RTL_RETURN_ALT = 15\.0", mp.text[pos:]):
                break
        else:
            raise AssertionError("param set RTL_RETURN_ALT 15 never applied:\n" + mp.text[-2000:])
        pos = mp.send(f"wp load {square}")
        mp.expect(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED", 30, pos)
        pos = mp.send("arm throttle")
        mp.expect(r"COMPONENT_ARM_DISARM: ACCEPTED", 20, pos)
        mp.expect(r"(?<!DIS)ARMED", 20, pos)
        pos = mp.send("long MISSION_START")
        mp.expect(r"MISSION_START: ACCEPTED", 20, pos)
        mp.expect(r"Mode MISSION", 20, pos)
        mp.expect(r"Mode RTL", 120, pos)                    # item 5 is RTL
        mp.expect(r"DISARMED", 120, pos)
        pos = mp.send("status HEARTBEAT")                  # MAVProxy's own record of the last heartbeat
        mp.expect(r"base_mode : 29\b", 20, pos)             # 0x1D: Hold, disarmed
        # what MAVProxy received, from its telemetry log (written by a background thread: wait for it)
        logs = list(state.rglob("*.tlog"))
        assert logs, f"no MAVProxy tlog under {state}"
        deadline = time.monotonic() + 30.0
        while True:
            msgs = [m for m in read_tlog(logs[0]) if m.get_srcSystem() == 1]
            reached = sorted({m.seq for m in msgs if m.get_type() == "MISSION_ITEM_REACHED"})
            hbs = [m for m in msgs if m.get_type() == "HEARTBEAT"]
            disarmed_last = bool(hbs) and not hbs[-1].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            if (reached == list(range(6)) and disarmed_last) or time.monotonic() > deadline:
                break
            time.sleep(0.2)
    finally:
        mp.close()
    assert not mp.terminated, "MAVProxy did not quit at the end of its input"   # (it exits with status 1)
    left = {p.name for p in set(tmp_path.iterdir()) - before}
    assert left <= {"log"}, f"MAVProxy left {sorted(left)} in its working directory"
    assert {p.name for p in state.iterdir()} >= {"mav.tlog", "mav.tlog.raw", "mav.parm"}
    assert sitl.stop() == 0
    assert sitl.stats.get("handler_errors", 0) == 0
    assert reached == list(range(6))
    assert any(h.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED for h in hbs) and disarmed_last
    # what the SITL was sent by MAVProxy: the upload, the arm, the start
    sent = [m for m in read_tlog(sitl.tlog_path) if m.get_srcSystem() == 255]
    kinds = {m.get_type() for m in sent}
    assert {"MISSION_COUNT", "MISSION_ITEM_INT", "COMMAND_LONG", "PARAM_SET", "HEARTBEAT"} <= kinds
    cmds = {m.command for m in sent if m.get_type() == "COMMAND_LONG"}
    assert {mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_MISSION_START} <= cmds
