"""Closed-loop flights of the nonlinear model with the shipped cascade (paper Sect. 5)."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fahex_sitl.model.params import hover_state
from fahex_sitl.model.vehicle import default_vehicle
from fahex_sitl.campaign.montecarlo import monte_carlo
from fahex_sitl.scenarios.runner import ExitStatus, run_file
from fahex_sitl.sim import DIST_FORCE, ClosedLoop

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
V = default_vehicle()


def tilt_deg(loop: ClosedLoop) -> np.ndarray:
    e = loop.logged("euler")
    return np.degrees(np.arccos(np.cos(e[:, 0]) * np.cos(e[:, 1])))


@pytest.fixture(scope="module")
def hover_payload():
    return run_file(MISSIONS / "paper_5_1_hover_payload.yaml")


@pytest.fixture(scope="module")
def waypoints():
    return run_file(MISSIONS / "paper_5_2_waypoints.yaml")


def test_documented_scenario_figures_match_fresh_flights(hover_payload, waypoints):
    """The figures docs/campaigns.md and the README quote (tolerances and their sources: tests/doc_figures.py)."""
    from doc_figures import mismatches

    assert mismatches("scenario_5_1", hover_payload.to_dict()) == []
    assert mismatches("scenario_5_2", waypoints.to_dict()) == []
    assert mismatches("scenario_rotor", run_file(MISSIONS / "rotor_failure_hover.yaml").to_dict()) == []


def test_sect_5_1_hover_with_payload_recovers(hover_payload):
    # the pass thresholds are in the scenario file
    r = hover_payload
    assert r.status is ExitStatus.COMPLETED
    assert r.passed, r.failures
    assert r.metrics["recovered_all"]
    assert r.metrics["slack_cable_steps"] == 0
    # the cable really paid out 0.1 -> 3 m, and the payload hangs below the drone on average
    from fahex_sitl.model.dynamics import winch

    assert winch(r.loop.t, r.loop.p)[0] == pytest.approx(3.0)
    assert r.loop.logged("cable_q")[-5000:, 2].mean() > 0.85


def test_sect_5_1_level_when_the_force_suffices_banks_when_not(hover_payload):
    # Sect. 5.1: "the drone needs to adjust its banking angle to prevent force saturation"; a fully actuated
    # vehicle stays level while the lateral force suffices (0.6 N < 1.15 N) and banks beyond it (1.8 N)
    loop = hover_payload.loop
    t = loop.logged("t")[:, 0]
    tilt = tilt_deg(loop)
    small = (t >= 5.0) & (t < 9.0)
    large = (t >= 15.0) & (t < 19.0)
    assert tilt[small].max() < 0.5
    assert tilt[large].max() > 3.0


def test_sect_5_2_waypoints_with_noise_and_disturbances(waypoints):
    # the pass thresholds are in the scenario file
    r = waypoints
    assert r.status is ExitStatus.COMPLETED and r.passed, r.failures
    assert r.metrics["waypoints_reached"] == 4
    assert r.metrics["recovered_all"]


def test_hover_rejects_a_lateral_step_level():
    # within the attainable lateral force the vehicle stays level and the integral action takes the step out
    loop = ClosedLoop(V, state=hover_state(V, (0.0, 0.0, -5.0)), log_capacity=20000)
    loop.arm()
    loop.add_disturbance(2.0, 1e9, DIST_FORCE, 1, 0.8)
    loop.advance(25.0)
    t = loop.logged("t")[:, 0]
    err = np.linalg.norm(loop.logged("pos") - loop.logged("ref_pos"), axis=1)
    assert not loop.diverged
    assert err[t > 20.0].max() < 0.01
    assert tilt_deg(loop).max() < 0.5


def test_hover_banks_against_a_lateral_step_beyond_the_force_limit():
    # 2 N persistent, beyond the lateral force the split keeps when banking (0.7 x 1 N): the vehicle banks, the
    # tilt carrying the rest, asin((2.0 - 0.7) / (m g)) = 11.5 deg (measured 11.1), and the step is taken out
    loop = ClosedLoop(V, state=hover_state(V, (0.0, 0.0, -5.0)), log_capacity=25000)
    loop.arm()
    loop.add_disturbance(2.0, 1e9, DIST_FORCE, 1, 2.0)
    loop.advance(40.0)
    t = loop.logged("t")[:, 0]
    err = np.linalg.norm(loop.logged("pos") - loop.logged("ref_pos"), axis=1)
    late = t > 25.0
    assert not loop.diverged
    assert err.max() < 1.0 and err[late].max() < 0.02
    assert tilt_deg(loop)[late].mean() == pytest.approx(math.degrees(math.asin(1.3 / V.weight)), abs=1.0)


def test_attitude_held_independently_of_position():
    # fully actuated: hold 4 deg of roll while hovering in place (the lateral force cancels the tilted thrust)
    loop = ClosedLoop(V, state=hover_state(V, (0.0, 0.0, -5.0)), log_capacity=20000)
    loop.arm()
    loop.attitude(math.radians(4.0), 0.0)
    loop.advance(15.0)
    t = loop.logged("t")[:, 0]
    late = t > 10.0
    assert np.degrees(loop.logged("euler")[late, 0]).mean() == pytest.approx(4.0, abs=0.3)
    assert np.linalg.norm(loop.logged("pos")[late] - [0, 0, -5], axis=1).max() < 0.05


def test_monte_carlo_200_draws_keep_scenario_2_stable():
    # 200 draws of m, I_xx, I_yy, I_zz and six motor time constants within +-20 % (the documented Monte Carlo)
    from doc_figures import mismatches

    mc = monte_carlo(MISSIONS / "paper_5_2_waypoints.yaml", draws=200, spread=0.2, seed=0)
    s = mc.summary()
    assert s["n_draws"] == 200 and s["stable"] == 200
    assert s["metrics"]["max_pos_error"]["max"] < 1.0
    assert all(r["status"] == "completed" for r in mc.runs)
    assert mismatches("montecarlo", s) == []


def test_scenario_cli_json_and_recording(tmp_path):
    rrd = tmp_path / "flight.rrd"
    r = subprocess.run([sys.executable, "-m", "fahex_sitl.cli", "scenario", str(MISSIONS / "paper_5_2_waypoints.yaml"),
                        "--json", "--rrd", str(rrd)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    assert data["status"] == "completed" and data["passed"]
    for k in ("rms_pos_error", "max_pos_error", "max_tilt_deg", "saturated_time", "max_recovery_time"):
        assert k in data["metrics"]
    assert rrd.stat().st_size > 100_000


def test_broken_scenario_file_is_one_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text((MISSIONS / "paper_5_2_waypoints.yaml").read_text().replace("duration: 90.0", "duration: -1"))
    r = subprocess.run([sys.executable, "-m", "fahex_sitl.cli", "scenario", str(bad)], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip() == f"error: {bad}: duration: must be > 0.0 s, got -1.0"


#: What the runtime (sitl, control, allocation, model, mission, mavlink) must never load: the design toolkit and our
#: own design and robustness packages (``fahex_sitl.design`` imports only numpy and scipy, so checking for
#: ``control`` alone would not see a runtime import of it).
DESIGN_SIDE = ("control", "slycot", "scipy.optimize", "fahex_sitl.design", "fahex_sitl.robust")


def _loaded_design_side(code: str) -> list:
    probe = f"import sys\n{code}\nprint([m for m in {DESIGN_SIDE!r} if m in sys.modules])"
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr
    return eval(r.stdout.strip().splitlines()[-1])


def test_tick_path_never_imports_the_design_toolkit():
    assert _loaded_design_side(
        "from fahex_sitl.sim import ClosedLoop\nfrom fahex_sitl.model.vehicle import default_vehicle\n"
        "c = ClosedLoop(default_vehicle()); c.arm(); c.advance(0.1)") == []


def test_the_daemons_whole_stack_never_imports_the_design_side():
    """``fahex-sitl run``'s stack (links, autopilot, MAVLink vehicle, closed loop), built and flown for a simulated
    second through the CLI's own entry point."""
    assert _loaded_design_side(
        "from fahex_sitl.cli import main\n"
        "rc = main(['run', '--no-gcs', '--no-api', '--listen', '127.0.0.1:0', '--speedup', '0', '--quiet',\n"
        "           '--sim-duration', '1'])\nassert rc == 0, rc") == []


def test_scheduled_rotor_failure_keeps_the_vehicle_upright():
    # failures scheduled from a scenario file; rotor 3 off at 5 s
    r = run_file(MISSIONS / "rotor_failure_hover.yaml")
    assert r.passed, r.failures
    assert r.loop.health[2] == 0.0
    yaw_rate = np.abs(r.loop.logged("omega_b")[:, 2])
    assert yaw_rate[-1] > 1.0  # the yaw is given up first: it spins


def test_scenario_failure_entries_are_validated(tmp_path):
    from fahex_sitl.config import ConfigError
    from fahex_sitl.scenarios.spec import load_scenario

    bad = tmp_path / "bad.yaml"
    bad.write_text((MISSIONS / "rotor_failure_hover.yaml").read_text().replace('unit: motor', 'unit: rates'))
    with pytest.raises(ConfigError, match=r"failures\[0\].mode: 'off' does not apply to unit 'rates'"):
        load_scenario(bad)
