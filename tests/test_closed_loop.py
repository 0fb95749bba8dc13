"""The compiled closed loop (``ClosedLoop`` / ``run_ticks``): sensor faults, saturation accounting, and arrays
replaced between calls reaching the kernel."""

from __future__ import annotations

import numpy as np
import pytest

from fahex_sitl.control import layout as CL
from fahex_sitl.model.params import hover_state
from fahex_sitl.model.vehicle import default_vehicle
from fahex_sitl.sim import DIST_FORCE, ClosedLoop, garbage_value

V = default_vehicle()


def _hovering(**kw) -> ClosedLoop:
    loop = ClosedLoop(V, state=hover_state(V, (0.0, 0.0, -5.0)), ground=False, **kw)
    loop.arm()
    return loop


def test_garbage_fault_is_uniform_nonsense_with_the_shipped_noiseless_sensors():
    """The shipped vehicle's sensor sigmas are 0; the garbage fault must still give uniform values on ±10, not a
    constant."""
    assert not np.any(_hovering().sigma)
    loop = _hovering(log_capacity=2000)
    loop.set_sensor_fault("position", "garbage")
    loop.advance_ticks(2000)
    pos = loop.logged("meas")[:, 0:3]
    assert np.all(np.abs(pos) <= 10.0)
    # 6000 draws of U(-10, 10): mean 0 and standard deviation 20/sqrt(12) = 5.77; the bounds are ~6 standard errors
    # of the sample mean (0.075) and of the sample deviation (~0.04)
    assert abs(pos.mean()) < 0.5 and abs(pos.std() - 20.0 / np.sqrt(12.0)) < 0.3
    assert len(np.unique(pos)) == pos.size
    # the velocity group stays healthy: tick k measures the state that tick k-1 ended in (noiseless sensors)
    assert np.array_equal(loop.logged("meas")[1:, 3:6], loop.logged("vel")[:-1])


def test_garbage_value_is_a_pure_function():
    v = [garbage_value(s, i) for s in range(100) for i in range(12)]
    assert v == [garbage_value(s, i) for s in range(100) for i in range(12)]
    assert min(v) >= -10.0 and max(v) < 10.0


def test_a_failed_rotor_does_not_count_as_saturated():
    """With rotor 1 off, the rotors at a bound are the working ones within SATURATION_TOL of it (the opposite
    rotor, 4, idles at its lower bound to balance the torque); the failed rotor has no range and is not one."""
    from fahex_sitl.allocation.wls import SATURATION_TOL

    loop = _hovering()
    health = np.ones(6)
    health[0] = 0.0
    loop.set_rotor_health(health)
    for _ in range(20):
        loop.advance(0.25)
        assert not loop.diverged
        f = loop.out[CL.O_F:CL.O_F + 6]
        at_bound = [j for j in range(1, 6) if f[j] <= V.f_min + SATURATION_TOL or f[j] >= V.f_max - SATURATION_TOL]
        assert loop.out[CL.O_N_SAT] == len(at_bound), (f, loop.out[CL.O_N_SAT])   # the failed one counted once


def test_arrays_replaced_between_calls_reach_the_kernel():
    """A disturbance added, and a rotor health set, after the loop has run take effect on the next call."""
    a, b = _hovering(), _hovering()
    a.advance(1.0)
    b.advance(1.0)
    b.add_disturbance(1.0, 3.0, DIST_FORCE, 1, 2.0)       # 2 N east from t = 1 s
    a.advance(1.0)
    b.advance(1.0)
    assert b.y[1] - a.y[1] > 0.01                          # pushed east while a stays put
    h = np.ones(6)
    h[2] = 0.0
    b.set_rotor_health(h)
    b.advance(0.2)
    assert b.out[CL.O_F + 2] == 0.0 and b.out[CL.O_OMEGA + 2] == 0.0     # the failed rotor's thrust and speed


@pytest.mark.parametrize("n", [1, 7, 600])
def test_a_run_does_not_depend_on_how_it_is_cut_into_calls(n):
    """The noise blocks are read by row offset: 1,200 ticks in calls of n ticks give the same state."""
    from fahex_sitl.model.sensors import SensorConfig
    from dataclasses import replace

    noisy = replace(V, sensors=SensorConfig(pos_noise=0.02, vel_noise=0.05, att_noise=0.002, rate_noise=0.01))
    ref = ClosedLoop(noisy, state=hover_state(noisy, (0.0, 0.0, -5.0)), ground=False, rng=np.random.default_rng(3))
    cut = ClosedLoop(noisy, state=hover_state(noisy, (0.0, 0.0, -5.0)), ground=False, rng=np.random.default_rng(3))
    ref.arm()
    cut.arm()
    ref.advance_ticks(1200)
    for _ in range(1200 // n):
        cut.advance_ticks(n)
    cut.advance_ticks(1200 % n)
    assert np.array_equal(ref.y, cut.y)
