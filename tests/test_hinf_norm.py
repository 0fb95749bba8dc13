"""H∞ norm (paper Eq. (10)) against two independent references.

GIVEN ~50 seeded random stable systems (SISO and MIMO, D = 0 and D ≠ 0, lightly damped modes with
ζ ~ 1e-3, peaks barely above σ̄(D) and peaks at infinite frequency)
WHEN  `hinf_norm` computes ‖G‖∞ by the Hamiltonian level-set iteration
THEN  it agrees to 1e-6 relative with
      (a) a dense frequency sweep (log grid plus the pole frequencies) refined locally by
          scipy's bounded Brent search around every grid maximum, and
      (b) SLICOT AB13DD (python-control `linfnorm`, the routine MATLAB's `norm(sys, inf)` also uses).
AB13DD has been seen to under-report narrow peaks; where AB13DD and the sweep disagree the sweep
decides (it is a certified lower bound: every value it reports is attained), and the assertion
message says which case it is.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from fahex_sitl.design.hinfnorm import channel_norms, hinf_norm, sigma_max
from fahex_sitl.design.lti import StateSpace, from_control, lft_lower, ss_from_tf, ss_gain, to_control

RTOL = 1e-6


# ----------------------------------------------------------------------------------- references
def sweep_norm(sys: StateSpace) -> tuple[float, float]:
    """Dense sweep + local refinement: max over the grid, then Brent on log ω around each local max."""
    lam = sys.poles()
    wp = np.abs(lam)
    wi = np.abs(lam.imag)
    lo = max(1e-5, 1e-3 * float(np.min(wp[wp > 0]))) if np.any(wp > 0) else 1e-5
    hi = 1e3 * max(1.0, float(np.max(wp)))
    grid = np.unique(np.concatenate([[0.0], np.geomspace(lo, hi, 6000), wp, wi[wi > 0],
                                     wi[wi > 0] * (1 + 1e-3), wi[wi > 0] * (1 - 1e-3)]))
    s = sigma_max(sys, grid)
    best_g, best_w = float(np.max(np.linalg.svd(sys.D, compute_uv=False), initial=0.0)), np.inf
    # every local maximum of the grid is refined (there may be several near-equal peaks)
    idx = [j for j in range(grid.size) if (j == 0 or s[j] >= s[j - 1]) and (j == grid.size - 1 or s[j] >= s[j + 1])]
    for j in idx:
        if s[j] > best_g:
            best_g, best_w = float(s[j]), float(grid[j])
        if s[j] < 0.5 * np.max(s):
            continue
        a = grid[max(j - 1, 0)]
        b = grid[min(j + 1, grid.size - 1)]
        if a <= 0.0:
            a = b * 1e-6
        res = minimize_scalar(lambda x: -sigma_max(sys, [np.exp(x)])[0], bounds=(np.log(a), np.log(b)),
                              method="bounded", options={"xatol": 1e-13, "maxiter": 500})
        if -res.fun > best_g:
            best_g, best_w = float(-res.fun), float(np.exp(res.x))
    return best_g, best_w


def ab13dd_norm(sys: StateSpace) -> float:
    import control

    g, _ = control.linfnorm(to_control(sys), tol=1e-10)
    return float(g)


# ---------------------------------------------------------------------------------- test systems
def random_stable(rng: np.random.Generator, kind: str) -> StateSpace:
    """Random stable system built from modes (then a random similarity transform)."""
    n_pairs = int(rng.integers(0, 4))
    n_real = int(rng.integers(0 if n_pairs else 1, 3))
    blocks = []
    for _ in range(n_pairs):
        wn = 10 ** rng.uniform(-1, 2)
        zeta = 10 ** rng.uniform(-3.3, -2.7) if kind == "light" else rng.uniform(0.05, 0.9)
        s, w = -zeta * wn, wn * np.sqrt(1 - zeta**2)
        blocks.append(np.array([[s, w], [-w, s]]))
    for _ in range(n_real):
        blocks.append(np.array([[-(10 ** rng.uniform(-1.5, 1.5))]]))
    n = sum(b.shape[0] for b in blocks)
    Am = np.zeros((n, n))
    k = 0
    for b in blocks:
        Am[k : k + b.shape[0], k : k + b.shape[0]] = b
        k += b.shape[0]
    T = np.eye(n) + 0.5 * rng.standard_normal((n, n)) / np.sqrt(n)
    A = T @ Am @ np.linalg.inv(T)
    m = int(rng.integers(1, 4))
    p = int(rng.integers(1, 4))
    B = rng.standard_normal((n, m))
    C = rng.standard_normal((p, n))
    if kind == "near_D":
        # the dynamic part is small: the peak is barely above sigma_max(D) (ill-conditioned Hamiltonian)
        D = 10.0 * rng.standard_normal((p, m))
        C = 1e-3 * C
    elif kind in ("D", "light_D"):
        D = rng.standard_normal((p, m))
    else:
        D = np.zeros((p, m))
    return StateSpace(A, B, C, D)


KINDS = ["plain"] * 14 + ["D"] * 10 + ["light"] * 12 + ["light_D"] * 6 + ["near_D"] * 8


@pytest.fixture(scope="module")
def systems() -> list[tuple[str, StateSpace]]:
    rng = np.random.default_rng(20240611)
    return [(k, random_stable(rng, k)) for k in KINDS]


def test_random_systems_agree_with_sweep_and_ab13dd(systems: list[tuple[str, StateSpace]]) -> None:
    disagreements = []
    for i, (kind, sys) in enumerate(systems):
        g, w = hinf_norm(sys)
        gs, ws = sweep_norm(sys)
        ga = ab13dd_norm(sys)
        # the reported peak is attained (the returned gamma is a value of sigma_max, not a bound)
        sv_at_peak = sigma_max(sys, [w])[0] if np.isfinite(w) else np.linalg.norm(sys.D, 2)
        assert sv_at_peak == pytest.approx(g, rel=1e-9), f"system {i} ({kind}): gamma not attained at omega_peak"
        ab_ok = abs(ga - gs) <= RTOL * gs
        case = "AB13DD and sweep agree" if ab_ok else (
            f"AB13DD ({ga:.12g}) disagrees with the sweep ({gs:.12g}): the sweep decides")
        if not ab_ok:
            disagreements.append(i)
        assert g == pytest.approx(gs, rel=RTOL), (
            f"system {i} ({kind}, nx={sys.nx}): hinf_norm {g:.12g} at {w:.6g} rad/s vs sweep {gs:.12g} at "
            f"{ws:.6g} rad/s; {case}")
        if ab_ok:
            assert g == pytest.approx(ga, rel=RTOL), f"system {i} ({kind}): vs AB13DD; {case}"
    # the references themselves are sane: AB13DD agrees with the sweep on most systems
    assert len(disagreements) <= len(systems) // 5, f"AB13DD disagrees with the sweep on systems {disagreements}"


def test_lightly_damped_second_order_closed_form() -> None:
    """G = ωn²/(s² + 2ζωn s + ωn²): ‖G‖∞ = 1/(2ζ√(1−ζ²)) at ω = ωn√(1−2ζ²) (textbook resonance)."""
    for zeta, wn in [(1e-3, 10.0), (1e-4, 0.3), (0.05, 100.0)]:
        G = ss_from_tf([wn**2], [1.0, 2 * zeta * wn, wn**2])
        g, w = hinf_norm(G)
        assert g == pytest.approx(1 / (2 * zeta * np.sqrt(1 - zeta**2)), rel=1e-9)
        assert w == pytest.approx(wn * np.sqrt(1 - 2 * zeta**2), rel=1e-5)


def test_peak_at_infinity_and_static_gain() -> None:
    # G = 2 + 1/(s+1) - its sup is at omega = 0 (3); G = 2 - 1/(s+1) has sup 2 at infinity
    g, w = hinf_norm(ss_from_tf([2.0, 3.0], [1.0, 1.0]))
    assert g == pytest.approx(3.0, rel=1e-12) and w == 0.0
    g, w = hinf_norm(ss_from_tf([2.0, 1.0], [1.0, 1.0]))
    assert g == pytest.approx(2.0, rel=1e-12) and np.isinf(w)
    g, _ = hinf_norm(ss_gain([[3.0, 4.0]]))
    assert g == pytest.approx(5.0)


def test_unstable_is_infinite() -> None:
    g, w = hinf_norm(ss_from_tf([1.0], [1.0, -1.0]))
    assert np.isinf(g) and np.isnan(w)
    g, _ = hinf_norm(ss_from_tf([1.0], [1.0, 0.0, 1.0]))  # poles on the imaginary axis
    assert np.isinf(g)


def test_slow_weight_pole_of_the_paper() -> None:
    """W_e(s) = (s/1.7 + 0.3π)/(s + 0.00015π) of Table 2: ‖W_e‖∞ = W_e(0) = 2000 (pole at 4.7e-4 rad/s)."""
    We = ss_from_tf([1 / 1.7, 0.3 * np.pi], [1.0, 0.00015 * np.pi])
    g, w = hinf_norm(We)
    assert g == pytest.approx(2000.0, rel=1e-12)
    assert w == 0.0


def test_channel_norms_match_subsystems(systems: list[tuple[str, StateSpace]]) -> None:
    for _, sys in systems[:20]:
        chans = [([0], [0]), (list(range(sys.nu)), list(range(sys.ny)))]
        norms, w = channel_norms(sys, chans)
        for (ins, outs), nrm in zip(chans, norms):
            g, _ = hinf_norm(sys.subsystem(ins, outs))
            assert nrm == pytest.approx(g, rel=1e-9)


def test_lft_lower_and_interop() -> None:
    """Fl(P, K) against python-control's feedback on a plant with D22 ≠ 0."""
    import control

    G = control.tf([1.0, 2.0], [1.0, 3.0, 2.0]) + 0.5  # D22 = 0.5
    K = control.tf([2.0, 1.0], [1.0, 5.0])  # Dk = 2: I - D22 Dk = 0 would be ill-posed at Dk = 2
    K = 0.3 * K
    # P = [[0, 1], [1, G]]: w -> z through y = w + G u, u = K y  =>  z = u, T = K / (1 - G K)
    Gs = from_control(G)
    P = StateSpace(
        Gs.A,
        np.hstack([np.zeros((Gs.nx, 1)), Gs.B]),
        np.vstack([np.zeros((1, Gs.nx)), Gs.C]),
        np.array([[0.0, 1.0], [1.0, Gs.D[0, 0]]]),
    )
    T = lft_lower(P, from_control(K), 1, 1)
    ref = control.minreal(K / (1 - G * K), verbose=False)
    w = np.array([0.0, 0.1, 1.0, 10.0, 100.0])
    np.testing.assert_allclose(T.freqresp(w)[:, 0, 0], from_control(ref).freqresp(w)[:, 0, 0], rtol=1e-10)
    with pytest.raises(ValueError, match="ill-posed"):
        lft_lower(P, ss_gain([[2.0]]), 1, 1)


def test_peak_just_above_sigma_D_regression() -> None:
    """A closed loop met while tuning the thrust loop: r→z2 = W_u K S with a large D_K.

    Its peak (13.9566 at 22.9 rad/s) stands above σ̄(D) = 12.878, but the first lower bound (a pole
    frequency) lands within 1e-10 of σ̄(D).  There R = γ²I − DᵀD is nearly singular and the plain
    Hamiltonian loses its imaginary eigenvalues (Re λ ≈ 7e-5 at |λ| ≈ 17), which once made the
    iteration stop at 12.878.  Near σ̄(D) the extended pencil (QZ) is used instead.
    """
    m, Ms, wb, eps, Wu, Wd, Wn = 0.6656, 1.7, 0.3 * np.pi, 0.0005, 2 / 25, 1.0, 0.5
    ae, ce, de = wb * eps, wb - wb * eps / Ms, 1 / Ms
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [-1.0, 0.0, -ae]])
    B = np.array([[0.0, 0.0, 0.0, 0.0], [0.0, Wd / m, 0.0, 1.0 / m], [1.0, 0.0, -Wn, 0.0]])
    C = np.array([[-de, 0.0, ce], [0.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    D = np.array([[de, 0.0, -de * Wn, 0.0], [0.0, 0.0, 0.0, Wu], [1.0, 0.0, -Wn, 0.0], [0.0, 0.0, 0.0, 0.0]])
    K = StateSpace([[-77.41010865]], [[-297.89299097, -0.38409108]], [[1.50618286]],
                   [[160.97834773, -10.58545436]])
    T = lft_lower(StateSpace(A, B, C, D), K, 2, 1).subsystem([0], [1])
    g, w = hinf_norm(T)
    gs, ws = sweep_norm(T)
    assert np.linalg.norm(T.D, 2) == pytest.approx(12.8782678, rel=1e-8)
    assert g == pytest.approx(gs, rel=1e-9)
    assert g == pytest.approx(13.9565962, rel=1e-7)
    assert w == pytest.approx(22.946, rel=1e-3)


def test_one_frequency_response_on_the_axis_and_off_it() -> None:
    """``freqresp`` (jω), ``response`` (any complex s) and the evaluator of the level-set iteration are one
    computation: the same numbers, D at infinite frequency, and no warning from j·∞."""
    import warnings

    from fahex_sitl.design.hinfnorm import _FreqEval
    from fahex_sitl.design.lti import freqresp, response

    G = StateSpace([[-1.0, 2.0], [0.0, -3.0]], [[1.0, 0.0], [0.5, 1.0]], [[1.0, 1.0]], [[0.25, -0.5]])
    w = np.array([0.0, 0.3, 7.0, np.inf])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        h = freqresp(G.A, G.B, G.C, G.D, w)
        ev = _FreqEval(G.A, G.B, G.C, G.D)
        ev.modal = False  # the solve path (the modal one is the residue sum)
        hs = ev.resp(w)
    np.testing.assert_array_equal(h, hs)
    np.testing.assert_array_equal(h[:3], response(G.A, G.B, G.C, G.D, 1j * w[:3]))
    np.testing.assert_array_equal(h[3], G.D)
    # off the axis, against the transfer function C (sI − A)⁻¹ B + D written out (rounding only: 1e-13)
    s = np.array([-0.5 + 2j, 1.0 - 1j])
    ref = np.array([G.C @ np.linalg.inv(si * np.eye(2) - G.A) @ G.B + G.D for si in s])
    np.testing.assert_allclose(response(G.A, G.B, G.C, G.D, s), ref, rtol=1e-13)
