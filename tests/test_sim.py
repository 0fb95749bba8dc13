"""The closed loop's package (``fahex_sitl.sim``): its ports and layouts, where its defaults live, what it loads,
and a scenario's data flow (its controllers read once, then passed down)."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np

from fahex_sitl.control import artifact
from fahex_sitl.control import layout as CL
from fahex_sitl.model.params import hover_state
from fahex_sitl.model.vehicle import LimitsConfig, default_vehicle
from fahex_sitl.campaign import montecarlo
from fahex_sitl.scenarios.runner import run_scenario
from fahex_sitl.scenarios.spec import CascadeSettings, Rates, load_scenario
from fahex_sitl.sim import ClosedLoop, EngineOptions
from fahex_sitl.sim import layout as S
from fahex_sitl.sim.ports import AllocationPorts
from fahex_sitl.sitl.vehicle.params import build_param_store

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
V = default_vehicle()


def _probe(code: str) -> set[str]:
    """The ``fahex_sitl.sitl`` modules, the artifact loader and numba, those loaded after running ``code`` in a fresh
    interpreter."""
    probe = (f"import sys\n{code}\n"
             "print([m for m in sys.modules if m.startswith('fahex_sitl.sitl') or m in "
             "('numba', 'fahex_sitl.control.artifact')])")
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr
    return set(eval(r.stdout.strip().splitlines()[-1]))


def test_a_scenario_reads_its_controllers_once_and_a_monte_carlo_chunk_once(monkeypatch):
    """The runner reads the four artifacts and passes them down; the closed loop does not read them again, and the
    draws of a Monte Carlo chunk share one reading (a draw perturbs only the simulated plant)."""
    reads = []
    real = artifact.load_controller

    def counting(path, **kw):
        reads.append(Path(path).name)
        return real(path, **kw)

    monkeypatch.setattr(artifact, "load_controller", counting)
    path = MISSIONS / "paper_5_2_waypoints.yaml"
    scn = dataclasses.replace(load_scenario(path), duration=0.1)
    run_scenario(scn, path.parent, log=False)
    assert sorted(reads) == ["guidance.yaml", "rollpitch.yaml", "thrust.yaml", "yaw.yaml"]
    reads.clear()
    perts = montecarlo.draw_perturbations(3, 0.1, seed=0)
    rows = montecarlo._chunk([(i, scn, path.parent, p) for i, p in enumerate(perts)])
    assert [i for i, _ in rows] == [0, 1, 2] and len(reads) == 4


def test_the_closed_loop_and_the_scenarios_do_not_load_the_sitl_and_the_options_load_no_numba():
    assert _probe("import fahex_sitl.sim.options, fahex_sitl.scenarios.spec, fahex_sitl.sim.layout") == set()
    # the closed loop reads no artifact itself: the shipped ones only when it is given none
    assert _probe("import fahex_sitl.sim.closed_loop") == {"numba"}
    loaded = _probe("from fahex_sitl.scenarios import runner\nfrom fahex_sitl.campaign import montecarlo\n"
                    "from fahex_sitl.robust import report\n"
                    "from fahex_sitl.sim import ClosedLoop\nfrom fahex_sitl.model.vehicle import default_vehicle\n"
                    "ClosedLoop(default_vehicle()).advance(0.01)")
    assert loaded == {"numba", "fahex_sitl.control.artifact"}


def test_each_default_has_one_home():
    """The scenario files' cascade settings and the SITL's parameters start from EngineOptions, whose limits are
    the vehicle's."""
    e, lim = EngineOptions(), LimitsConfig()
    assert (e.max_tilt_deg, e.max_speed_h, e.max_speed_up, e.max_speed_down) == (
        lim.max_tilt_deg, lim.max_speed_h, lim.max_speed_up, lim.max_speed_down)
    c = CascadeSettings()
    for f in dataclasses.fields(c):
        assert getattr(c, f.name) == getattr(e, f.name), f.name
    assert (Rates().physics_hz, Rates().control_hz) == (e.physics_hz, e.control_hz)
    ps = build_param_store(V, sysid=1, speedup=1.0, control_hz=500.0, physics_hz=1000.0)
    assert ps.get("MPC_ACC_HOR") == e.max_accel and ps.get("MPC_TILTMAX_AIR") == e.max_tilt_deg
    assert ps.get("MPC_YAWRAUTO_MAX") == e.max_yaw_rate_deg and ps.get("FAH_FLAT_LIM") == np.float32(e.flat_limit)


def test_the_named_views_are_the_kernels_arrays():
    """``out``, ``meas`` and the other per-tick arrays are views of the one work buffer the kernel writes, and the
    statistics land at their named indices."""
    loop = ClosedLoop(V, state=hover_state(V, (0.0, 0.0, -5.0)), ground=False)
    for name in ("out", "meas", "d", "gust"):
        assert np.shares_memory(getattr(loop, name), loop.work), name
    loop.arm()
    loop.attitude(0.05, 0.0)       # hold 0.05 rad of roll while hovering (force makes up the lateral part)
    loop.advance(1.0)
    assert loop.out[CL.O_F:CL.O_F + 6].sum() > 0.5 * V.mass * V.gravity      # thrusts written through the view
    # the tilt approaches the held roll (0.048 rad after 1 s, measured; no overshoot yet); nothing diverged
    assert 0.04 < loop.stats[S.ST_MAX_TILT] < 0.07 and loop.stats[S.ST_DIVERGED] == 0.0 and not loop.diverged
    loop.set_sensor_fault("velocity", "stuck")
    assert loop.faults[S.SENSOR_GROUPS.index("velocity")] == S.FAULT_STUCK
    held = loop.meas[3:6].copy()
    loop.advance(0.1)
    assert np.array_equal(loop.meas[3:6], held) and np.array_equal(loop._held[3:6], held)
    assert list(AllocationPorts._fields[-6:]) == ["ws_" + f for f in ("A", "b", "d", "R", "rhs", "p")]
    assert loop.log.shape[1] == S.N_LOG == sum(w for _, w in S.LOG_COLUMNS)
