"""Physical properties of the nonlinear model (paper Eqs. 1–5, docs/vehicle.md §3)."""

import math

import numpy as np
import pytest

from fahex_sitl.model import layout as L
from fahex_sitl.model.dynamics import derivatives, new_workspace, rk4_step, winch
from fahex_sitl.model.linearize import trim_hover
from fahex_sitl.model.params import WinchProfile, hover_state, initial_state, pack_params
from fahex_sitl.model.rotation import euler_to_quat, quat_to_dcm, quat_to_euler
from fahex_sitl.model.sensors import SensorModel
from fahex_sitl.model.vehicle import AeroConfig, SensorConfig, default_vehicle

V = default_vehicle()
V_NODRAG = V.replace(aero=AeroConfig(drag_linear=0.0, drag_quadratic=0.0))  # conservative tests
D0 = np.zeros(L.N_DIST)


def run(y, u, p, n, mode=L.MODE_ROTORS, h=1e-3, d=D0, record=None):
    work, diag = new_workspace()
    t = 0.0
    for _ in range(n):
        if record is not None:
            record(t, y, diag)
        rk4_step(t, y, u, d, p, mode, h, work, diag)
        t += h
    return t


def test_hover_trim_is_an_equilibrium():
    # Eq. (6) at (x_e, u_e): every derivative of the full rotor model vanishes (criterion: below 1e-9)
    trim = trim_hover(V)
    p = pack_params(V, ground=False)
    y = hover_state(V)
    y[L.ROTOR] = trim.rotor_speeds
    dy = np.zeros(L.N_STATE)
    derivatives(0.0, y, trim.rotor_speeds, D0, p, L.MODE_ROTORS, dy)
    assert np.max(np.abs(dy)) < 1e-9
    assert trim.residual < 1e-9
    assert np.allclose(trim.rotor_speeds, 184.558, atol=1e-3)
    assert np.allclose(trim.wrench, [0, 0, -V.weight, 0, 0, 0], atol=1e-9)


def test_quaternion_stays_unit_while_tumbling():
    p = pack_params(V, ground=False)
    y = initial_state(omega_b=(3.0, -2.0, 5.0), rotor_speed=300.0)
    u = np.array([600.0, 0.0, 400.0, 100.0, 0.0, 550.0])  # strongly unbalanced: tumbles
    norms = []
    run(y, u, p, 5000, record=lambda t, y, d: norms.append(np.linalg.norm(y[L.QUAT])))
    assert np.max(np.abs(np.array(norms) - 1.0)) < 1e-12


def test_torque_free_body_conserves_energy_and_momentum():
    # Euler's equations without torque: rotational energy and world-frame angular momentum are invariants.
    # Spin about the intermediate axis (y, I_yy) is the hardest case: it tumbles (tennis-racket effect).
    inertia = np.array(V.inertia)
    y = initial_state(euler=(0.3, -0.2, 1.0), omega_b=(0.05, 4.0, 0.1))
    wrench = np.zeros(6)
    y[L.VEL] = (1.0, -2.0, 0.5)
    w0 = y[L.OMEGA].copy()
    e0 = 0.5 * w0 @ (inertia * w0)
    h0 = quat_to_dcm(y[L.QUAT]) @ (inertia * w0)
    pd = pack_params(V_NODRAG, ground=False)
    pd[L.P_G] = 0.0  # free fall removed so linear momentum is conserved too
    run(y, wrench, pd, 10_000, mode=L.MODE_WRENCH)  # 10 s
    w = y[L.OMEGA]
    e1 = 0.5 * w @ (inertia * w)
    h1 = quat_to_dcm(y[L.QUAT]) @ (inertia * w)
    assert abs(e1 - e0) / e0 < 1e-9
    assert np.linalg.norm(h1 - h0) / np.linalg.norm(h0) < 1e-9
    assert np.allclose(y[L.VEL], (1.0, -2.0, 0.5), atol=1e-12)
    # it did tumble: the spin axis moved far in the body frame
    assert abs(w[1]) < 0.9 * 4.0 or np.linalg.norm(w - w0) > 1.0


def test_motor_first_order_lag():
    # omega reaches 1 - e^-1 of a step after one time constant (0.02 s)
    p = pack_params(V, ground=False)
    y = hover_state(V)
    w_h = y[L.ROTOR][0]
    u = np.full(6, w_h + 100.0)
    run(y, u, p, 20)
    assert np.allclose(y[L.ROTOR], w_h + 100.0 * (1 - math.exp(-1.0)), atol=1e-6)


def test_motor_command_is_clipped_to_limits():
    p = pack_params(V, ground=False)
    y = hover_state(V)
    run(y, np.full(6, 5000.0), p, 500)
    assert np.all(y[L.ROTOR] <= V.rotors.omega_max + 1e-9)
    assert np.all(y[L.ROTOR] > 599.0)


def _pendulum_period(length: float) -> tuple[float, float]:
    mc = V.payload.mass
    p = pack_params(V_NODRAG, payload=True, winch=WinchProfile(length, length, 0.0, 0.0), ground=False)
    amp = math.radians(2.0)
    y = initial_state(pos_ned=(0, 0, -50), cable_dir=(math.sin(amp), 0.0, math.cos(amp)))
    wrench = np.array([0.0, 0.0, -(V.mass + mc) * V.gravity, 0.0, 0.0, 0.0])  # thrust carries both masses
    expected = 2 * math.pi / math.sqrt(V.gravity * (V.mass + mc) / (V.mass * length))
    h = min(1e-3, expected / 2000)
    xs, ts = [], []
    run(y, wrench, p, int(6 * expected / h), mode=L.MODE_WRENCH, h=h,
        record=lambda t, y, d: (xs.append(y[L.CABLE_Q][0]), ts.append(t)))
    xs, ts = np.array(xs), np.array(ts)
    k = np.where((xs[:-1] > 0) & (xs[1:] <= 0))[0]  # downward zero crossings, interpolated
    tc = ts[k] + (ts[k + 1] - ts[k]) * xs[k] / (xs[k] - xs[k + 1])
    return float(np.mean(np.diff(tc))), expected


@pytest.mark.parametrize("length", [0.1, 1.0, 3.0])
def test_payload_small_angle_period(length):
    # docs/vehicle.md §3: small-angle frequency sqrt(g (m + m_c) / (m L)), within 1 %
    measured, expected = _pendulum_period(length)
    assert measured == pytest.approx(expected, rel=0.01)


def test_payload_energy_plus_winch_work_balances():
    # docs/vehicle.md §3: with the cable paying out from 0.1 to 3 m while the payload swings, the change in total
    # energy equals the work of the thrust plus the winch work (-T dL/dt), to integrator accuracy.
    m, mc, g = V.mass, V.payload.mass, V.gravity
    winch_profile = WinchProfile(0.1, 3.0, 0.5, 6.0)
    p = pack_params(V_NODRAG, payload=True, winch=winch_profile, ground=False)
    wrench = np.array([0.05, -0.03, -(m + mc) * g * 1.01, 0.0, 0.0, 0.0])
    y = initial_state(pos_ned=(0, 0, -50), cable_dir=(0.3, 0.1, 1.0), cable_rate=(0.5, -1.0, 0.2))
    energies, powers = [], []

    def record(t, y, diag):
        length, lrate, _ = winch(t, p)
        q, wc, v = y[L.CABLE_Q], y[L.CABLE_W], y[L.VEL]
        vc = v + lrate * q + length * np.cross(wc, q)
        zc = y[2] + length * q[2]
        energies.append(0.5 * m * v @ v + 0.5 * mc * vc @ vc - m * g * y[2] - mc * g * zc)
        from fahex_sitl.model.dynamics import cable_tension
        tension = cable_tension(t, y, wrench, D0, p, L.MODE_WRENCH)
        f_ned = quat_to_dcm(y[L.QUAT]) @ wrench[:3]
        powers.append(f_ned @ v - tension * lrate)

    h = 2e-4
    run(y, wrench, p, int(8.0 / h), mode=L.MODE_WRENCH, h=h, record=record)
    e, pw = np.array(energies), np.array(powers)
    work = np.concatenate([[0.0], np.cumsum(0.5 * (pw[1:] + pw[:-1]) * h)])
    scale = np.sum(np.abs(pw)) * h
    assert scale > 1.0  # a real exchange of energy happened
    # measured: 1.0e-6 of the energy exchanged (trapezoidal quadrature of the power sampled at h = 0.2 ms)
    residual = np.max(np.abs((e - e[0]) - work)) / scale
    assert residual < 1e-5, residual


def test_winch_profile_is_smooth():
    p = pack_params(V, payload=True, winch=WinchProfile(0.1, 3.0, 1.0, 10.0))
    ts = np.linspace(0, 12, 2001)
    vals = np.array([winch(t, p) for t in ts])
    assert vals[0, 0] == 0.1 and vals[-1, 0] == 3.0
    assert np.all(np.diff(vals[:, 0]) >= -1e-15)
    # L_dot is the derivative of L, L_ddot of L_dot (finite, continuous)
    dt = ts[1] - ts[0]
    assert np.allclose(np.gradient(vals[:, 0], dt)[5:-5], vals[5:-5, 1], atol=2e-3)
    assert np.allclose(np.gradient(vals[:, 1], dt)[5:-5], vals[5:-5, 2], atol=2e-3)
    assert np.max(np.abs(np.diff(vals[:, 2]))) < 0.01


def test_wind_pushes_through_drag():
    p = pack_params(V, ground=False)
    y = hover_state(V)
    d = np.zeros(L.N_DIST)
    d[L.D_WIND] = (5.0, 0.0, 0.0)  # 5 m/s toward north
    dy = np.zeros(L.N_STATE)
    derivatives(0.0, y, y[L.ROTOR].copy(), d, p, L.MODE_ROTORS, dy)
    assert dy[3] == pytest.approx(V.aero.drag_quadratic * 25.0 / V.mass, rel=1e-12)
    assert abs(dy[4]) < 1e-12


def test_external_force_and_torque():
    p = pack_params(V, ground=False)
    y = hover_state(V)
    d = np.zeros(L.N_DIST)
    d[L.D_FORCE] = (0.0, 1.0, 0.0)
    d[L.D_TORQUE] = (0.0, 0.0, 0.06)
    dy = np.zeros(L.N_STATE)
    derivatives(0.0, y, y[L.ROTOR].copy(), d, p, L.MODE_ROTORS, dy)
    assert dy[4] == pytest.approx(1.0 / V.mass)
    assert dy[12] == pytest.approx(0.06 / V.inertia[2])


def test_ground_holds_a_vehicle_with_rotors_off():
    p = pack_params(V, ground=True)
    y = initial_state(pos_ned=(0, 0, -1.0), euler=(0.1, 0.0, 0.5))
    impacts = []
    run(y, np.zeros(6), p, 2000, record=lambda t, y, d: impacts.append(d[L.DG_IMPACT]))
    assert y[2] == 0.0 and np.allclose(y[L.VEL], 0)
    assert quat_to_euler(*y[L.QUAT])[2] == pytest.approx(0.5)
    assert max(impacts) == pytest.approx(math.sqrt(2 * V.gravity * 1.0), rel=0.02)


def test_euler_quaternion_round_trip():
    rng = np.random.default_rng(1)
    for _ in range(200):
        e = rng.uniform([-3, -1.5, -3], [3, 1.5, 3])
        q = euler_to_quat(*e)
        assert np.allclose(quat_to_euler(*q), e, atol=1e-9)
        r = quat_to_dcm(np.array(q))
        ph, th, ps = e
        # Eq. (1) of the paper
        r1 = np.array([
            [math.cos(ps) * math.cos(th), math.cos(ps) * math.sin(th) * math.sin(ph) - math.sin(ps) * math.cos(ph),
             math.cos(ps) * math.sin(th) * math.cos(ph) + math.sin(ps) * math.sin(ph)],
            [math.sin(ps) * math.cos(th), math.sin(ps) * math.sin(th) * math.sin(ph) + math.cos(ps) * math.cos(ph),
             math.sin(ps) * math.sin(th) * math.cos(ph) - math.cos(ps) * math.sin(ph)],
            [-math.sin(th), math.cos(th) * math.sin(ph), math.cos(th) * math.cos(ph)]])
        assert np.allclose(r, r1, atol=1e-12)


def test_sensor_noise_is_seeded_and_has_the_configured_spread():
    cfg = SensorConfig(pos_noise=0.02, vel_noise=0.05, att_noise=0.002, rate_noise=0.01)
    y = hover_state(V)

    def draw(seed):
        s = SensorModel(cfg, np.random.default_rng(seed))
        return np.array([s(y).copy() for _ in range(20000)])

    a, b, c = draw(7), draw(7), draw(8)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    sd = a.std(axis=0)
    assert np.allclose(sd[0:3], 0.02, rtol=0.05) and np.allclose(sd[6:9], 0.002, rtol=0.05)
    assert np.allclose(a.mean(axis=0)[0:3], y[0:3], atol=0.002)


def test_wind_mean_gusts_and_turbulence():
    from fahex_sitl.model.wind import Gust, WindConfig, WindModel

    # 5 m/s from the north blows toward the south (-x NED), as ArduPilot's SIM_WIND_DIR
    calm = WindModel(WindConfig(speed=5.0, direction_deg=0.0), np.random.default_rng(0))
    assert np.allclose(calm.step(0.0), [-5.0, 0.0, 0.0])
    # a (1 - cos) gust peaks at half its duration and is zero outside it
    g = WindModel(WindConfig(gusts=(Gust(2.0, 1.0, (0.0, 3.0, 0.0)),)), np.random.default_rng(0))
    assert np.allclose(g.step(1.9), 0.0) and np.allclose(g.step(2.5), [0.0, 3.0, 0.0])
    # Gauss-Markov turbulence has the configured standard deviation and is reproducible by seed
    def series(seed):
        w = WindModel(WindConfig(turbulence=1.5, turbulence_time=0.5), np.random.default_rng(seed))
        return np.array([w.step(k * 0.01).copy() for k in range(60000)])
    a, b = series(3), series(3)
    assert np.array_equal(a, b)
    assert np.allclose(a[5000:].std(axis=0), 1.5, rtol=0.1)
