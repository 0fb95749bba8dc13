"""The command line: figures and --json output of the foundation commands."""

import json
import os
import subprocess
import sys
from pathlib import Path

MISSIONS = Path(__file__).resolve().parent.parent / "missions"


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
    """``bench --quick --json --no-sitl``: every figure a median of ``runs`` runs with its min and max beside it."""
    data = json.loads(run_cli("bench", "--quick", "--json", "--no-sitl"))
    assert data["runs"] >= 3
    names = ("rk4_us_per_step", "rk4_payload_us_per_step", "rk4_us_per_python_call", "rtf", "rtf_payload")
    for name in names:
        assert 0.0 < data[f"{name}_min"] <= data[name] <= data[f"{name}_max"], name
    # the fields docs/speed.md quotes, and no others
    assert set(data) == {"runs"} | {f"{n}{s}" for n in names for s in ("", "_min", "_max")}


def test_scenario_metrics_have_units_and_named_disturbances():
    r = subprocess.run([sys.executable, "-m", "fahex_sitl.cli", "scenario",
                        str(MISSIONS / "paper_5_1_hover_payload.yaml")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    lines = {ln.split()[0]: ln for ln in r.stdout.splitlines()[1:7]}
    assert lines["max_pos_error"].endswith(" m") and lines["max_tilt_deg"].endswith(" deg")
    assert lines["saturated_time"].endswith(" s")
    assert "at   15.0 s, force x -1.80 N for 4 s: peak error" in r.stdout
    assert "at   11.0 s, payload kick x +4.00 rad/s: peak error" in r.stdout
    assert "at   57.0 s, force y -1.50 N from then on: peak error" in r.stdout


def test_numba_cache_is_keyed_on_the_sources_also_in_a_user_cache_dir(tmp_path):
    """numba checks only a function's own file, so the cache folder carries a hash of the tick path's sources: with
    NUMBA_CACHE_DIR set too (a user's folder holds one keyed folder per version), and a child process that inherits
    the keyed value keeps it instead of nesting another key."""
    code = "import os, fahex_sitl; print(os.environ['NUMBA_CACHE_DIR'])"
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    keyed = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                           check=True).stdout.strip()
    assert Path(keyed).parent == tmp_path and len(Path(keyed).name) == 16
    env["NUMBA_CACHE_DIR"] = keyed
    child = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                           check=True).stdout.strip()
    assert child == keyed
