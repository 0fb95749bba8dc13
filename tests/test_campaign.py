"""Campaigns: the same draws on a real Dask cluster (a `dask scheduler` and `dask worker` processes) as in the local
pool, a killed worker's flights run elsewhere and counted once, Ctrl-C then resume without redoing a flight, the
linearised sector check inside and past the μ margin, and campaign-file mistakes as one line."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sitl_helpers import fahex_cli

CLI = [sys.executable, "-m", "fahex_sitl.cli"]
# the default engine unless a test names a scheduler; an unreachable one is given up after 3 s, not dask's 30 s
ENV = {**os.environ, "DASK_SCHEDULER_ADDRESS": "", "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "3s"}


def _scenario(tmp: Path, name: str, duration: float) -> Path:
    p = tmp / f"{name}.yaml"
    p.write_text(f"""name: {name}
duration: {duration}
seed: 3
initial: {{pos: [0, 0, -5]}}
setpoints:
  - {{t: 0.0, pos: [0.5, 0, -5]}}
disturbances:
  - {{kind: force, axis: y, value: 0.5, t_start: 0.5, duration: 0.3}}
""")
    return p


def _campaign(tmp: Path, draws: int, duration: float, extra: str = "") -> Path:
    _scenario(tmp, "short", duration)
    p = tmp / "camp.yaml"
    p.write_text(f"""name: camp
draws: {draws}
scenarios: [short.yaml]
boxes:
  - {{name: p20, spread: 0.2}}
failures:
  - {{name: none}}
  - {{name: out, failures: [{{t: 0.8, unit: motor, mode: "off", instance: 2}}]}}
{extra}""")
    return p


def _rows(out: Path) -> list[str]:
    p = out / "rows.jsonl"
    return p.read_text().splitlines() if p.exists() else []


def _wait_rows(out: Path, n: int, proc: subprocess.Popen, timeout: float = 120.0) -> int:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        k = len(_rows(out))
        if k >= n:
            return k
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.01)
    raise AssertionError(f"fewer than {n} rows after {timeout} s")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A `dask scheduler` on a free port (``--port 0``; the address read from its scheduler file) and two
    `dask worker` processes without nannies (a killed worker stays dead), one thread each."""
    from distributed import Client

    tmp = tmp_path_factory.mktemp("dask")
    sfile = tmp / "scheduler.json"
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                               "--port", "0", "--no-dashboard", "--scheduler-file", str(sfile)],
                              stdout=subprocess.DEVNULL, stderr=open(tmp / "scheduler.log", "w"))]
    try:
        t_end = time.monotonic() + 60
        while not (sfile.exists() and sfile.read_text().strip()) and time.monotonic() < t_end:
            time.sleep(0.1)
        address = json.loads(sfile.read_text())["address"]

        def worker(i: int) -> subprocess.Popen:
            p = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                                  "--no-nanny", "--no-dashboard", "--host", "127.0.0.1", "--name", f"w{i}"],
                                 stdout=subprocess.DEVNULL, stderr=open(tmp / f"worker{i}.log", "w"))
            procs.append(p)
            return p

        workers = [worker(1), worker(2)]
        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=60)
        yield {"address": address, "workers": workers, "add_worker": worker}
    finally:
        for p in procs:
            p.kill()
            p.wait()


@pytest.mark.slow
@pytest.mark.xdist_group("dask_cluster")  # one scheduler and its workers for both cluster tests
def test_montecarlo_draws_identical_on_a_dask_cluster(cluster, tmp_path):
    """``montecarlo FILE --draws 24 --seed 7 --json``: ``draws`` identical field for field with and without
    ``--scheduler`` (two workers, completion order free)."""
    scn = _scenario(tmp_path, "mc", 1.0)
    args = [*CLI, "montecarlo", str(scn), "--draws", "24", "--seed", "7", "--json", "--no-plots"]
    local = fahex_cli(args[len(CLI):], env=ENV, timeout=300)
    dask = fahex_cli([*args[len(CLI):], "--scheduler", cluster["address"]], env=ENV, timeout=300)
    assert local.returncode == 0 and dask.returncode == 0, (local.stderr, dask.stderr)
    a, b = json.loads(local.stdout), json.loads(dask.stdout)
    assert a["engine"].startswith("local pool") and b["engine"].startswith("dask") and "2 workers" in b["engine"]
    assert len(a["draws"]) == 24 and [d["draw"] for d in a["draws"]] == list(range(24))
    assert a["draws"] == b["draws"]
    assert dask.stderr == "" and local.stderr == ""  # no progress under --json


@pytest.mark.slow
@pytest.mark.xdist_group("dask_cluster")
def test_campaign_survives_a_killed_worker(cluster, tmp_path):
    """A worker killed (SIGKILL) mid-campaign: its flights run on the others, every flight is in the table once,
    and the table equals the in-process run of the same campaign."""
    camp = _campaign(tmp_path, draws=18, duration=20.0)  # long enough (about 3 s of CPU) to kill a worker mid-run
    victim = cluster["add_worker"](3)
    from distributed import Client

    with Client(cluster["address"], timeout="30s") as c:
        c.wait_for_workers(3, timeout=60)
        addr = next(a for a, w in c.scheduler_info()["workers"].items() if w.get("name") == "w3")
        out = tmp_path / "dask"
        proc = subprocess.Popen([*CLI, "campaign", str(camp), "--out", str(out), "--scheduler", cluster["address"],
                                 "--json", "--no-plots"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=ENV)
        _wait_rows(out, 1, proc)
        t_end = time.monotonic() + 60
        while not c.processing([addr]).get(addr) and time.monotonic() < t_end:  # the victim holds flights
            time.sleep(0.005)
        held = c.processing([addr]).get(addr)
        victim.kill()
        at_kill = len(_rows(out))
    assert held, "the victim never held a chunk"
    assert victim.wait(10) == -signal.SIGKILL
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode in (0, 1), stderr  # 1: a flight crashed (rotor 2 out for 19 s: some draws do)
    r = json.loads(stdout)
    keys = [json.loads(x)["key"] for x in _rows(out)]
    assert at_kill < 36 and len(keys) == 36 == len(set(keys)) and r["done"] == r["ran"] == 36
    local = fahex_cli(["campaign", str(camp), "--out", str(tmp_path / "local"), "--workers", "1", "--json",
                       "--no-plots"], env=ENV, timeout=300)
    assert local.returncode == proc.returncode, local.stderr
    import pyarrow.parquet as pq

    assert pq.read_table(out / "results.parquet").to_pylist() == \
        pq.read_table(tmp_path / "local" / "results.parquet").to_pylist()


@pytest.mark.slow
def test_campaign_ctrl_c_then_resume_does_not_redo_finished_flights(tmp_path):
    """SIGINT to the campaign's process group (as Ctrl-C on a terminal): exit 130 with the finished flights stored;
    the same command then runs only the others, and appends nothing twice."""
    # 30 flights of 120 simulated seconds in chunks of 2: each chunk takes ~0.5 s of a core even at 500x real time,
    # so after the first 3 rows at least 12 chunks (~3 s on two workers) are still to run when Ctrl-C lands (with
    # 30 s flights the run could end before the signal, on a quiet machine)
    camp = _campaign(tmp_path, draws=15, duration=120.0)
    out = tmp_path / "out"
    args = [*CLI, "campaign", str(camp), "--out", str(out), "--workers", "2", "--json", "--no-plots"]
    # SIGINT as a terminal's foreground job has it: a suite started in the background (`cmd &`) passes SIGINT
    # ignored to its children, and Python then never raises KeyboardInterrupt
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
                            start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    _wait_rows(out, 3, proc)
    os.killpg(proc.pid, signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    first = json.loads(stdout)
    before = _rows(out)
    assert first["interrupted"] and first["done"] == len(before) and 3 <= len(before) < 30
    assert (out / "results.parquet").exists()
    again = fahex_cli(args[len(CLI):], env=ENV, timeout=300)
    assert again.returncode in (0, 1), again.stderr  # 1: a flight crashed (rotor 2 out), not a failure here
    r = json.loads(again.stdout)
    after = _rows(out)
    assert r["skipped"] == len(before) and r["ran"] == 30 - len(before) and r["done"] == 30
    assert after[:len(before)] == before and len(after) == 30 == len({json.loads(x)["key"] for x in after})
    assert again.stderr == ""  # no progress under --json
    third = json.loads(fahex_cli(args[len(CLI):], env=ENV, timeout=300).stdout)
    assert third["ran"] == 0 and third["skipped"] == 30


def test_linear_sector_check_inside_and_past_the_margin():
    """The μ-analysis model per draw: no draw of the ±20 % box (inside the modal margin, about 1.03 in
    docs/design.md) leaves the sector; draws of the ±50 % box (2.5 x) do, and the report says where."""
    from fahex_sitl.campaign.flight import linear_check
    from fahex_sitl.campaign.report import _where
    from fahex_sitl.campaign.spec import PARAMETERS, draw_unit

    rows = {}
    for spread in (0.2, 0.5):
        rows[spread] = []
        for d in range(150):
            f = 1.0 - spread + 2.0 * spread * draw_unit(0, d)
            rows[spread].append({**{f"f_{p}": x for p, x in zip(PARAMETERS, f)},
                                 **linear_check(None, tuple(f), 0.6, 0.55)})
    assert all(r["lin_in_sector"] and r["lin_stable"] for r in rows[0.2])
    bad = [r for r in rows[0.5] if not r["lin_in_sector"]]
    assert bad and all(r["lin_stable"] for r in rows[0.5])  # stability margin ~4.9 (docs/design.md): none unstable
    assert all(r["lin_max_real"] >= -0.6 or r["lin_min_damping"] <= 0.55 for r in bad)
    where = _where(rows[0.5], bad)
    assert set(where["shift_sd"]) == set(PARAMETERS) == set(where["violator_mean"]) == set(where["order"])
    shifts = [abs(where["shift_sd"][p]) for p in where["order"]]
    assert shifts == sorted(shifts, reverse=True)
    assert all(0.0 <= x <= 1.0 for x in where["violators_above_nominal"].values())


@pytest.mark.parametrize("body, words", [
    ("boxes: [{name: a, m: [1.2, 0.8]}]", ["boxes", "low > high"]),
    ("boxes: [{name: a, spread: 1.5}]", ["spread"]),
    ("bogus: 1", ["bogus", "unknown key"]),
    ("failures: [{name: late, each_rotor_out_at: 99.0}]", ["failures.late", "not before the end"]),
    ("seeds: [1, 1]", ["seeds", "twice"]),
])
def test_campaign_file_mistakes_are_one_line(tmp_path, body, words):
    _scenario(tmp_path, "short", 1.0)
    camp = tmp_path / "bad.yaml"
    camp.write_text(f"name: bad\nscenarios: [short.yaml]\n{body}\n")
    r = fahex_cli(["campaign", str(camp), "--out", str(tmp_path / "o")], env=ENV, timeout=120)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and r.stderr.startswith("error: "), r.stderr
    assert all(w in r.stderr for w in words), r.stderr


def test_unreachable_scheduler_and_changed_campaign_are_refused(tmp_path):
    camp = _campaign(tmp_path, draws=1, duration=1.0)
    bad = fahex_cli(["campaign", str(camp), "--out", str(tmp_path / "o"), "--scheduler", "tcp://127.0.0.1:9"],
                    env=ENV, timeout=120)
    assert bad.returncode == 2 and "--scheduler" in bad.stderr and bad.stderr.count("\n") == 1, bad.stderr
    ok = fahex_cli(["campaign", str(camp), "--out", str(tmp_path / "o"), "--workers", "1", "--json"], env=ENV,
                   timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert {Path(p).name for p in json.loads(ok.stdout)["figures"]} == {"campaign_camp_hist.png",
                                                                      "campaign_camp_worst.png"}
    camp.write_text(camp.read_text().replace("draws: 1", "draws: 2"))
    again = fahex_cli(["campaign", str(camp), "--out", str(tmp_path / "o")], env=ENV, timeout=120)
    assert again.returncode == 2 and "another version" in again.stderr, again.stderr


def test_campaign_progress_on_a_terminal_only(tmp_path):
    """Flights done, rate and ETA on a terminal; nothing but the JSON object under ``--json``."""
    from test_progress import run_on_terminal

    camp = _campaign(tmp_path, draws=2, duration=1.0)
    args = [*CLI, "campaign", str(camp), "--workers", "1", "--no-plots"]
    rc, out, shown = run_on_terminal([*args, "--out", str(tmp_path / "a")])
    assert rc == 0 and "campaign camp" in shown and "4/4" in shown and "flight" in shown, shown  # tqdm: n/total, rate
    rc, out, shown = run_on_terminal([*args, "--out", str(tmp_path / "b"), "--json"])
    assert rc == 0 and json.loads(out)["done"] == 4 and "flight" not in shown, shown


def test_store_keeps_one_row_per_key_and_drops_a_torn_line(tmp_path):
    """A key is appended once (a second result for it is not counted); a half-written last line (the driver killed
    mid-write) is cut on reopening, so its flight runs again; the table has one row per key."""
    from fahex_sitl.campaign.store import ResultStore

    s = ResultStore(tmp_path, "c", "h1")
    assert s.add("a", {"key": "a", "x": 1.0}) and s.add("b", {"key": "b", "x": None})
    assert not s.add("a", {"key": "a", "x": 2.0})
    s.close()
    with open(tmp_path / "rows.jsonl", "a") as fh:
        fh.write('{"key": "c", "x"')
    s = ResultStore(tmp_path, "c", "h1")
    assert s.done() == {"a", "b"} and s.rows["a"]["x"] == 1.0
    assert (tmp_path / "rows.jsonl").read_text().count("\n") == 2
    s.add("c", {"key": "c", "x": 3.0})
    s.close()
    import pyarrow.parquet as pq

    paths = s.write_tables()
    assert pq.read_table(paths[0]).to_pylist() == [{"key": "a", "x": 1.0}, {"key": "b", "x": None},
                                                   {"key": "c", "x": 3.0}]
    assert paths[1].read_text().splitlines()[0] == '"key","x"'
    from fahex_sitl.config import ConfigError

    with pytest.raises(ConfigError, match="another version"):
        ResultStore(tmp_path, "c", "h2")
