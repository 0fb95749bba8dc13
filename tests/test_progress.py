"""Progress: the Monte Carlo bar shows on a terminal (a pseudo-terminal here), and nothing but the JSON
object is written under ``--json`` or when stderr is not a terminal."""

from __future__ import annotations

import fcntl
import json
import os
import pty
import struct
import subprocess
import sys
import termios

import pytest

from sitl_helpers import MISSIONS

pytestmark = pytest.mark.slow

CMD = [sys.executable, "-m", "fahex_sitl.cli", "montecarlo", str(MISSIONS / "paper_5_2_waypoints.yaml"),
       "--draws", "3", "--no-plots"]


def run_on_terminal(args) -> tuple[int, str, str]:
    """Run with stderr on a pseudo-terminal; returns (status, stdout, what the terminal showed)."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))    # a 120-column terminal
    p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=slave, text=True)
    os.close(slave)
    shown = b""
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:          # EIO: the child closed the terminal
            break
        if not chunk:
            break
        shown += chunk
    out = p.stdout.read()
    p.wait(300)
    os.close(master)
    return p.returncode, out, shown.decode(errors="replace")


def test_monte_carlo_progress_on_a_terminal_only():
    rc, out, shown = run_on_terminal(CMD)
    assert rc in (0, 1), shown
    assert "Monte Carlo paper_5_2_waypoints" in shown and "3/3" in shown and "draw" in shown, shown
    assert "Monte Carlo" not in out.split("\n", 1)[1]          # the bar is on stderr, the report on stdout

    rc, out, shown = run_on_terminal([*CMD, "--json"])
    assert rc in (0, 1) and json.loads(out)["n_draws"] == 3
    assert "Monte Carlo" not in shown and "draw/s" not in shown, shown

    r = subprocess.run(CMD, capture_output=True, text=True, timeout=300)    # stderr a pipe: quiet
    assert r.returncode in (0, 1) and r.stderr == "", r.stderr


def test_run_knows_when_it_will_compile(tmp_path, monkeypatch):
    """``fahex-sitl run`` announces "compiling the flight code, once: ~N s" only on an empty numba cache, with the
    last measured compile time as N."""
    from fahex_sitl.sitl.process.stack import compile_outlook as _compile_outlook

    cache = tmp_path / "numba" / "0123"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(cache))
    assert _compile_outlook() == (True, 40.0)                       # nothing cached, never measured
    _compile_outlook(27.3)
    assert _compile_outlook() == (True, 27.3)
    (cache / "sitl_x").mkdir(parents=True)
    (cache / "sitl_x" / "engine.run_ticks-60.py311.nbi").write_bytes(b"")
    assert _compile_outlook()[0] is False                           # cached: no announcement


def test_a_bar_starts_no_thread_so_the_worker_pools_fork_a_single_threaded_process():
    # tqdm's monitor thread would start with the first bar, even a disabled one; the Monte Carlo and campaign pools
    # fork after making their bar, and a fork beside another thread can hand the workers a lock held forever
    import threading

    from fahex_sitl.progress import bar

    with bar(total=3, enabled=False) as b:
        b.update()
    with bar(total=3, enabled=True) as b:
        b.update()
    assert not [t.name for t in threading.enumerate() if "tqdm" in t.name]
