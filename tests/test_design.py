"""The paper's four designs (Sect. 3-4.2), the shipped artifacts and the whole-cascade check (docs/design.md).

Paper references: Sect. 3.2-3.3 (orders 1, 2, 3 vs full 3, 6, 9), Sect. 4.2 and Fig. 9 (thrust -3 dB at
1.25 rad/s, ||S_d|| = 0.0180), Sect. 4.3 (closed-loop poles: real part below -0.65, damping above 0.7).
"""

import dataclasses
import json

import numpy as np
import pytest

from fahex_sitl.config import ConfigError
from fahex_sitl.control.artifact import CASCADE_SIGNALS, CONTROLLERS_DIR, load_cascade, load_controller
from fahex_sitl.design.analysis import cascade_modes
from fahex_sitl.design.loops import LOOP_ORDER, build_generalized_plant, default_loops
from fahex_sitl.model.linearize import linearize
from fahex_sitl.model.vehicle import default_vehicle

V = default_vehicle()
DT = 0.002


@pytest.fixture(scope="module")
def shipped():
    return load_cascade(vehicle_hash=V.hash(), dt=DT)


def test_orders_are_the_papers(shipped):
    # Sect. 3.2-3.3: thrust 1, guidance 2, stabilisation 3 in total (roll/pitch 2 + yaw 1); full orders 3, 6, 9
    orders = {n: a.order for n, a in shipped.items()}
    assert orders["thrust"] == 1 and orders["guidance"] == 2
    assert orders["rollpitch"] + orders["yaw"] == 3
    full = {n: a.design["full_order"] for n, a in shipped.items()}
    assert full["thrust"] == 3 and full["guidance"] == 6 and full["rollpitch"] + full["yaw"] == 9


def test_reduced_gamma_within_3_percent_of_full_or_better(shipped):
    # criterion for both: max of the Eq. (12) channel norms on the same P(s); the structured design minimises it
    # directly, the full-order one minimises the joint norm, so "or better" is expected (measured: -12 to -19 %)
    for name, art in shipped.items():
        d = art.design
        assert d["gamma"] <= 1.03 * d["gamma_full"], (name, d["gamma"], d["gamma_full"])
        assert d["gamma"] == pytest.approx(max(d["channel_norms"][c] for c in ("r->z1", "d->z1", "n->z1", "r->z2")))


def test_thrust_bandwidth_and_sd_beside_the_paper(shipped):
    # Fig. 9 (top left): -3 dB of S at 1.25 rad/s; ours within 15 % (measured 1.290 rad/s, +3 %)
    d = shipped["thrust"].design
    assert d["bandwidth_rad_s"] == pytest.approx(1.25, rel=0.15)
    # Fig. 9 (bottom left) / Sect. 4.3: nominal ||T_d->z1|| = 0.0180 in the paper; reported beside it. Ours is of the
    # same order (measured 0.041): well below gamma, as the secondary objective intends
    assert d["channel_norms"]["d->z1"] < 0.1 * d["gamma"]


def test_whole_cascade_meets_the_modal_spec_with_motors_and_discretisation(shipped):
    # guidance around the real inner loops, 20 ms motors, 500 Hz Tustin controllers, at hover (docs/design.md).
    # Paper Sect. 4.3: "real part lower than -0.65, damping ratio higher than 0.7". The loops are designed with
    # these as hard pole constraints on the plant with the rotor lag (loop files: poles), so the spec is asserted
    # as it stands: no tolerance (the solver keeps the poles inside to its constraint tolerance, 1e-7 rad/s)
    ff = cascade_modes(V, shipped, lateral_mode="force_first")
    assert ff.stable
    assert ff.slowest_real <= -0.65
    assert ff.min_damping >= 0.7
    paper = cascade_modes(V, shipped, lateral_mode="paper")
    assert paper.stable


def test_every_loop_meets_the_modal_spec(shipped):
    # the design record's poles (loop without motors) and the hard constraints of the loop files
    for name, art in shipped.items():
        d = art.design
        assert d["slowest_pole_real"] <= -0.65 + 1e-6, name  # 1e-6: the SQP's constraint tolerance (1e-7) x10
        assert d["min_damping"] >= 0.7 - 1e-6, name


def test_neglected_motor_lag_shows_where_it_bites(shipped):
    # how much actuator lag the loops tolerate is a result; here the cascade stays stable up to
    # at least 2.5 times the nominal motor time constant
    assert cascade_modes(V, shipped, lateral_mode="force_first", time_constants=np.full(6, 0.05)).stable


@pytest.fixture(scope="module")
def redesign(tmp_path_factory):
    """``fahex-sitl design --json`` run afresh into a temporary directory."""
    from sitl_helpers import fahex_cli

    out = tmp_path_factory.mktemp("controllers")
    r = fahex_cli(["design", "--json", "--no-plots", "--output", str(out)], timeout=600)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout), load_cascade(out, vehicle_hash=V.hash(), dt=DT)


def test_design_json_has_the_documented_keys(redesign):
    data, _ = redesign
    for name in LOOP_ORDER:
        for key in ("order", "gamma", "gamma_full", "full_order", "bandwidth_rad_s", "seconds"):
            assert key in data["loops"][name], (name, key)
    assert data["cascade"]["force_first"]["stable"] and data["cascade"]["paper"]["stable"]


def test_redesign_reproduces_the_shipped_artifacts(redesign, shipped):
    # invariants, not coefficients (the optimum need not be unique in its coefficients)
    _, fresh = redesign
    for name, art in fresh.items():
        d, rec = art.design, shipped[name].design
        # gamma: the best of seeded starts, each stopped at 1e-8 on log(gamma); the starts that reach the best
        # agree to 3e-5 (measured spread, design records 'axes'); 0.5 % is the bar for "the same optimum"
        assert d["gamma"] == pytest.approx(rec["gamma"], rel=0.005), name
        # full-order reference: gamma bracketed by bisection to 1e-6 relative, the reference controller taken 0.1 %
        # above it, where its criterion moves by <= 1e-6 per 1e-6 of gamma (measured): 1e-5 leaves a factor 5
        assert d["gamma_full"] == pytest.approx(rec["gamma_full"], rel=1e-5), name
        assert d["bandwidth_rad_s"] == pytest.approx(rec["bandwidth_rad_s"], rel=0.05), name
        assert d["min_damping"] >= 0.7 - 1e-6 and d["slowest_pole_real"] <= -0.65 + 1e-6, name


def test_documented_design_figures_match_a_fresh_design(redesign):
    """The README's and docs/design.md's design figures (tolerances and their sources: tests/doc_figures.py)."""
    from doc_figures import mismatches

    data, _ = redesign
    assert mismatches("design", data) == []


def test_design_json_reports_the_spread_of_the_local_optima(redesign):
    data, _ = redesign
    for name in LOOP_ORDER:
        loop = data["loops"][name]
        assert loop["starts"] >= 5 and loop["gamma_best"] == pytest.approx(loop["gamma"], rel=0.005)
        assert loop["gamma_spread"] >= 0.0
        for ax in loop["axes"].values():
            # each axis: several starts reach its best within 0.5 % (else the minimum is not trustworthy)
            assert ax["starts_at_best"] >= 2, (name, ax)


def test_generalized_plant_is_eq_11():
    # P(s) rows of Eq. (11) at a test frequency, thrust loop: z1 = We (r - G1 Wd d - Wn n - G1 u), z2 = Wu u,
    # ybar1 = r - G1 Wd d - Wn n - G1 u, ybar2 = G2 (Wd d + u)
    a, b = linearize(V)
    loop = dataclasses.replace(default_loops()["thrust"], Wn_rate=0.0)
    gp = build_generalized_plant(loop, a, b)
    s = 0.7j
    p = gp.P.freqresp([0.7])[0]
    g1, g2 = 1 / (V.mass * s ** 2), 1 / (V.mass * s)
    we, wu, wd, wn = loop.We[0](s), loop.Wu[0], loop.Wd[0], loop.Wn
    expected = np.array([[we, -we * g1 * wd, -we * wn, -we * g1],
                         [0, 0, 0, wu],
                         [1, -g1 * wd, -wn, -g1],
                         [0, g2 * wd, 0, g2]])
    assert np.allclose(p, expected, rtol=1e-9, atol=1e-12)


def test_loader_refuses_other_vehicle_rate_and_signals(tmp_path):
    src = (CONTROLLERS_DIR / "thrust.yaml").read_text()
    with pytest.raises(ConfigError, match="designed for another vehicle"):
        load_controller(CONTROLLERS_DIR / "thrust.yaml", loop="thrust", vehicle_hash=V.replace(mass=0.8).hash())
    with pytest.raises(ConfigError, match="discretised at 0.002 s, the control period is 0.004 s"):
        load_controller(CONTROLLERS_DIR / "thrust.yaml", loop="thrust", dt=0.004)
    with pytest.raises(ConfigError, match="this is a 'thrust' controller, expected 'yaw'"):
        load_controller(CONTROLLERS_DIR / "thrust.yaml", loop="yaw")
    bad = tmp_path / "thrust.yaml"
    bad.write_text(src.replace("inputs: [e_z, vz]", "inputs: [e_z, vx]"))
    with pytest.raises(ConfigError, match=r"signals.inputs: expected \['e_z', 'vz'\]"):
        load_controller(bad, loop="thrust")
    bad.write_text(src.replace("format: fahex-sitl-controller", "format: something-else"))
    with pytest.raises(ConfigError, match="not a controller file"):
        load_controller(bad)
    bad.write_text(src.replace("dt: 0.002", "dt: -1"))
    with pytest.raises(ConfigError, match="discrete.dt"):
        load_controller(bad)


def test_artifacts_carry_both_forms_and_the_record(shipped):
    for name, art in shipped.items():
        assert (art.inputs, art.outputs) == CASCADE_SIGNALS[name]
        assert art.dt == DT and art.method == "tustin"
        # Tustin maps the continuous poles: z = (1 + s dt/2) / (1 - s dt/2)
        sc = np.linalg.eigvals(art.Ac)
        zc = np.sort_complex((1 + sc * DT / 2) / (1 - sc * DT / 2))
        assert np.allclose(np.sort_complex(np.linalg.eigvals(art.A)), zc, atol=1e-9)
        for key in ("order", "gamma", "gamma_full", "full_order", "bandwidth_rad_s", "seconds", "margins"):
            assert key in art.design
