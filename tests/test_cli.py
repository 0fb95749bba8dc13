"""The command line: figures and --json output of the foundation commands."""

import json
import subprocess
import sys


def run_cli(*args, timeout=300):
    r = subprocess.run([sys.executable, "-m", "fahex_sitl.cli", *args], capture_output=True, text=True,
                       timeout=timeout)
    assert r.returncode == 0, r.stderr
    return r.stdout


def test_attainable_json_and_figures(tmp_path):
    data = json.loads(run_cli("attainable", "--json", "--out", str(tmp_path)))
    assert abs(data["cond_M"] - 12.45) < 0.05
    assert abs(data["hover_lateral_min_n"] - 1.188) < 2e-3 and abs(data["hover_lateral_max_n"] - 2.377) < 2e-3
    for f in data["figures"]:
        assert (tmp_path / f.split("/")[-1]).stat().st_size > 10_000


def test_openloop_json_and_figures(tmp_path):
    data = json.loads(run_cli("openloop", "--json", "--out", str(tmp_path)))
    assert data["largest_deviation"]["1s"] == "psi"
    assert len(data["figures"]) == 2
    for f in data["figures"]:
        assert (tmp_path / f.split("/")[-1]).stat().st_size > 10_000


def test_bench_prints_rk4_figure():
    data = json.loads(run_cli("bench", "--quick", "--json", "--no-sitl"))
    assert data["rk4_us_per_step"] > 0
