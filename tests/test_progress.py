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


def test_bench_shows_its_steps_on_a_terminal_and_prints_a_table_with_units_and_targets():
    """``bench --quick --no-sitl``: a bar naming each step on the terminal, then the table: a unit on every figure,
    the closed loop's target (>= 500 x real time) beside it."""
    rc, out, shown = run_on_terminal([sys.executable, "-m", "fahex_sitl.cli", "bench", "--quick", "--no-sitl"])
    assert rc == 0, shown
    assert "bench: RK4 step" in shown and "bench: closed loop" in shown and "3/3" in shown, shown
    lines = out.strip().splitlines()
    assert lines[0].split() == ["figure", "median", "[min", "-", "max]", "target"], out
    rows = {ln.split("  ")[0]: ln for ln in lines[2:-1]}
    assert rows["RK4 step of the vehicle and its six motors, compiled"].split()[-1] == "µs"
    closed = rows["closed loop (1 kHz physics, 500 Hz cascade), no MAVLink"]
    assert "× real time" in closed and ">= 500" in closed and closed.rstrip().endswith(("met", "NOT MET"))
    assert "median of 5 runs" in lines[-1]


def test_bench_table_marks_each_target_met_or_not():
    from fahex_sitl.perf.table import FIGURES, format_table

    assert len({f.key for f in FIGURES}) == len(FIGURES)
    text = format_table({"runs": 5, "rtf": 600.0, "rtf_min": 550.0, "rtf_max": 700.0, "sitl_upload_200_items_s": 0.9,
                         "sitl_rate_worst_error_1x": 0.0123})
    rows = text.splitlines()[2:-1]
    assert "600 [550 - 700] × real time" in rows[0] and rows[0].endswith("met") and "NOT" not in rows[0]
    assert "0.900 s" in rows[1] and rows[1].endswith("NOT MET")          # target < 0.5 s
    assert "1.23 %" in rows[2] and rows[2].endswith("met")               # a fraction, printed in per cent
