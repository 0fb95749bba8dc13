"""Hard pole regions, several plants, per-axis designs and the full-order bisection (docs/design.md §2-§5).

Each check is on a small problem of the shipped loops (the thrust loop: 6 parameters; one guidance axis: 9).
"""

import numpy as np
import pytest

from fahex_sitl.design.cascade_design import (CHANNEL_NAMES, mirror_of, pole_region, reduced_start, robust_models)
from fahex_sitl.design.epigraph import PoleRegion
from fahex_sitl.design.fullorder import _bisection, _feasible
from fahex_sitl.design.loops import assemble_axes, build_generalized_plant, default_loops, split_axes
from fahex_sitl.design.lti import lft_lower
from fahex_sitl.design.structured import Model, TunableSS, evaluate, hinfstruct
from fahex_sitl.model.linearize import linearize
from fahex_sitl.model.vehicle import default_vehicle

V = default_vehicle()
A, B = linearize(V)
LOOPS = default_loops()


def _free_poles(gp, K):
    """Closed-loop poles without the fixed template poles (-wb*eps, which no controller moves)."""
    lam = lft_lower(gp.P, K, gp.n_meas, gp.n_ctrl).poles()
    fixed = [t.state_space()[0] for t in gp.loop.We]
    for f in fixed:
        lam = np.delete(lam, int(np.argmin(np.abs(lam - f))))
    return lam


def test_pole_region_margin():
    r = PoleRegion(min_decay=0.65, min_damping=0.7)
    assert r.contains([-1.0, -1.0 + 0.5j, -1.0 - 0.5j])
    assert not r.contains([-0.6])                    # too slow
    assert not r.contains([-1.0 + 2.0j])             # zeta = 0.45
    z = np.cos(np.arccos(0.7))                       # exactly on the damping ray: margin 0 (to rounding)
    assert r.margin([2.0 * (-z + 1j * np.sqrt(1 - z * z))]) == pytest.approx(0.0, abs=1e-12)
    assert PoleRegion(max_frequency=5.0).margin([-6.0]) == pytest.approx(1.0)


def test_hard_pole_region_holds_and_costs_gamma():
    loop = LOOPS["thrust"]
    gp = build_generalized_plant(loop, A, B)
    ch = [gp.channels[c] for c in CHANNEL_NAMES]
    st = TunableSS(1, gp.n_meas, gp.n_ctrl)
    k0 = reduced_start(gp, 1, ch)
    free = hinfstruct(gp.P, st, ch, n_starts=1, theta0=[st.theta_from(k0)])
    region = PoleRegion(min_decay=2.0, min_damping=0.9)  # far tighter than the optimum's own poles
    assert not region.contains(_free_poles(gp, free.K))
    tight = hinfstruct(gp.P, st, ch, n_starts=1, theta0=[st.theta_from(k0)], poles=region)
    assert tight.success
    assert region.margin(_free_poles(gp, tight.K)) <= 1e-6  # SLSQP's constraint tolerance (1e-7) x10
    assert tight.gamma >= free.gamma * (1 - 1e-6)            # a constraint can only cost


def test_multimodel_constraints_hold_on_every_plant():
    loop = LOOPS["thrust"]
    gp = build_generalized_plant(loop, A, B)
    ch = [gp.channels[c] for c in CHANNEL_NAMES]
    st = TunableSS(1, gp.n_meas, gp.n_ctrl)
    models = robust_models(loop, V)
    # nominal with the rotor lag, the 4 vertices of (m, tau) and 4 samples
    assert len(models) == 1 + 4 + loop.robust.samples
    k0 = reduced_start(gp, 1, ch)
    res = hinfstruct(gp.P, st, ch, n_starts=1, theta0=[st.theta_from(k0)], poles=pole_region(loop.poles),
                     models=models)
    for m in models:
        lam = lft_lower(m.P, res.K, gp.n_meas, gp.n_ctrl).poles()
        lam = np.delete(lam, int(np.argmin(np.abs(lam - loop.We[0].state_space()[0]))))  # the fixed template pole
        assert m.poles.margin(lam) <= 1e-6, m.name


def test_models_must_match_the_plant_partition():
    gp = build_generalized_plant(LOOPS["thrust"], A, B)
    st = TunableSS(1, gp.n_meas, gp.n_ctrl)
    bad = Model(build_generalized_plant(LOOPS["guidance"], A, B).P)
    with pytest.raises(ValueError, match="outputs"):
        hinfstruct(gp.P, st, [gp.channels["r->z1"]], n_starts=1, models=[bad])
    with pytest.raises(ValueError, match="method='sqp'"):
        from fahex_sitl.design.structured import SolverOptions
        hinfstruct(gp.P, st, [gp.channels["r->z1"]], n_starts=1, poles=PoleRegion(1.0),
                   options=SolverOptions(method="nonsmooth"))


def test_axes_split_and_assemble_to_the_loop_criterion():
    loop = LOOPS["guidance"]
    axes = split_axes(loop, A, B)
    assert [ax.loop.outputs for ax in axes] == [("x",), ("y",)]
    assert [tuple(ax.loop.inputs) for ax in axes] == [("Fx", "theta"), ("Fy", "phi")]
    ks = []
    gammas = []
    for ax in axes:
        gp = build_generalized_plant(ax.loop, A, B)
        ch = [gp.channels[c] for c in CHANNEL_NAMES]
        k = reduced_start(gp, 1, ch)
        ks.append(k)
        gammas.append(evaluate(gp.P, k, ch)[0])
    gp = build_generalized_plant(loop, A, B)
    K = assemble_axes(loop, axes, ks)
    assert K.nx == 2 and (K.ny, K.nu) == (4, 4)
    # block diagonal controller on a block diagonal plant: the loop's criterion is the max over the axes
    # (to the norm's tolerance, 1e-10)
    assert evaluate(gp.P, K, [gp.channels[c] for c in CHANNEL_NAMES])[0] == pytest.approx(max(gammas), rel=1e-8)


def test_the_y_axis_is_the_mirror_of_the_x_axis():
    axes = split_axes(LOOPS["guidance"], A, B)
    s = mirror_of(axes[0].loop, axes[1].loop, A, B, V)
    assert s is not None and s.tolist() == [1.0, -1.0]   # phi for -theta
    assert mirror_of(axes[0].loop, split_axes(LOOPS["rollpitch"], A, B)[0].loop, A, B, V) is None


def test_full_order_bisection_brackets_the_optimum():
    gp = build_generalized_plant(LOOPS["yaw"], A, B)
    lo, hi = _bisection(gp.P, gp.n_meas, gp.n_ctrl, rtol=1e-6)
    assert hi - lo <= 1e-6 * hi
    assert _feasible(gp.P, gp.n_meas, gp.n_ctrl, hi) is not None
    assert _feasible(gp.P, gp.n_meas, gp.n_ctrl, lo) is None
