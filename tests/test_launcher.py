"""The pre-loaded launcher (:mod:`fahex_sitl.testing.launcher`): a forked ``fahex-sitl`` child behaves as a fresh
``fahex-sitl`` process would — exit status, streams, working directory, signals — and dies with its launcher."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest

from fahex_sitl.testing import Sitl
from fahex_sitl.testing.launcher import Launcher, fork_enabled
from sitl_helpers import MISSIONS

pytestmark = pytest.mark.skipif(not fork_enabled(), reason="the launcher forks (Linux)")

RUN = ["fahex-sitl", "run", "--no-gcs", "--no-api", "--listen", "127.0.0.1:0"]


@pytest.fixture(scope="module")
def launcher():
    launcher = Launcher()
    yield launcher
    launcher.close()


def fresh(args, cwd):
    return subprocess.run([sys.executable, "-m", "fahex_sitl.cli", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=120)


@pytest.mark.parametrize("args", [["--version"], ["run", "--speedup", "fast"], ["montecarlo", "missing.yaml"],
                                  ["scenario", "--help"]])
def test_a_child_answers_as_a_fresh_process(launcher, args, tmp_path):
    forked = launcher.run(["fahex-sitl", *args], cwd=tmp_path, timeout=60)
    alone = fresh(args, tmp_path)
    assert (forked.returncode, forked.stdout, forked.stderr) == (alone.returncode, alone.stdout, alone.stderr)


def test_a_child_runs_in_the_callers_directory(launcher, tmp_path):
    (tmp_path / "m.waypoints").write_text((MISSIONS / "square.waypoints").read_text())
    r = launcher.run([*RUN, "--mission", "m.waypoints", "--speedup", "0", "--sim-duration", "0.5", "--tlog",
                      "here.tlog"], cwd=tmp_path, timeout=60)
    assert r.returncode == 0, r.stderr          # the relative mission file was found
    assert "stopped (sim_duration)" in r.stderr
    assert (tmp_path / "here.tlog").is_file()     # and the relative tlog made there


def test_signals_reach_the_child_and_its_status_comes_back(launcher, tmp_path):
    for sig, status in ((signal.SIGTERM, 0), (signal.SIGINT, 0), (signal.SIGKILL, -signal.SIGKILL)):
        child = launcher.popen([*RUN, "--log-dir", str(tmp_path)], stdin=subprocess.DEVNULL,
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        assert child.stderr.readline().startswith(b"fahex-sitl: sysid 1")
        assert child.stderr.readline().startswith(b"fahex-sitl: ready")
        assert child.poll() is None
        child.send_signal(sig)
        assert child.wait(30) == status
        rest = child.stderr.read().decode()
        if sig != signal.SIGKILL:   # the daemon's own handler: a clean stop with its summary
            assert f"stopped ({signal.Signals(sig).name})" in rest, rest
        child.send_signal(signal.SIGTERM)    # after the exit: not sent to a pid that may be reused


def test_children_stop_with_their_launcher(tmp_path):
    launcher = Launcher()
    child = launcher.popen([*RUN, "--log-dir", str(tmp_path)], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                           stderr=subprocess.PIPE)
    assert child.stderr.readline() and child.stderr.readline().startswith(b"fahex-sitl: ready")
    launcher.close()
    assert child.wait(30) is not None
    with pytest.raises(OSError):
        os.kill(child.pid, 0)
    with pytest.raises(RuntimeError, match="exited"):
        launcher.popen(["fahex-sitl", "--version"])


def test_other_import_time_settings_get_a_fresh_process(launcher):
    env = dict(os.environ)
    assert launcher.compatible(env)
    assert not launcher.compatible({**env, "NUMBA_CACHE_DIR": "/elsewhere"})
    assert launcher.compatible({**env, "SOMETHING_ELSE": "1"})


def test_sitl_forked_and_fresh_fly_the_same(tmp_path):
    """A vehicle from the launcher and one from a fresh process: both ready, both answer, same run summary keys."""
    stats = []
    for fork in (True, False):
        with Sitl(speedup=10, fork=fork, workdir=tmp_path / str(fork)) as v:
            assert (type(v.proc).__name__ == "LaunchedProcess") == fork
            conn = v.connect()
            conn.mav.command_long_send(v.sysid, 1, 512, 0, 242, 0, 0, 0, 0, 0, 0)  # REQUEST_MESSAGE HOME_POSITION
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=30)
            assert ack is not None and (ack.command, ack.result) == (512, 0)
            conn.close()
        assert v.returncode == 0
        stats.append(v.stats)
    assert stats[0].keys() == stats[1].keys()
    assert all(s["reason"] == "SIGTERM" and s["rx_msgs"] >= 1 for s in stats), stats
