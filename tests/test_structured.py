"""Structured H∞ synthesis (`fahex_sitl.design.structured`), the hinfstruct/systune counterpart.

Checks, each fast:
(a) a textbook problem whose optimum is known in closed form, smooth and non-smooth (two tied
    channels), reached to 1e-4;
(b) the result is never worse than the starting point, for several seeds, and each run is monotone;
(c) a fixed-order controller on a small MIMO plant reaches the γ of the full-order (Riccati) controller
    evaluated on the same max-of-channels criterion (paper Eq. (12));
(d) the same seed gives the same result;
plus the structures' parametrisations (Jacobians, PID and transfer-function forms), the decay-rate
constraint with a fixed mode, and the thrust loop of the paper (Sect. 3.2) against its full-order design.
"""

from __future__ import annotations

import numpy as np
import pytest

from fahex_sitl.design.fullorder import hinfsyn_full
from fahex_sitl.design.lti import StateSpace, from_control, lft_lower, ss_from_tf
from fahex_sitl.design.structured import (
    BlockDiagonal,
    SolverOptions,
    TunableGain,
    TunablePID,
    TunableSS,
    TunableTF,
    evaluate,
    fixed_modes,
    hinfstruct,
)


# ------------------------------------------------------------------------------------ plants
def first_order_plant(a: float, rho: float) -> StateSpace:
    """ẋ = −a x + w + u,  z = [x; ρ u],  y = x  (inputs [w, u], outputs [z1, z2, y])."""
    return StateSpace([[-a]], [[1.0, 1.0]], [[1.0], [0.0], [1.0]], [[0.0, 0.0], [0.0, rho], [0.0, 0.0]])


def weighted_plant(m: float, Ms: float, wb: float, eps: float, Wu: float, Wd: float, Wn: float):
    """P(s) of the paper's Eq. (11) for a double integrator 1/(m s²) (the thrust loop, Sect. 3.2).

    States [p, v, x_e]; inputs [r, d, n, u]; outputs [z1, z2, r − y − Wn n, ẏ];
    W_e(s) = (s/Ms + wb)/(s + wb eps) = 1/Ms + (wb − wb eps/Ms)/(s + wb eps).
    """
    ae, ce, de = wb * eps, wb - wb * eps / Ms, 1.0 / Ms
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [-1.0, 0.0, -ae]])
    B = np.array([[0.0, 0.0, 0.0, 0.0], [0.0, Wd / m, 0.0, 1.0 / m], [1.0, 0.0, -Wn, 0.0]])
    C = np.array([[-de, 0.0, ce], [0.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    D = np.array([[de, 0.0, -de * Wn, 0.0], [0.0, 0.0, 0.0, Wu], [1.0, 0.0, -Wn, 0.0], [0.0, 0.0, 0.0, 0.0]])
    channels = [([0], [0]), ([1], [0]), ([2], [0]), ([0], [1])]  # r→z1, d→z1, n→z1, r→z2 (Eq. 12)
    return StateSpace(A, B, C, D), channels


def thrust_plant():
    """Table 2, thrust: W_e = (s/1.7 + 0.3π)/(s + 0.00015π), W_u = 2/25, W_d = 1, W_n = 0.5, m = 0.6656."""
    return weighted_plant(0.6656, 1.7, 0.3 * np.pi, 0.0005, 2 / 25, 1.0, 0.5)


def mimo_plant():
    """2×2 plant G = [[1/(s+1), 0.5/(s+2)], [0.2/(s+1), 1/(s+3)]] in a mixed-sensitivity setup.

    Inputs [r (2), u (2)], outputs [z1 = W_e (r − y) (2), z2 = W_u u (2), e = r − y (2)],
    W_e = (s/2 + 1)/(s + 0.05), W_u = 0.2; channels r→z1 and r→z2.
    """
    import control

    G = control.tf([[[1.0], [0.5]], [[0.2], [1.0]]], [[[1, 1], [1, 2]], [[1, 1], [1, 3]]])
    Gs = from_control(control.minreal(control.ss(G), verbose=False))
    n = Gs.nx
    Ms, wb, eps, Wu = 2.0, 1.0, 0.05, 0.2
    ae, ce, de = wb * eps, wb - wb * eps / Ms, 1 / Ms
    A = np.zeros((n + 2, n + 2))
    A[:n, :n] = Gs.A
    A[n:, :n] = -Gs.C
    A[n:, n:] = -ae * np.eye(2)
    B = np.zeros((n + 2, 4))
    B[:n, 2:] = Gs.B
    B[n:, :2] = np.eye(2)
    C = np.zeros((6, n + 2))
    D = np.zeros((6, 4))
    C[:2, :n] = -de * Gs.C
    C[:2, n:] = ce * np.eye(2)
    D[:2, :2] = de * np.eye(2)
    D[2:4, 2:] = Wu * np.eye(2)
    C[4:, :n] = -Gs.C
    D[4:, :2] = np.eye(2)
    return StateSpace(A, B, C, D), [([0, 1], [0, 1]), ([0, 1], [2, 3])]


# ------------------------------------------------------------------------ (a) closed forms
# Static output feedback u = k y on ẋ = −a x + w + u, z = [x; ρu], y = x.  The closed loop is
# ẋ = −(a − k) x + w, so with c = a − k > 0 (stability):
#   T_{w→z}(s) = [1; ρk] / (s + c), whose σ̄ peaks at ω = 0:  ‖T‖∞ = √(1 + ρ²k²) / (a − k).
# Single channel w→[z1; z2]: d/dk of √(1 + ρ²k²)/(a − k) = 0  ⇔  ρ²k(a − k) + (1 + ρ²k²) = 0
#   ⇔  k* = −1/(aρ²),  γ* = √(1 + 1/(a²ρ²)) / (a + 1/(aρ²)) = ρ / √(1 + a²ρ²)   (smooth optimum).
# Two channels, max(‖w→z1‖∞, ‖w→z2‖∞) = max(1, ρ|k|)/(a − k): for k < 0 the first term falls and
# the second rises with |k|, so the optimum is where they tie, ρ|k| = 1:
#   k* = −1/ρ,  γ* = 1/(a + 1/ρ) = ρ / (1 + aρ)                                  (non-smooth optimum).
@pytest.mark.parametrize("a, rho", [(1.0, 0.5), (2.0, 0.3), (0.5, 2.0)])
def test_static_gain_first_order_closed_form(a: float, rho: float) -> None:
    P = first_order_plant(a, rho)
    r = hinfstruct(P, TunableGain(1, 1), [([0], [0, 1])], n_starts=2, seed=1)
    assert r.gamma == pytest.approx(rho / np.sqrt(1 + a**2 * rho**2), rel=1e-6)
    assert r.theta[0] == pytest.approx(-1.0 / (a * rho**2), rel=1e-4)

    r2 = hinfstruct(P, TunableGain(1, 1), [([0], [0]), ([0], [1])], n_starts=2, seed=1)
    assert r2.gamma == pytest.approx(rho / (1 + a * rho), rel=1e-6)
    assert r2.theta[0] == pytest.approx(-1.0 / rho, rel=1e-4)
    # at the kink both channels are active
    np.testing.assert_allclose(r2.channel_norms, [r2.gamma, r2.gamma], rtol=1e-5)


# ------------------------------------------------------------------- (b) never worse than start
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_never_worse_than_start(seed: int) -> None:
    P, ch = thrust_plant()
    st = TunableSS(1, 2, 1)
    # a stabilising hand-tuned start (PD-like: K(s) = -(1 + 8/(s+1)) on the error, -2 on the velocity)
    th0 = st.theta_from(StateSpace([[-1.0]], [[1.0, 0.0]], [[8.0]], [[1.0, -2.0]]))
    gamma0, _, _ = evaluate(P, st.to_statespace(th0), ch)
    assert np.isfinite(gamma0)
    r = hinfstruct(P, st, ch, n_starts=2, seed=seed, theta0=th0, options=SolverOptions(max_iter=40))
    assert r.starts[0].gamma0 == pytest.approx(gamma0, rel=1e-9)
    assert r.gamma <= gamma0 * (1 + 1e-9)
    for rec in r.starts:
        if np.isfinite(rec.gamma0):
            assert rec.gamma <= rec.gamma0 * (1 + 1e-9)
    h = np.array(r.history)
    assert np.all(np.diff(h) <= 1e-9 * h[:-1])  # monotone
    # the reported norms are those of an independent closed-loop evaluation
    g, norms, _ = evaluate(P, r.K, ch)
    assert g == pytest.approx(r.gamma, rel=1e-7)
    np.testing.assert_allclose(norms, r.channel_norms, rtol=1e-7)


# ------------------------------------------------------------------ (c) reduced vs full order
def test_fixed_order_mimo_close_to_full_order() -> None:
    P, ch = mimo_plant()
    full = hinfsyn_full(P, 2, 2, channels=ch)
    assert full.K.nx == P.nx == 5  # 3 plant states (minimal) + 2 weights
    r = hinfstruct(P, TunableSS(2, 2, 2), ch, n_starts=3, seed=3)
    assert r.success and r.K.nx == 2
    # the order-2 controller, tuned on the max-of-channels criterion, is at least as good as the
    # order-5 Riccati controller measured on that criterion (it minimises the joint norm instead)
    assert r.gamma <= full.max_channel * 1.01, (r.gamma, full.max_channel)
    assert r.gamma >= 0.9 * full.max_channel  # and not suspiciously better
    assert full.max_channel <= full.gamma * (1 + 1e-9)


def test_thrust_loop_order_one_matches_full_order() -> None:
    """Paper Sect. 3.2: an order-1 thrust controller reaches (here: beats) the order-3 full-order γ."""
    P, ch = thrust_plant()
    full = hinfsyn_full(P, 2, 1, channels=ch)
    assert full.regularisation != "none"  # D21 is rank deficient (noise-free velocity)
    r = hinfstruct(P, TunableSS(1, 2, 1), ch, n_starts=3, seed=0)
    assert r.gamma <= full.max_channel
    assert r.gamma == pytest.approx(0.6731, abs=0.03)  # best of the local minima we found (0.673 / 0.694)
    assert lft_lower(P, r.K, 2, 1).is_stable()


# ---------------------------------------------------------------------------- (d) reproducible
def test_same_seed_same_result() -> None:
    P, ch = thrust_plant()
    opts = SolverOptions(max_iter=60)
    r1 = hinfstruct(P, TunableSS(1, 2, 1), ch, n_starts=2, seed=7, options=opts)
    r2 = hinfstruct(P, TunableSS(1, 2, 1), ch, n_starts=2, seed=np.random.default_rng(7), options=opts)
    assert r1.gamma == r2.gamma
    np.testing.assert_array_equal(r1.theta, r2.theta)
    assert [s.iterations for s in r1.starts] == [s.iterations for s in r2.starts]


# ------------------------------------------------------------------------------ structures
@pytest.mark.parametrize(
    "structure",
    [TunableSS(2, 3, 2), TunableSS(3, 1, 1, form="full"), TunableSS(2, 2, 2, form="diag", strictly_proper=True),
     TunableGain(2, 3), TunablePID(0.02), TunablePID(0.1, "PD"), TunableTF(3), TunableTF(2, integrator=True),
     BlockDiagonal([TunableSS(2, 4, 2), TunableTF(1)])],
    ids=repr,
)
def test_structure_jacobian_and_roundtrip(structure) -> None:
    rng = np.random.default_rng(0)
    th = structure.random_theta(rng)
    J = structure.jacobian(th)
    n, ny, nu = structure.order, structure.ny, structure.nu
    assert J.shape == (structure.n_params, n + nu, n + ny)
    for j in range(structure.n_params):
        e = np.zeros(structure.n_params)
        e[j] = 1e-6
        fd = (structure.ktilde(th + e) - structure.ktilde(th - e)) / 2e-6
        np.testing.assert_allclose(fd, J[j], atol=1e-8)
    K = structure.to_statespace(th)
    assert (K.nx, K.nu, K.ny) == (n, ny, nu)
    if hasattr(structure, "theta_from"):
        np.testing.assert_allclose(structure.theta_from(K), th, atol=1e-9)


def test_pid_and_tf_transfer_functions() -> None:
    w = np.array([0.1, 1.0, 10.0])
    s = 1j * w
    Kp, Ki, Kd, Tf = 2.0, 0.5, 0.3, 0.05
    K = TunablePID(Tf).to_statespace([Kp, Ki, Kd])
    np.testing.assert_allclose(K.freqresp(w)[:, 0, 0], Kp + Ki / s + Kd * s / (Tf * s + 1), rtol=1e-12)
    # TunableTF(2): K = d + (c1 s + c0)/(s² + a1 s + a0), theta = (a1, a0, c1, c0, d)
    a1, a0, c1, c0, d = 3.0, 2.0, 1.0, -4.0, 0.7
    K = TunableTF(2).to_statespace([a1, a0, c1, c0, d])
    np.testing.assert_allclose(K.freqresp(w)[:, 0, 0], d + (c1 * s + c0) / (s**2 + a1 * s + a0), rtol=1e-12)
    # ss_from_tf agrees
    G = ss_from_tf([d, c1 + d * a1, c0 + d * a0], [1.0, a1, a0])
    np.testing.assert_allclose(G.freqresp(w), K.freqresp(w), rtol=1e-12)


def test_pid_on_double_integrator() -> None:
    """A PD controller stabilises 1/s² and drives the weighted disturbance response down."""
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0, 0.0], [1.0, 1.0]])  # inputs [d, u]
    C = np.array([[1.0, 0.0], [0.0, 0.0], [1.0, 0.0]])  # outputs [z1 = x, z2 = 0.1 u, y = x]
    D = np.array([[0.0, 0.0], [0.0, 0.1], [0.0, 0.0]])
    P = StateSpace(A, B, C, D)
    r = hinfstruct(P, TunablePID(0.01, "PD"), [([0], [0, 1])], n_starts=2, seed=0)
    assert r.success and np.isfinite(r.gamma)
    assert lft_lower(P, r.K, 1, 1).is_stable()
    assert r.gamma < 0.2


def test_min_decay_constraint_excludes_fixed_modes() -> None:
    P, ch = thrust_plant()
    fm = fixed_modes(P, 2, 1)
    assert fm.size == 1 and fm[0].real == pytest.approx(-0.00015 * np.pi)  # the W_e pole
    # 4 starts: from 2, whether one ends feasible depends on rounding (with one BLAS thread neither does)
    r = hinfstruct(P, TunableSS(1, 2, 1), ch, n_starts=4, seed=0, options=SolverOptions(min_decay=2.0, max_iter=80))
    assert r.success
    poles = lft_lower(P, r.K, 2, 1).poles()
    free = poles[np.abs(poles - fm[0]) > 1e-6]
    assert np.max(free.real) <= -2.0 + 1e-9
    assert r.spectral_abscissa == pytest.approx(fm[0].real)  # only the fixed mode is slower


def test_progress_callback_and_time_budget() -> None:
    P, ch = thrust_plant()
    seen = []
    r = hinfstruct(P, TunableSS(1, 2, 1), ch, n_starts=3, seed=0, callback=seen.append,
                   options=SolverOptions(max_time=0.05))
    assert 1 <= r.n_starts <= 3 and len(seen) == r.n_starts
    assert [s.index for s in seen] == list(range(r.n_starts))
    # the budget is checked between starts: a start after the first begins only while time is left, i.e. the
    # starts before it took less than the budget (behaviour, not the machine's speed)
    for i in range(1, r.n_starts):
        assert sum(x.seconds for x in seen[:i]) < 0.05
