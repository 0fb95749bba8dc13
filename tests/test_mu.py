"""μ bounds on textbook cases with known μ, the LFT against direct rebuilds, and sampled draws vs the upper bound.

Known values: complex full block μ = σ̄(M); repeated complex scalar μ = ρ(M); independent complex scalars on a
rank-one M = a b*: μ = Σ|a_i b̄_i|; real scalars on rank-one M: μ = min_x Σ|Re z_i + x Im z_i|, z_i = a_i b̄_i
(Young 1994 / Chen, Fan & Nett 1994; LP duality of max ρ_R(QM)).
"""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from fahex_sitl.robust.mu import Block, mu_bounds

RNG = np.random.default_rng(3)


def _cplx(n, rng=RNG):
    return rng.standard_normal((n, n)) + 1j * rng.standard_normal((n, n))


def test_full_complex_block_is_sigma_max():
    M = _cplx(4)
    up, lo, _ = mu_bounds(M, [Block("full", 4)])
    s = np.linalg.norm(M, 2)
    assert up == pytest.approx(s, rel=1e-6) and lo == pytest.approx(s, rel=1e-6)


def test_repeated_complex_scalar_is_spectral_radius():
    M = _cplx(4)
    up, lo, _ = mu_bounds(M, [Block("complex", 4)])
    rho = np.max(np.abs(np.linalg.eigvals(M)))
    assert up == pytest.approx(rho, rel=1e-5) and lo == pytest.approx(rho, rel=1e-5)


def test_rank_one_complex_scalars():
    a, b = RNG.standard_normal(5) + 1j * RNG.standard_normal(5), RNG.standard_normal(5) + 1j * RNG.standard_normal(5)
    up, lo, _ = mu_bounds(np.outer(a, b.conj()), [Block("complex")] * 5)
    ref = np.sum(np.abs(a * b.conj()))
    assert up == pytest.approx(ref, rel=1e-5) and lo == pytest.approx(ref, rel=1e-5)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rank_one_real_closed_form(seed):
    rng = np.random.default_rng(seed)
    a, b = rng.standard_normal(5) + 1j * rng.standard_normal(5), rng.standard_normal(5) + 1j * rng.standard_normal(5)
    z = a * b.conj()
    ref = min(np.sum(np.abs(z.real + x * z.imag)) for x in -z.real / z.imag)
    up, lo, delta = mu_bounds(np.outer(a, b.conj()), [Block("real")] * 5)
    assert up == pytest.approx(ref, rel=1e-4) and lo == pytest.approx(ref, rel=1e-4)
    # the lower bound comes with a real diagonal Δ of size 1/μ that makes I − MΔ singular
    assert np.allclose(np.diag(delta).imag, 0) and np.max(np.abs(delta)) == pytest.approx(1 / lo, rel=1e-6)
    assert np.linalg.svd(np.eye(5) - np.outer(a, b.conj()) @ delta, compute_uv=False)[-1] < 1e-6


def test_real_scalar_facing_complex_number_has_mu_zero():
    up, lo, _ = mu_bounds(np.array([[1.0 + 1.0j]]), [Block("real")])
    assert up < 1e-6 and lo == 0.0


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 10_000))
def test_lower_never_exceeds_upper(seed):
    rng = np.random.default_rng(seed)
    M = _cplx(5, rng)
    for blocks in ([Block("real", 2), Block("real"), Block("complex"), Block("full")],
                   [Block("real")] * 5, [Block("complex", 2), Block("full", 3)]):
        up, lo, _ = mu_bounds(M, blocks, starts=2, rng=rng)
        assert 0.0 <= lo <= up * (1 + 1e-9)
        assert up <= np.linalg.norm(M, 2) * (1 + 1e-6)


@pytest.fixture(scope="module")
def cascade():
    from fahex_sitl.control.artifact import load_cascade
    from fahex_sitl.model.vehicle import default_vehicle
    from fahex_sitl.robust.lft import cascade_lft

    v = default_vehicle()
    arts = load_cascade(vehicle_hash=v.hash(), dt=0.002)
    return v, arts, cascade_lft(v, arts)


def test_cascade_lft_equals_direct_rebuild(cascade):
    from fahex_sitl.robust.lft import cascade_system

    v, arts, unc = cascade
    rng = np.random.default_rng(7)
    for _ in range(5):
        d = rng.uniform(-1, 1, 10) * rng.choice([1.0, 3.0])
        val = unc.values(d)
        direct = cascade_system(v, arts, time_constants=[val[f"tau{i}"] for i in range(1, 7)],
                                mass_scale=val["m"] / v.mass,
                                inertia_scale=np.array([val["Ixx"], val["Iyy"], val["Izz"]]) / np.asarray(v.inertia))
        lft = unc.close(d)
        for x, y in ((lft.A, direct.A), (lft.B, direct.B), (lft.C, direct.C), (lft.D, direct.D)):
            assert np.allclose(x, y, rtol=1e-10, atol=1e-9)


def test_thrust_lft_equals_direct_rebuild_and_design_norm():
    from fahex_sitl.control.artifact import load_cascade
    from fahex_sitl.design.hinfnorm import hinf_norm
    from fahex_sitl.model.vehicle import default_vehicle
    from fahex_sitl.robust.lft import thrust_lft, thrust_system

    v = default_vehicle()
    arts = load_cascade(vehicle_hash=v.hash(), dt=0.002)
    unc = thrust_lft(v, arts)
    d = np.random.default_rng(1).uniform(-1, 1, 7)
    val = unc.values(d)
    direct = thrust_system(v, arts, time_constants=[val[f"tau{i}"] for i in range(1, 7)], mass_scale=val["m"] / v.mass)
    assert np.allclose(unc.close(d).A, direct.A) and np.allclose(unc.close(d).B, direct.B)
    # with instantaneous motors the loop is the design's: ||d->z1|| of the artifact's design record
    fast = thrust_system(v, arts, time_constants=np.full(6, 1e-6))
    assert hinf_norm(fast)[0] == pytest.approx(arts["thrust"].design["channel_norms"]["d->z1"], rel=1e-4)


def test_continuous_cascade_matches_discrete_modes(cascade):
    from fahex_sitl.design.analysis import cascade_modes
    from fahex_sitl.robust.lft import cascade_system

    v, arts, _ = cascade
    pc = cascade_system(v, arts).poles()
    pd = cascade_modes(v, arts, lateral_mode="force_first").poles
    assert pc.real.max() == pytest.approx(pd.real.max(), abs=1e-2)


@pytest.fixture(scope="module")
def analyzed():
    """``fahex-sitl analyze --json`` as a user runs it (no flights, 200 draws per box), once for the module."""
    import json

    from sitl_helpers import fahex_cli

    r = fahex_cli(["analyze", "--json", "--no-plots", "--no-flight", "--draws", "200"], timeout=600)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_no_sampled_draw_violates_the_upper_bound(cascade, analyzed):
    """Draws inside the certified modal box, half their coordinates on its faces, all keep the sector; the lower
    bound's δ, just beyond the margin, really puts a pole on the sector's boundary."""
    from fahex_sitl.robust.modal import check_boundary_pole, in_sector

    _, _, unc = cascade
    margin = analyzed["modal_margin"]
    assert analyzed["mu_lower"] <= analyzed["mu_upper"]
    rng = np.random.default_rng(11)
    for _ in range(300):
        d = margin * rng.uniform(-1, 1, 10)
        mask = rng.uniform(size=10) < 0.5  # half the coordinates on the faces of the box
        d[mask] = margin * np.sign(d[mask])
        assert in_sector(unc.close(d).poles(), 0.6, 0.55, tol=1e-9)
    s_worst = complex(*analyzed["modal_worst_point"])
    assert check_boundary_pole(unc, np.array(analyzed["modal_worst_delta"]), s_worst) < 1e-8


def test_documented_analysis_figures_match_a_fresh_analysis(analyzed):
    """The README's and docs/design.md's μ figures (tolerances and their sources: tests/doc_figures.py)."""
    from doc_figures import mismatches

    assert mismatches("analyze", dict(analyzed)) == []


def test_analyze_cli_json_keys_and_consistency(analyzed):
    # fahex-sitl analyze --json prints modal_margin, rs_margin, worst_case_gain, nominal_gain, mu_upper, mu_lower
    d = analyzed
    for k in ("modal_margin", "rs_margin", "worst_case_gain", "nominal_gain", "mu_upper", "mu_lower"):
        assert k in d, k
    assert d["mu_lower"] <= d["mu_upper"] * (1 + 1e-9)
    assert d["rs_margin"] > 1.0  # the cascade is robustly stable over the whole +-20 % box
    # the paper's claim (Sect. 4.3, modal margin 1.04): the whole +-20 % box keeps every pole in Re < -0.6,
    # zeta > 0.55. The margin is certified by the D-G upper bound (no tolerance: a bound, not an estimate)
    assert d["modal_margin"] >= 1.0
    assert d["draws_unit_box"]["violations"] == 0 and d["draws_modal_box"]["violations"] == 0
    # unweighted thrust-loop d -> e: the worst case is a real parameter combination (the lower bound is attained
    # by an explicit delta) and strictly above the nominal value, as the paper's 0.0189 is above 0.0180
    assert d["worst_case_gain_lower"] > d["nominal_gain"] * (1 + 1e-3)
    assert d["worst_case_gain"] >= d["worst_case_gain_lower"] * (1 - 1e-9)
    # the weighted Eq. (12) channel peaks at DC, where m and tau do not act: its worst case is its nominal value
    # to the bisection's width (16 halvings of the log-bracket from the nominal value to 20x: < 1e-4 relative)
    assert d["weighted_nominal_gain_frequency_rad_s"] == 0.0
    assert d["weighted_worst_case_gain"] == pytest.approx(d["weighted_nominal_gain"], rel=1e-4)
