"""Linearisation (Sect. 2.2) and the open-loop comparison of Sect. 4.1 (Figs. 5–6)."""

import numpy as np
import pytest

from fahex_sitl.model.linearize import analytic_hover_model, linearize
from fahex_sitl.model.openloop import PAPER_STEP_WRENCH, open_loop_step
from fahex_sitl.model.vehicle import default_vehicle

V = default_vehicle()
PSI, PHI, THETA = 8, 6, 7


def test_numeric_jacobians_equal_eqs_13_to_15():
    # the central-difference Jacobians of the quaternion model equal the paper's analytic Eqs. (13)-(15);
    # the only difference is the quadratic drag's O(step) term on the velocity diagonal (zero at hover)
    a, b = linearize(V, step=1e-6)
    a0, b0 = analytic_hover_model(V)
    assert np.max(np.abs(a - a0)) < 1e-6
    assert np.max(np.abs(b - b0)) < 1e-6
    # spot values: v_x' = F_x/m - g theta, v_y' = F_y/m + g phi (Eq. 14), p' = tau_phi / I_xx (Eq. 15)
    assert a[3, 7] == pytest.approx(-9.81) and a[4, 6] == pytest.approx(9.81)
    assert b[5, 2] == pytest.approx(1 / 0.6656) and b[9, 3] == pytest.approx(1 / 0.0411)


def test_linearisation_away_from_hover_sees_the_yaw_coupling():
    # Eq. (2): psi' = (sin(phi) q + cos(phi) r) / cos(theta); linearised at phi = 0.3, d(psi')/dq = sin(0.3)
    x_e = np.zeros(12)
    x_e[PHI] = 0.3
    a, _ = linearize(V, x_e=x_e)
    assert a[PSI, 10] == pytest.approx(np.sin(0.3), abs=1e-7)
    assert a[PSI, 11] == pytest.approx(np.cos(0.3), abs=1e-7)


@pytest.fixture(scope="module")
def step():
    return open_loop_step(V, PAPER_STEP_WRENCH, duration=2.0)


def test_sect_4_1_step_agrees_early(step):
    # Sect. 4.1: "the linearized system effectively describes the nonlinear model in the neighborhood of the
    # equilibrium". Measured (ours): at 0.5 s every output is within 3.6 % of its linear peak (yaw 3.5 %).
    rel = step.relative_deviation(0.5)[[0, 1, 2, PHI, THETA, PSI]]
    assert np.all(rel < 0.05), rel
    # and the angles themselves have moved by a measurable amount (the test is not vacuous)
    assert np.degrees(np.max(np.abs(step.linear[step.t <= 0.5, PHI]))) > 1.0


def test_sect_4_1_yaw_departs_first(step):
    # Sect. 4.1: "a significant deviation ... is observed in the yaw output almost 1 second after the step";
    # docs/vehicle.md §2: yaw departs first because psi' picks up sin(phi) q / cos(theta).
    # Measured (ours): relative deviation at 1 s: yaw 0.139, roll 0.011, pitch 0.016, x 0.005, y 0.10, z 0.04.
    for horizon in (0.5, 1.0):
        rel = step.relative_deviation(horizon)
        outputs = [0, 1, 2, PHI, THETA, PSI]
        assert max(outputs, key=lambda i: rel[i]) == PSI, (horizon, rel[outputs])
    rel1 = step.relative_deviation(1.0)
    assert rel1[PSI] > 0.10
    assert rel1[PHI] < 0.03 and rel1[THETA] < 0.03
