"""Bad input everywhere: each mistake gives exit status 2 and one line ``error: …`` on stderr naming
what is wrong, never a traceback — for every subcommand, for the scripts in ``tools/``, and for errors raised in
the Monte Carlo worker processes. Plus ``--version`` and a ``--help`` without reStructuredText markup.

``fahex-sitl`` command lines run as children of the test process's pre-loaded launcher
(:mod:`fahex_sitl.testing.launcher`): each is its own process, with its own exit status and streams, as a fresh
``fahex-sitl`` would be, without paying the ~0.6 s of imports each time. ``--version`` and the tools run as fresh
processes."""

from __future__ import annotations

import subprocess
import sys

import pytest

from sitl_helpers import MISSIONS, ROOT, fahex_cli

CLI = ["fahex-sitl"]
TOOLS = ROOT / "tools"


def run(cmd, timeout=300, cwd=None):
    """``cmd`` (``fahex-sitl ...`` through the launcher, anything else as a fresh process) with its output."""
    if cmd[0] == "fahex-sitl":
        return fahex_cli(cmd[1:], cwd=cwd, timeout=timeout)
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=cwd)


def assert_one_line(r, *words):
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr + r.stdout, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


WAYPOINTS = str(MISSIONS / "paper_5_2_waypoints.yaml")


@pytest.mark.parametrize("args, words", [
    (["montecarlo", "/nonexistent/scn.yaml", "--draws", "2"], ["/nonexistent/scn.yaml", "not found"]),
    (["montecarlo", WAYPOINTS, "--draws", "0"], ["--draws", ">= 1", "got 0"]),
    (["montecarlo", WAYPOINTS, "--draws", "-3"], ["--draws", "got -3"]),
    (["montecarlo", WAYPOINTS, "--draws", "many"], ["--draws", "'many'"]),
    (["montecarlo", WAYPOINTS, "--spread", "-0.5"], ["--spread", "[0, 1)", "got -0.5"]),
    (["montecarlo", WAYPOINTS, "--spread", "2"], ["--spread", "negative masses", "got 2"]),
    (["montecarlo", WAYPOINTS, "--spread", "nan"], ["--spread"]),
    (["montecarlo", WAYPOINTS, "--seed", "-1"], ["--seed", ">= 0"]),
    (["scenario", "/nonexistent/scn.yaml"], ["/nonexistent/scn.yaml"]),
    (["scenario", str(MISSIONS / "square.plan")], ["square.plan", "unknown key"]),
    (["scenario", WAYPOINTS, "--rrd", "/dev/null/x.rrd"], ["/dev/null"]),
    (["openloop", "--vehicle", "/nonexistent/v.yaml"], ["/nonexistent/v.yaml"]),
    (["openloop", "--duration", "-1"], ["--duration", "> 0"]),
    (["openloop", "--wrench", "1", "2"], ["--wrench"]),
    (["openloop", "--wrench", "nan", "0", "0", "0", "0", "0"], ["--wrench", "finite"]),
    (["attainable", "--vehicle", str(MISSIONS / "square.waypoints")], ["square.waypoints"]),
    (["design", "--loops", "/nonexistent/loops"], ["/nonexistent/loops"]),
    (["design", "--control-hz", "0"], ["--control-hz"]),
    (["analyze", "--draws", "0"], ["--draws", ">= 1"]),
    (["bench", "--soak", "-1"], ["--soak", "> 0"]),
    (["run", "--mission", "/nonexistent/m.plan"], ["/nonexistent/m.plan", "No such file"]),
    (["run", "--speedup", "fast"], ["--speedup"]),
    (["run", "--instance", "400"], ["--instance", "0..253"]),
    (["run", "--param", "FOO"], ["--param", "NAME=VALUE"]),
    (["run", "--tlog-per-link"], ["--tlog-per-link", "--tlog"]),
    (["run", "--seed", "-2"], ["--seed"]),
    (["run", "--no-gcs", "--no-api", "--out", "nohost.invalid:5"], ["link out0", "nohost.invalid"]),
    (["run", "--signing-key-file", "/nonexistent/key"], ["/nonexistent/key"]),
    (["run", "--home", "1,2"], ["--home", "LAT,LON,ALT", "e.g. --home 47.397742,8.545594,488"]),
    (["run", "--home", "100,0,0"], ["--home", "latitude 100.0", "e.g. --home 47.397742,8.545594,488"]),
    (["run", "--listen", "99999"], ["--listen", "port 99999", "0..65535", "e.g. --listen"]),
    (["run", "--gcs-remote", "nohost"], ["--gcs-remote", "HOST:PORT", "e.g. --gcs-remote 127.0.0.1:14550"]),
    (["run", "--no-gcs", "--no-api"], ["no link left", "--listen PORT"]),
    (["run", "--param", "FOO_BAR=3"], ["FOO_BAR", "unknown parameter"]),
    (["run", "--log-dir", str(MISSIONS / "square.waypoints")], ["--log-dir", "not a directory"]),
    (["nosuchcommand"], ["invalid choice"]),
    ([], ["required"]),
])
def test_cli_mistake_is_one_line(args, words, tmp_path):
    assert_one_line(run([*CLI, *args], cwd=tmp_path), *words)


def test_mission_file_error_names_the_path_once(tmp_path):
    bad = tmp_path / "bad.waypoints"
    bad.write_text("QGC WPL 110\n0\t1\t3\t16\t0\t0\t0\tnan\t95.0\t8.5\t10\t1\n")
    line = assert_one_line(run([*CLI, "run", "--mission", str(bad), "--no-gcs", "--no-api", "--listen", "0"]))
    assert line.count(str(bad)) == 1 and "line 2" in line, line


def test_unwritable_output_is_one_line(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert_one_line(run([*CLI, "attainable", "--out", str(blocker / "sub")]), str(blocker / "sub"))


def test_monte_carlo_worker_error_reaches_the_user_as_one_line(tmp_path):
    """The scenario reads fine but names a vehicle file that is missing: the workers fail (a ConfigError, which
    pickles back) and the user sees its one line, not a BrokenProcessPool."""
    scn = tmp_path / "scn.yaml"
    scn.write_text(open(WAYPOINTS).read().replace("name: paper_5_2_waypoints",
                                                  "name: broken\nvehicle: missing_vehicle.yaml"))
    assert_one_line(run([*CLI, "montecarlo", str(scn), "--draws", "2", "--no-plots"]), "missing_vehicle.yaml")


def test_version_from_package_metadata():
    from importlib.metadata import version

    r = run([sys.executable, "-m", "fahex_sitl.cli", "--version"])
    assert r.returncode == 0 and r.stdout.strip() == f"fahex-sitl {version('fahex-sitl')}"


@pytest.mark.parametrize("sub", [[], ["run"], ["montecarlo"], ["scenario"], ["design"]])
def test_help_has_no_rst_markup(sub):
    r = run([*CLI, *sub, "--help"])
    assert r.returncode == 0 and "``" not in r.stdout and ":class:" not in r.stdout, r.stdout


# ---- tools/ --------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("script, args, words", [
    ("fly_mission.py", ["/nonexistent/m.plan"], ["/nonexistent/m.plan"]),
    ("fly_mission.py", ["--set", "RTL_RETURN_ALT"], ["--set", "NAME=VALUE"]),
    ("fly_mission.py", ["--timeout", "0"], ["--timeout"]),
    ("fly_mission.py", ["--connect", "udpin:nohost.invalid:5", "--wait", "1"], ["--connect"]),
    ("fly_mission.py", ["--connect", "udpin:0.0.0.0:99999"], ["--connect udpin:0.0.0.0:99999", "0..65535",
                                                              "e.g. --connect udpin:0.0.0.0:14550"]),
    ("fly_mission.py", ["--connect", "udpin:0.0.0.0:port"], ["--connect", "'port'"]),
    ("openloop_compare.py", ["--duration", "0"], ["--duration"]),
    ("attainable_sets.py", ["--vehicle", "/nonexistent/v.yaml"], ["/nonexistent/v.yaml"]),
    ("design_figures.py", ["--loops", "/nonexistent/loops"], ["/nonexistent/loops"]),
    ("paper_scenarios.py", ["--frobnicate"], ["--frobnicate"]),
])
def test_tool_mistake_is_one_line(script, args, words, tmp_path):
    assert_one_line(run([sys.executable, str(TOOLS / script), *args], cwd=tmp_path), *words)


def test_cli_mistake_never_blames_the_command_line(tmp_path):
    """Each option parsed from text names itself, not "command line". (Should one parse, the vehicle stops after
    5 s and sends nowhere near 14550/14540.)"""
    for args in (["--home", "100,0,0"], ["--listen", "x:y"], ["--out", "host:port"], ["--api-remote", "a:b:c"]):
        safe = ["--duration", "5", "--gcs-remote", "127.0.0.1:9"] + ([] if args[0] == "--api-remote" else ["--no-api"])
        line = assert_one_line(run([*CLI, "run", *args, *safe], cwd=tmp_path))
        assert "command line" not in line and line.startswith(f"error: {args[0]}"), line


def test_port_clash_names_the_instance_and_a_free_one(tmp_path):
    """The GCS link's port (18570+N) taken by someone else: the line names --instance N and an instance whose
    ports are free. The GCS link would send to a free port, never to 14550."""
    import socket

    from sitl_helpers import free_instance
    from fahex_sitl.testing import free_udp_port

    n = free_instance()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("0.0.0.0", 18570 + n))
        r = run([*CLI, "run", "--instance", str(n), "--no-api", "--gcs-remote", f"127.0.0.1:{free_udp_port()}",
                 "--duration", "5"], cwd=tmp_path)
    line = assert_one_line(r, f"--instance {n}", f"port {18570 + n} is in use", "run this one with --instance",
                           "--no-gcs")
    suggested = int(line.split("run this one with --instance ")[1].split()[0])
    assert suggested > n


def test_listen_port_clash_says_pick_another(tmp_path):
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("0.0.0.0", 0))
        port = taken.getsockname()[1]
        r = run([*CLI, "run", "--no-gcs", "--no-api", "--listen", str(port), "--duration", "5"], cwd=tmp_path)
    assert_one_line(r, "--listen", f"port {port} is in use", "pick another")


def test_fly_mission_port_in_use_names_the_way_out(tmp_path):
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("0.0.0.0", 0))
        port = taken.getsockname()[1]
        r = run([sys.executable, str(TOOLS / "fly_mission.py"), "--connect", f"udpin:0.0.0.0:{port}", "--wait", "1"],
                cwd=tmp_path)
    assert_one_line(r, f"--connect udpin:0.0.0.0:{port}", "in use", "--gcs-remote")


def test_campaign_scenario_not_found_says_where_it_looked(tmp_path):
    (tmp_path / "c.yaml").write_text("name: c\nscenarios: [nope.yaml]\n")
    assert_one_line(run([*CLI, "campaign", "c.yaml", "--no-plots"], cwd=tmp_path),
                    "nope.yaml: file not found", f"looked in {tmp_path}/", "shipped scenarios: hover_pulse.yaml")


def test_fly_mission_without_a_vehicle_says_what_it_waits_for(tmp_path):
    from fahex_sitl.testing import free_udp_port

    url = f"udpin:127.0.0.1:{free_udp_port()}"
    r = run([sys.executable, str(TOOLS / "fly_mission.py"), "--connect", url, "--wait", "1"], cwd=tmp_path)
    assert f"waiting up to 1 s for a vehicle heartbeat on {url}" in r.stdout
    assert_one_line(r, "no vehicle heartbeat", url)


@pytest.mark.slow
def test_fly_mission_unknown_parameter_is_refused_before_flying(fahex_sitl, tmp_path):
    v = fahex_sitl(speedup=10)
    r = run([sys.executable, str(TOOLS / "fly_mission.py"), "--connect", v.pymavlink_url, "--set", "FOO_BAR=3",
             "--wait", "60"], cwd=tmp_path)
    assert_one_line(r, "--set FOO_BAR", "no such parameter")
    assert "uploaded" not in r.stdout and "armed" not in r.stdout
    v.stop()
    assert "Armed" not in v.log
