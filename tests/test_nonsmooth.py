"""The non-smooth local method of ``hinfstruct`` (design/nonsmooth.py): the H∞ descent and the stabilising descent.

Closed forms from tests/test_structured.py (a): static output feedback u = k y on ẋ = −a x + w + u, z = [x; ρu],
y = x; the closed-loop pole is −(a − k), and max(‖w→z1‖∞, ‖w→z2‖∞) = max(1, ρ|k|)/(a − k) has its kink optimum at
k* = −1/ρ, γ* = ρ / (1 + aρ).
"""

import numpy as np
import pytest

from fahex_sitl.design.lti import StateSpace
from fahex_sitl.design.nonsmooth import _RunStats, minimax_abscissa, minimax_hinf
from fahex_sitl.design.problem import _Problem, free_mask
from fahex_sitl.design.structured import SolverOptions, TunableGain, hinfstruct


def first_order_plant(a: float, rho: float) -> StateSpace:
    return StateSpace([[-a]], [[1.0, 1.0]], [[1.0], [0.0], [1.0]], [[0.0, 0.0], [0.0, rho], [0.0, 0.0]])


TWO_CHANNELS = [([0], [0]), ([0], [1])]


def test_hinf_descent_reaches_the_kink_optimum_monotonically():
    a, rho = 2.0, 0.3
    r = hinfstruct(first_order_plant(a, rho), TunableGain(1, 1), TWO_CHANNELS, n_starts=2, seed=1,
                   options=SolverOptions(method="nonsmooth"))
    # γ to the norm tolerance of the criterion (1e-10) and the stall test (rtol 1e-7 over 4 iterations): 1e-6
    assert r.gamma == pytest.approx(rho / (1 + a * rho), rel=1e-6)
    assert r.theta[0] == pytest.approx(-1.0 / rho, rel=1e-4)  # a kink: θ is found less sharply than γ
    h = np.array(r.history)
    assert h.size > 1 and np.all(np.diff(h) <= 0.0)  # only decreasing steps are accepted
    assert all(s.status in ("converged", "stationary") for s in r.starts), r.starts


def test_abscissa_descent_stabilises_and_stops_at_the_first_feasible_point():
    a = 1.0
    opts = SolverOptions(method="nonsmooth", min_decay=0.5)
    prob = _Problem(first_order_plant(a, 0.3), TunableGain(1, 1), TWO_CHANNELS, opts)
    start = prob.spectrum(np.array([3.0]))  # k = 3: closed-loop pole at +2
    assert start.alpha == pytest.approx(2.0) and not prob.feasible(start)
    stats = _RunStats()
    pt = minimax_abscissa(prob, start, np.inf, 50, stats)
    assert stats.status == "stabilised" and prob.feasible(pt)
    assert pt.alpha <= -0.5 and pt.theta[0] <= a - 0.5
    assert stats.history == sorted(stats.history, reverse=True)  # the abscissa decreases at every step
    # already feasible: nothing to do, the point comes back as it is
    again = _RunStats()
    assert minimax_abscissa(prob, pt, np.inf, 50, again) is pt and again.iterations == 0


def test_hinf_descent_stops_at_the_deadline_and_at_max_iter():
    prob = _Problem(first_order_plant(2.0, 0.3), TunableGain(1, 1), TWO_CHANNELS, SolverOptions(method="nonsmooth"))
    pt = prob.evaluate(np.array([0.5]))
    late = _RunStats()
    assert minimax_hinf(prob, pt, -np.inf, 50, late) is pt and late.status == "max_time"
    short = _RunStats()
    q = minimax_hinf(prob, pt, np.inf, 1, short)
    assert short.status == "max_iter" and short.iterations == 1 and q.f < pt.f


def test_free_mask_claims_the_nearest_eigenvalue_within_the_match_tolerance():
    lam = np.array([-1.0, -2.0 + 1e-3, -3.0])
    fixed = np.array([-2.0])
    # without a tolerance the fixed mode claims its nearest eigenvalue however far it moved (epigraph's use)
    assert free_mask(lam, fixed).tolist() == [True, False, True]
    # with one, an eigenvalue 1e-3 away is no longer the fixed mode (the non-smooth method's use)
    assert free_mask(lam, fixed, match_tol=1e-6).tolist() == [True, True, True]
    assert free_mask(lam, fixed, match_tol=1e-2).tolist() == [True, False, True]
    # two equal fixed modes claim two eigenvalues, not the same one twice
    assert free_mask(np.array([-2.0, -2.0, -5.0]), np.array([-2.0, -2.0])).tolist() == [False, False, True]
