"""Control allocation (docs/vehicle.md §4, paper Sect. 3.4): bounded WLS by the exact active set, cross-checked by
OSQP.

Each test states what it verifies. Reference solutions come from the definition of the QP (its KKT conditions,
computed here with numpy from M, W_v, W_u, γ, f_d) and from scipy's BVLS (``scipy.optimize.lsq_linear``), neither of
which shares code with the numba core; the OSQP backend is a third, first-order solver of the same QP.
"""

from __future__ import annotations

import subprocess
import sys

import numba
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import lsq_linear

from fahex_sitl.allocation import (
    AllocationResult, WlsAllocator, make_allocator, make_workspace, priority_weights, wls_active_set,
)
from fahex_sitl.model.geometry import effectiveness_matrix, hover_thrusts, hover_wrench
from fahex_sitl.model.vehicle import default_vehicle

FX, FY, FZ, TX, TY, TZ = range(6)


@pytest.fixture(scope="module")
def vehicle():
    return default_vehicle()


@pytest.fixture(scope="module")
def hover(vehicle):
    return hover_wrench(vehicle)


def stacked(alloc: WlsAllocator, v: np.ndarray, f_d: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``A = [√γ W_v M; W_u]``, ``b = [√γ W_v v; W_u f_d]`` from the allocator's public parameters."""
    f_d = alloc.f_preferred if f_d is None else f_d
    sg = np.sqrt(alloc.gamma)
    a = np.vstack([sg * alloc.wv[:, None] * alloc.effectiveness, np.diag(alloc.wu)])
    b = np.concatenate([sg * alloc.wv * v, alloc.wu * f_d])
    return a, b


def assert_kkt(alloc: WlsAllocator, v: np.ndarray, f: np.ndarray, f_d: np.ndarray | None = None,
               rtol: float = 1e-10) -> None:
    """KKT conditions of ``min ‖A f − b‖², lb ≤ f ≤ ub`` at ``f``, from the definition.

    Gradient ``g = 2 Aᵀ(A f − b)``: free rotors need ``g_j = 0``, rotors at the lower bound ``g_j ≥ 0``, at the
    upper bound ``g_j ≤ 0`` (a fixed rotor, lb = ub, may have any sign). The tolerance is the rounding size of
    ``g_j``, ``rtol · ‖A_j‖ · (‖b‖ + ‖A‖ ‖f‖)``; rtol = 1e-10 corresponds to thrust errors of ~1e-9 N.
    """
    a, b = stacked(alloc, v, f_d)
    lb, ub = alloc.lb, alloc.ub
    assert np.all(np.isfinite(f))
    assert np.all(f >= lb) and np.all(f <= ub), f"bounds violated: {f}"
    g = 2.0 * a.T @ (a @ f - b)
    tol = rtol * np.linalg.norm(a, axis=0) * (np.linalg.norm(b) + np.linalg.norm(a, 2) * np.linalg.norm(f))
    at_lb = f <= lb + 1e-12
    at_ub = f >= ub - 1e-12
    fixed = lb >= ub
    free = ~at_lb & ~at_ub
    assert np.all(np.abs(g[free]) <= tol[free]), f"stationarity: g={g}, tol={tol}, f={f}"
    assert np.all(g[at_lb & ~fixed] >= -tol[at_lb & ~fixed]), f"lower-bound multiplier < 0: g={g}, f={f}"
    assert np.all(g[at_ub & ~fixed] <= tol[at_ub & ~fixed]), f"upper-bound multiplier < 0: g={g}, f={f}"


def random_wrenches(vehicle, rng: np.random.Generator, n: int) -> np.ndarray:
    """Demands around three operating points: hover (70 %), near-idle thrust (15 %) and near-full thrust (15 %),
    so that lower and upper rotor bounds both bind. Spread per axis: 0.8 N lateral, 2 N vertical, 0.15 N m
    roll/pitch, 0.4 N m yaw (about half the hover authority of docs/vehicle.md §2 on each axis)."""
    pick = rng.random(n)[:, None]
    idle = np.array([0.0, 0.0, -2.0, 0.0, 0.0, 0.0])
    full = np.array([0.0, 0.0, -62.0, 0.0, 0.0, 0.0])  # all rotors at 12.24 N give F_z = -69 N
    base = np.where(pick < 0.70, hover_wrench(vehicle), np.where(pick < 0.85, idle, full))
    return base + rng.normal(size=(n, 6)) * np.array([0.8, 0.8, 2.0, 0.15, 0.15, 0.4])


# ---- (1) the two backends agree ------------------------------------------------------------------------------------

def test_backends_agree_on_10000_random_wrenches(vehicle):
    """GIVEN 10,000 random demands around hover, idle and full thrust, most of them outside the attainable set,
    fed in sequence (so both backends warm-start from unrelated previous solutions)
    WHEN the active-set and OSQP backends allocate them
    THEN thrusts and achieved wrenches agree to 1e-6 N (N m), all thrusts are within bounds, and both rotor
    bounds were exercised."""
    rng = np.random.default_rng(20240611)
    demands = random_wrenches(vehicle, rng, 10_000)
    exact_as = make_allocator(vehicle, backend="active_set")
    osqp_ = make_allocator(vehicle, backend="osqp")
    m_inv = np.linalg.inv(effectiveness_matrix(vehicle))
    unattainable = np.any((demands @ m_inv.T < vehicle.f_min) | (demands @ m_inv.T > vehicle.f_max), axis=1)
    assert 0.4 < unattainable.mean() < 0.9, unattainable.mean()

    df = np.empty(len(demands))
    dw = np.empty(len(demands))
    n_low = n_high = 0
    for k, v in enumerate(demands):
        r1 = exact_as.allocate(v)
        r2 = osqp_.allocate(v)
        assert r1.exact
        assert np.all(r1.f >= vehicle.f_min) and np.all(r1.f <= vehicle.f_max)
        assert np.all(r2.f >= vehicle.f_min) and np.all(r2.f <= vehicle.f_max)
        df[k] = np.max(np.abs(r1.f - r2.f))
        dw[k] = np.max(np.abs(r1.achieved_wrench - r2.achieved_wrench))
        n_low += r1.saturated_low.any()
        n_high += r1.saturated_high.any()
    assert df.max() < 1e-6, f"thrusts differ by up to {df.max():.3g} N (demand {demands[df.argmax()]})"
    assert dw.max() < 1e-6, f"wrenches differ by up to {dw.max():.3g} (demand {demands[dw.argmax()]})"
    assert n_low > 3000 and n_high > 500, (n_low, n_high)


# ---- (2) attainable demands are reproduced exactly -----------------------------------------------------------------

def test_feasible_wrench_is_reproduced_exactly(vehicle):
    """GIVEN demands M f* made from thrusts f* strictly inside the bounds, each allocated right after an
    unattainable demand (so the warm start holds saturated rotors that must be released)
    WHEN allocated
    THEN the wrench is reproduced to 1e-9 N (N m), f = f*, no rotor is flagged and the result is exact."""
    rng = np.random.default_rng(7)
    m = effectiveness_matrix(vehicle)
    alloc = make_allocator(vehicle)
    far = hover_wrench(vehicle) + np.array([3.0, -3.0, 4.0, 0.5, -0.5, 1.5])
    for _ in range(500):
        alloc.allocate(far + rng.normal(size=6) * 0.5)
        f_star = rng.uniform(0.05, vehicle.f_max - 0.05, size=6)
        v = m @ f_star
        r = alloc.allocate(v)
        assert isinstance(r, AllocationResult) and r.exact
        np.testing.assert_allclose(r.achieved_wrench, v, rtol=0, atol=1e-9)
        np.testing.assert_allclose(r.f, f_star, rtol=0, atol=1e-9)
        assert not r.saturated_low.any() and not r.saturated_high.any()


def test_hover_is_the_hover_thrust(vehicle, hover):
    """The hover wrench gives 1.158 N on every rotor (docs/vehicle.md §2), in one least-squares solve from hover."""
    r = make_allocator(vehicle).allocate(hover)
    np.testing.assert_allclose(r.f, hover_thrusts(vehicle), atol=1e-12)
    np.testing.assert_allclose(r.f, 1.158, atol=5e-4)
    assert r.iterations == 1 and r.exact


# ---- (3) axis priorities -------------------------------------------------------------------------------------------

def _relative_errors(r: AllocationResult, v: np.ndarray) -> np.ndarray:
    return np.abs(r.achieved_wrench - v) / np.maximum(np.abs(v), 1e-12)


def _attainable(vehicle, v: np.ndarray) -> bool:
    f = np.linalg.solve(effectiveness_matrix(vehicle), v)
    return bool(np.all(f >= vehicle.f_min) and np.all(f <= vehicle.f_max))


@pytest.mark.parametrize("torque_axis, torque", [(TX, 0.3), (TY, -0.3), (TX, -0.3), (TY, 0.3)])
def test_roll_pitch_torque_is_met_before_thrust(vehicle, torque_axis, torque):
    """GIVEN a roll (pitch) torque of 0.3 N m demanded with only 1 N of thrust: at that thrust the rotors cannot
    make the torque (f ≥ 0 binds), at hover thrust they can
    WHEN allocated
    THEN the torque is met (error < 5 %) and the thrust gives way (more thrust: F_z error > 1 N, upward)."""
    v = np.zeros(6)
    v[FZ] = -1.0
    v[torque_axis] = torque
    at_hover = hover_wrench(vehicle).copy()
    at_hover[torque_axis] = torque
    assert not _attainable(vehicle, v) and _attainable(vehicle, at_hover)
    r = make_allocator(vehicle).allocate(v)
    err = _relative_errors(r, v)
    assert err[torque_axis] < 0.05
    assert r.achieved_wrench[FZ] - v[FZ] < -1.0
    assert err[torque_axis] < 0.1 * err[FZ]


@pytest.mark.parametrize("axis, force", [(FX, 3.0), (FX, -3.0), (FY, -3.0), (FY, 3.0)])
def test_thrust_is_met_before_lateral_force(vehicle, axis, force):
    """GIVEN a 3 N lateral force at hover thrust, beyond the hover lateral authority of 1.19–2.38 N
    WHEN allocated
    THEN the thrust is met (error < 1 %), the lateral force gives way (error > 20 %)."""
    v = hover_wrench(vehicle).copy()
    v[axis] = force
    assert not _attainable(vehicle, v)
    r = make_allocator(vehicle).allocate(v)
    err = _relative_errors(r, v)
    assert err[FZ] < 0.01
    assert err[axis] > 0.2
    assert np.all(np.abs(r.achieved_wrench[[TX, TY]] - v[[TX, TY]]) < 1e-3)


@pytest.mark.parametrize("v", [
    [1.0, 0.0, None, 0.0, 0.0, 1.5],
    [0.0, 1.0, None, 0.0, 0.0, -1.5],
    [-0.8, -0.6, None, 0.0, 0.0, 1.4],
    [0.8, 0.5, None, 0.2, -0.2, 2.0],
])
def test_yaw_is_given_up_first(vehicle, v):
    """GIVEN an attainable lateral force / roll-pitch torque at hover thrust plus a yaw torque beyond the hover yaw
    authority (1.01 N m)
    WHEN allocated
    THEN every other axis is met (lateral error < 2.5 % of the demand, thrust and roll/pitch < 1 %) and the yaw
    torque absorbs the deficit (error > 40 %)."""
    v = np.array([(-vehicle.weight if x is None else x) for x in v])
    without_yaw = v.copy()
    without_yaw[TZ] = 0.0
    assert not _attainable(vehicle, v) and _attainable(vehicle, without_yaw)
    r = make_allocator(vehicle).allocate(v)
    e = np.abs(r.achieved_wrench - v)
    lateral = np.hypot(v[FX], v[FY])
    assert np.hypot(e[FX], e[FY]) < 0.025 * lateral
    assert e[FZ] < 0.01 * vehicle.weight
    assert np.all(e[[TX, TY]] < 0.01 * np.maximum(np.abs(v[[TX, TY]]), 0.1))
    assert e[TZ] > 0.4 * abs(v[TZ])


def test_priority_weights_scale_by_mass_and_inertia(vehicle):
    """W_v = priority / [m, m, m, I_xx, I_yy, I_zz]: residuals weighed as accelerations (module docstring)."""
    wv = priority_weights(vehicle.mass, vehicle.inertia)
    np.testing.assert_allclose(wv[:3] * vehicle.mass, [100.0, 100.0, 300.0])
    np.testing.assert_allclose(wv[3:] * np.asarray(vehicle.inertia), [1000.0, 1000.0, 1.0])
    assert wv[TX] > wv[FZ] > wv[FX] > wv[TZ] and wv[TY] > wv[FZ]
    with pytest.raises(ValueError, match="priority"):
        priority_weights(vehicle.mass, vehicle.inertia, (1, 1, 1, 1, 1, 0))


# ---- (4) optimality, checked independently -------------------------------------------------------------------------

def test_active_set_result_satisfies_kkt_and_matches_bvls(vehicle):
    """GIVEN 1,000 random demands (most unattainable)
    WHEN allocated by the active set (warm-started in sequence)
    THEN the KKT conditions of the QP hold at the result and it equals scipy's BVLS solution to 1e-9 N."""
    rng = np.random.default_rng(11)
    alloc = make_allocator(vehicle)
    for v in random_wrenches(vehicle, rng, 1000):
        r = alloc.allocate(v)
        assert r.exact and r.iterations <= 20
        assert_kkt(alloc, v, r.f)
        a, b = stacked(alloc, v)
        ref = lsq_linear(a, b, bounds=(alloc.lb, alloc.ub), method="bvls", tol=1e-15)
        np.testing.assert_allclose(r.f, ref.x, rtol=0, atol=1e-9)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    v=st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6),
    scale=st.lists(st.floats(0.0, 1.2), min_size=6, max_size=6),
    failed=st.lists(st.booleans(), min_size=6, max_size=6),
    gamma=st.sampled_from([1e2, 1e4, 1e6, 1e8]),
    prefer_previous=st.booleans(),
)
def test_kkt_holds_for_any_weights_health_and_demand(vehicle, v, scale, failed, gamma, prefer_previous):
    """Property: for any demand within ±(4 N, 4 N, 8 N, 0.8, 0.8, 2 N m) of hover, any per-rotor effectiveness
    scale in [0, 1.2], any set of failed rotors, γ from 1e2 to 1e8 and either choice of f_d, the active-set result
    is bounded, exact and satisfies the KKT conditions."""
    v = hover_wrench(vehicle) + np.asarray(v) * np.array([4.0, 4.0, 8.0, 0.8, 0.8, 2.0])
    alloc = make_allocator(vehicle, gamma=gamma, f_preferred="previous" if prefer_previous else None)
    alloc.set_rotor_health(scale=scale, failed=failed)
    for _ in range(2):  # the second call starts from the first one's working set
        f_d = alloc.f.copy() if prefer_previous else None
        r = alloc.allocate(v)
        assert r.exact
        assert_kkt(alloc, v, r.f, f_d=f_d)
    assert np.all(r.f[np.asarray(failed)] == 0.0)


def test_max_iter_cap_returns_a_bounded_inexact_answer(vehicle):
    """With max_iter = 1 a demand needing several working-set changes returns exact = False, within bounds."""
    v = hover_wrench(vehicle) + np.array([3.0, -3.0, 4.0, 0.5, -0.5, 1.5])
    r = make_allocator(vehicle, max_iter=1).allocate(v)
    assert not r.exact and r.iterations == 1
    assert np.all(r.f >= vehicle.f_min) and np.all(r.f <= vehicle.f_max)


def test_non_finite_demand_keeps_the_previous_thrusts(vehicle, hover):
    """A NaN demand is refused (exact = False, zero iterations); the thrusts stay the previous, bounded ones."""
    alloc = make_allocator(vehicle)
    before = alloc.allocate(hover).f
    v = hover.copy()
    v[TZ] = np.nan
    r = alloc.allocate(v)
    assert not r.exact and r.iterations == 0
    np.testing.assert_array_equal(r.f, before)


# ---- (5) failed rotors ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("rotor", range(6))
def test_failed_rotor_gives_a_valid_bounded_solution(vehicle, hover, rotor):
    """GIVEN rotor i failed (upper bound 0)
    WHEN hover and 200 random demands are allocated
    THEN every answer is bounded, exact, KKT-optimal, gives rotor i exactly 0 and agrees with OSQP; at hover the
    failed rotor is flagged saturated_high (the optimum wants its thrust), roll/pitch torque and thrust are still
    met and yaw, the lowest priority, takes the loss (five rotors cannot make an arbitrary 6-axis wrench)."""
    alloc = make_allocator(vehicle)
    alloc.fail_rotor(rotor)
    osqp_ = make_allocator(vehicle, backend="osqp")
    osqp_.fail_rotor(rotor)
    r = alloc.allocate(hover)
    assert r.exact and r.f[rotor] == 0.0
    assert r.saturated_high[rotor] and not r.saturated_low[rotor]
    e = np.abs(r.achieved_wrench - hover)
    assert e[FZ] < 1e-3 and np.all(e[[TX, TY]] < 1e-4)
    assert e[TZ] > 0.5 and e[TZ] == e.max()
    r2 = osqp_.allocate(hover)
    np.testing.assert_allclose(r2.f, r.f, atol=1e-6)
    np.testing.assert_array_equal(r2.saturated_high, r.saturated_high)

    rng = np.random.default_rng(100 + rotor)
    for v in random_wrenches(vehicle, rng, 200):
        r = alloc.allocate(v)
        assert r.exact and r.f[rotor] == 0.0
        assert_kkt(alloc, v, r.f)
        np.testing.assert_allclose(osqp_.allocate(v).f, r.f, rtol=0, atol=1e-6)


def test_effectiveness_multiplier_scales_the_achieved_wrench(vehicle):
    """A rotor at half effectiveness: an attainable demand is still reproduced exactly, that rotor working twice
    as hard as the healthy-vehicle solution would need; the achieved wrench uses the scaled M."""
    m = effectiveness_matrix(vehicle)
    scale = np.array([1.0, 0.5, 1.0, 1.0, 1.0, 1.0])
    alloc = make_allocator(vehicle)
    alloc.set_rotor_health(scale=scale)
    v = hover_wrench(vehicle) + np.array([0.2, -0.1, -0.5, 0.02, 0.01, -0.03])
    r = alloc.allocate(v)
    assert r.exact and not r.saturated_low.any() and not r.saturated_high.any()
    np.testing.assert_allclose(r.achieved_wrench, (m * scale) @ r.f, atol=1e-12)
    np.testing.assert_allclose(r.achieved_wrench, v, atol=1e-9)
    np.testing.assert_allclose(r.f[1] * 0.5, np.linalg.solve(m, v)[1], atol=1e-9)
    alloc.set_rotor_health()  # back to nominal
    np.testing.assert_allclose(alloc.allocate(v).f, np.linalg.solve(m, v), atol=1e-9)


# ---- the compiled core and the tick path ---------------------------------------------------------------------------

@numba.njit(cache=True)
def _compiled_loop(demands, m, f_d, lb, ub, wv, wu, gamma, f, wset, ws, max_iter, out_f):
    exact = True
    for k in range(demands.shape[0]):
        _, ok = wls_active_set(m, demands[k], f_d, lb, ub, wv, wu, gamma, f, wset, ws, max_iter)
        exact = exact and ok
        out_f[k] = f
    return exact


def test_core_is_callable_from_compiled_code(vehicle):
    """The numba core called from a compiled loop gives the same thrusts as the Python wrapper."""
    rng = np.random.default_rng(5)
    demands = random_wrenches(vehicle, rng, 300)
    loop_alloc = make_allocator(vehicle)
    out = np.empty((len(demands), 6))
    m, f_d, lb, ub, wv, wu, gamma, f, wset, ws, max_iter = loop_alloc.kernel_args()
    assert _compiled_loop(demands, m, f_d, lb, ub, wv, wu, gamma, f, wset, ws, max_iter, out)
    ref = make_allocator(vehicle)
    for k, v in enumerate(demands):
        np.testing.assert_array_equal(ref.allocate(v).f, out[k])
    assert make_workspace().A.shape == (12, 6)


def test_tick_path_imports_neither_osqp_nor_design_toolkits():
    """Importing the allocation package and allocating never loads osqp, scipy.optimize or python-control."""
    code = (
        "import sys\n"
        "from fahex_sitl.allocation import make_allocator\n"
        "from fahex_sitl.model.vehicle import default_vehicle\n"
        "from fahex_sitl.model.geometry import hover_wrench\n"
        "v = default_vehicle(); make_allocator(v).allocate(hover_wrench(v))\n"
        "bad = [m for m in ('osqp', 'scipy.optimize', 'control') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_bad_configuration_is_refused(vehicle):
    """Weights, bounds and backend names are validated once, with the offending parameter named."""
    with pytest.raises(ValueError, match="backend"):
        make_allocator(vehicle, backend="pinv")
    with pytest.raises(ValueError, match="wv"):
        make_allocator(vehicle, wv=[1, 1, 1, 1, 1, -1])
    with pytest.raises(ValueError, match="gamma"):
        make_allocator(vehicle, gamma=0.0)
    with pytest.raises(ValueError, match="f_min/f_max"):
        WlsAllocator(effectiveness_matrix(vehicle), 1.0, 0.5, wv=np.ones(6))
    with pytest.raises(ValueError, match="v"):
        make_allocator(vehicle).allocate(np.zeros(5))
